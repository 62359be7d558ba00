"""The TVAE stage end to end: split, normalisers, encoder, decoders, checkpoints, artefact, report.

Like rsl-rl's runner, this class owns the loop, logging and checkpoints; the maths is in
:mod:`apt_warp.tvae.trainer`. A checkpoint is written after every epoch (``checkpoint.pt``); the
artefact (``apt_module.pt``), ``summary.json`` and ``latent_pca.png`` at the end.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict
from pathlib import Path

import torch

from apt_warp.layouts import DECODER_GAITS, GAIT_ID
from apt_warp.tvae import analysis
from apt_warp.files import save_atomic
from apt_warp.tvae.artifact import FORMAT, build_payload, load_payload
from apt_warp.tvae.config import TVAENetConfig, TVAETrainConfig
from apt_warp.tvae.data import MotionTensors, split_trajectories, window_rows
from apt_warp.tvae.frozen import FrozenDecoders
from apt_warp.tvae.model import TVAE, TorqueDecoder
from apt_warp.tvae.trainer import (
    Windows,
    decoder_epoch,
    decoder_eval,
    encoder_epoch,
    encoder_eval,
    latent_targets,
)

# Training settings that change which data a run sees: a resume must not change them.
_SPLIT_KEYS = ("data_fraction", "val_fraction", "window_wrap", "normalise_on_full_train")


class TVAERunner:
    def __init__(
        self,
        data: MotionTensors,
        net_cfg: TVAENetConfig,
        train_cfg: TVAETrainConfig,
        out_dir: str | Path,
        seed: int = 0,
        dataset_info: dict | None = None,
        tensorboard: bool = True,
        progress: bool = True,
        log=print,
    ):
        self.data, self.net_cfg, self.cfg = data, net_cfg, train_cfg
        self.out_dir = Path(out_dir)
        self.seed, self.dataset_info = seed, dict(dataset_info or {})
        self.device = data.device
        self.log, self.progress = log, progress
        torch.manual_seed(seed)
        self.model = TVAE(net_cfg).to(self.device)
        self.decoders = {g: TorqueDecoder(net_cfg).to(self.device) for g in DECODER_GAITS}
        self.enc_optim = self._adam(self.model)
        self.dec_optim = {g: self._adam(d) for g, d in self.decoders.items()}
        self.generator = torch.Generator(device=self.device).manual_seed(seed)
        self.done = {"encoder": 0, "decoders": {g: 0 for g in DECODER_GAITS}}
        self.history: dict[str, list[dict]] = {"encoder": [], **{f"decoder_{g}": [] for g in DECODER_GAITS}}
        self.train_traj, self.val_traj = split_trajectories(data.gait, train_cfg.val_fraction, train_cfg.data_fraction, seed)
        self.train_w = self._windows(self.train_traj)
        self.val_w = self._windows(self.val_traj)
        self.normalisers_fitted = False
        self.writer = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            self.writer = SummaryWriter(log_dir=str(self.out_dir / "tb"))
        self.timings: dict[str, float] = {}

    def _adam(self, module: torch.nn.Module) -> torch.optim.Adam:
        # fused Adam on CUDA: one kernel per step instead of a few per parameter group
        return torch.optim.Adam(module.parameters(), lr=self.cfg.lr, fused=self.device.type == "cuda")

    # ----------------------------------------------------------------------------------- data
    def _windows(self, traj_idx: torch.Tensor) -> Windows:
        rows, local = window_rows(self.data.start[traj_idx], self.data.length[traj_idx], self.net_cfg.frames, self.cfg.window_wrap)
        return Windows(rows, traj_idx[local])

    def _gait_windows(self, windows: Windows, gait: str) -> Windows:
        return windows.select(self.data.gait[windows.traj] == GAIT_ID[gait])

    def _fit_normalisers(self) -> None:
        stats_w = self.train_w
        if self.cfg.normalise_on_full_train and self.cfg.data_fraction < 1.0:
            pool, _ = split_trajectories(self.data.gait, self.cfg.val_fraction, 1.0, self.seed)
            stats_w = self._windows(pool)
        rows0 = stats_w.rows[:, 0]  # with wrap every row of those trajectories exactly once
        self.model.encoder.state_norm.fit(self.data.states[rows0])
        for g, dec in self.decoders.items():
            dec.torque_norm.fit(self.data.torques[self._gait_windows(stats_w, g).rows[:, 0]])
        self.normalisers_fitted = True

    # ----------------------------------------------------------------------------- checkpoint
    def payload(self, with_optim: bool) -> dict:
        extra = {
            "seed": self.seed,
            "dataset": self.dataset_info,
            "split": {"train": self.train_traj.int().cpu(), "val": self.val_traj.int().cpu()},
            "progress": {"encoder": self.done["encoder"], "decoders": dict(self.done["decoders"])},
            "history": self.history,
        }
        if with_optim:
            extra["optim"] = {"encoder": self.enc_optim.state_dict(), **{g: o.state_dict() for g, o in self.dec_optim.items()}}
            extra["rng"] = self.generator.get_state()
        return build_payload(self.model, self.decoders, self.cfg, **extra)

    def resume(self, path: str | Path) -> None:
        """Continue from a checkpoint or a finished artefact of the same dataset and split."""
        p = load_payload(path, map_location=self.device)
        sha, want = p.get("dataset", {}).get("sha256"), self.dataset_info.get("sha256")
        if sha and want and sha != want:
            raise ValueError(f"--resume {path}: trained on dataset {p['dataset'].get('path')} (sha256 {sha[:12]}), "
                             f"not on {self.dataset_info.get('path')} (sha256 {want[:12]})")
        for key in _SPLIT_KEYS:
            if p["train_config"].get(key) != getattr(self.cfg, key):
                raise ValueError(f"--resume {path}: checkpoint has {key}={p['train_config'].get(key)}, "
                                 f"this run {getattr(self.cfg, key)}; they must match")
        if p["net_config"] != asdict(self.net_cfg):
            raise ValueError(f"--resume {path}: network config differs from this run's")
        if p.get("seed") != self.seed:
            self.log(f"resume: checkpoint seed {p.get('seed')} replaces --seed {self.seed}")
            self.seed = p.get("seed")
        self.model.encoder.load_state_dict(p["encoder"])
        self.model.recon.load_state_dict(p["recon_head"])
        for g, d in self.decoders.items():
            d.load_state_dict(p["decoders"][g])
        self.train_traj = p["split"]["train"].long().to(self.device)
        self.val_traj = p["split"]["val"].long().to(self.device)
        self.train_w, self.val_w = self._windows(self.train_traj), self._windows(self.val_traj)
        self.done = {"encoder": p["progress"]["encoder"], "decoders": dict(p["progress"]["decoders"])}
        self.history = p["history"]
        if "optim" in p:
            self.enc_optim.load_state_dict(p["optim"]["encoder"])
            for g, o in self.dec_optim.items():
                o.load_state_dict(p["optim"][g])
        if "rng" in p:
            self.generator.set_state(p["rng"].cpu())
        self.normalisers_fitted = True
        self.log(f"resumed {path}: encoder {self.done['encoder']} epochs, decoders {self.done['decoders']}")

    def save_checkpoint(self) -> Path:
        return save_atomic(self.payload(with_optim=True), self.out_dir / "checkpoint.pt")

    # ---------------------------------------------------------------------------------- loop
    def _scalars(self, tag: str, step: int, scalars: dict) -> None:
        if self.writer is not None:
            for k, v in scalars.items():
                if isinstance(v, (int, float)):
                    self.writer.add_scalar(f"{tag}/{k}", v, step)

    def run(self, artifact_path: str | Path | None = None, finish: bool = True) -> dict:
        """Train what is left of both stages, then write the artefact and the report (the summary).

        With ``finish=False`` nothing but the checkpoint is written and the history is returned.
        """
        from tqdm import tqdm

        cfg = self.cfg
        if not self.normalisers_fitted:
            self._fit_normalisers()
        if self.done["encoder"] < cfg.encoder_epochs and any(self.done["decoders"].values()):
            self.log("encoder training continues: the decoders will be retrained from scratch")
            torch.manual_seed(self.seed + 1)
            for g in DECODER_GAITS:
                fresh = TorqueDecoder(self.net_cfg).to(self.device)
                fresh.torque_norm.load_state_dict(self.decoders[g].torque_norm.state_dict())
                self.decoders[g] = fresh
                self.dec_optim[g] = self._adam(fresh)
                self.done["decoders"][g] = 0
                self.history[f"decoder_{g}"] = []
        total = cfg.encoder_epochs + len(DECODER_GAITS) * cfg.decoder_epochs
        done = min(self.done["encoder"], cfg.encoder_epochs) + sum(min(v, cfg.decoder_epochs) for v in self.done["decoders"].values())
        bar = tqdm(total=total, initial=done, desc="tvae", unit="epoch", disable=not self.progress, dynamic_ncols=True)
        say = bar.write if self.progress else self.log
        val_enc = self.val_w.head(cfg.val_max_windows)

        t_run = t0 = time.perf_counter()
        budget = _Budget(cfg.time_budget_s, t_run)
        deadline = budget.deadline(cfg.encoder_time_share)
        while self.done["encoder"] < cfg.encoder_epochs:
            epoch = self.done["encoder"] + 1
            offset = sum(h["steps"] for h in self.history["encoder"])  # global optimiser step

            def on_step(step, s, offset=offset):
                self._scalars("encoder_step", offset + step, s)

            t_epoch = time.perf_counter()
            tr = encoder_epoch(self.model, self.enc_optim, self.data, self.train_w, cfg, self.generator, on_step, deadline)
            va = encoder_eval(self.model, self.data, val_enc, cfg) if len(val_enc) else {}
            rec = {"epoch": epoch, **tr, **{f"val_{k}": v for k, v in va.items()}}
            rec["wall_s"] = time.perf_counter() - t_epoch
            self._end_epoch("encoder", rec, bar, say)
            self.done["encoder"] = epoch
            self.save_checkpoint()
            if tr["partial"]:
                say(f"[tvae] time budget: encoder stops in epoch {epoch} after {tr['steps']} steps")
                break
        self.timings["encoder_s"] = time.perf_counter() - t0

        todo = [g for g in DECODER_GAITS if self.done["decoders"][g] < cfg.decoder_epochs]
        for i, g in enumerate(todo):
            t0 = time.perf_counter()
            deadline = budget.deadline(1.0 / (len(todo) - i), reserve=0.03)
            train_t = latent_targets(self.model, self.data, self._gait_windows(self.train_w, g))
            val_t = latent_targets(self.model, self.data, self._gait_windows(self.val_w, g).head(cfg.val_max_windows))
            while self.done["decoders"][g] < cfg.decoder_epochs:
                epoch = self.done["decoders"][g] + 1
                t_epoch = time.perf_counter()
                tr = decoder_epoch(self.decoders[g], self.dec_optim[g], train_t, cfg, self.generator, deadline=deadline)
                va = decoder_eval(self.decoders[g], val_t) if len(val_t) else {}
                rec = {"epoch": epoch, **tr, **{f"val_{k}": v for k, v in va.items() if k != "rmse_per_joint_Nm"}}
                rec["wall_s"] = time.perf_counter() - t_epoch
                self._end_epoch(f"decoder_{g}", rec, bar, say)
                self.done["decoders"][g] = epoch
                self.save_checkpoint()
                if tr["partial"]:
                    say(f"[tvae] time budget: {g} decoder stops in epoch {epoch} after {tr['steps']} steps")
                    break
            self.timings[f"decoder_{g}_s"] = time.perf_counter() - t0
        bar.close()
        return self.finish(artifact_path) if finish else {"history": self.history}

    def _end_epoch(self, stage: str, rec: dict, bar, say) -> None:
        self.history[stage].append(rec)
        self._scalars(stage, rec["epoch"], rec)
        bar.update(1)
        bar.set_postfix_str(f"{stage} loss {rec['loss']:.4g}")
        parts = " ".join(f"{k} {v:.4g}" for k, v in rec.items() if k not in ("epoch", "steps") and isinstance(v, float))
        say(f"[tvae] {stage} epoch {rec['epoch']}: {parts}")

    # ---------------------------------------------------------------------------- artefacts
    def finish(self, artifact_path: str | Path | None = None) -> dict:
        """Write the artefact, summary.json (per-gait torque errors) and latent_pca.png."""
        artifact_path = Path(artifact_path or self.out_dir / "apt_module.pt")
        report = {"device": str(self.device), "timings_s": self.timings, "final": {}}
        for stage, hist in self.history.items():
            if hist:
                report["final"][stage] = hist[-1]
        report["torque_error"] = {}
        frozen = FrozenDecoders([self.decoders[g] for g in DECODER_GAITS]).to(self.device)
        for g in DECODER_GAITS:
            split = "val" if len(self._gait_windows(self.val_w, g)) else "train"
            w = self._gait_windows(self.val_w if split == "val" else self.train_w, g)
            report["torque_error"][g] = analysis.torque_report(frozen, g, latent_targets(self.model, self.data, w))
            report["torque_error"][g]["split"] = split
        pca_w = self.train_w.head(self.cfg.pca_points)
        g = torch.Generator().manual_seed(self.seed)
        some = self.train_traj[torch.randperm(len(self.train_traj), generator=g)[: self.cfg.pca_points // 4].to(self.device)]
        pca = analysis.latent_pca(self.model, self.data, pca_w, cycles=self._windows(some))
        png = analysis.plot_latent_pca(pca, artifact_path.with_name("latent_pca.png"),
                                       title=f"TVAE latent: {len(pca_w)} windows, {len(some)} trajectories")
        report["pca_explained_variance"] = pca["explained"][:4].tolist()
        report["pca_cycle_mean_explained_variance"] = pca["cycle"]["explained"][:4].tolist()
        payload = self.payload(with_optim=False)
        payload["metrics"] = report
        save_atomic(payload, artifact_path)
        summary = {
            "format": FORMAT,
            "artifact": str(artifact_path),
            "latent_pca_png": str(png),
            "dataset": self.dataset_info,
            "net_config": asdict(self.net_cfg),
            "train_config": asdict(self.cfg),
            "seed": self.seed,
            "split_trajectories": {"train": len(self.train_traj), "val": len(self.val_traj)},
            "windows": {"train": len(self.train_w), "val": len(self.val_w)},
            "progress": payload["progress"],
            **report,
            "history": self.history,  # every epoch's train and validation losses, per stage
        }
        with open(artifact_path.with_name("summary.json"), "w") as f:
            json.dump(summary, f, indent=2)
        if self.writer is not None:
            self.writer.flush()
        for g, te in report["torque_error"].items():
            m = te["mean_z"]
            self.log(f"[tvae] {g} decoder torque RMSE ({te['split']}, z=mu): {m['rmse_Nm']:.3f} N m over 12 joints, "
                     f"{(m['rmse_active_joints_Nm'] or float('nan')):.3f} N m over active joints, "
                     f"{(m['rmse_over_std'] or float('nan')):.3f} of the torque std")
        self.log(f"[tvae] wrote {artifact_path}, {artifact_path.with_name('summary.json')}, {png}")
        return summary

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


class _Budget:
    """Wall-time budget of one ``run``: a stage's epochs end at its deadline, mid-epoch if need be
    (every stage makes at least one optimiser step, so no network is left untrained)."""

    def __init__(self, total_s: float | None, t_start: float):
        self.total_s, self.t_start = total_s, t_start

    def deadline(self, share_of_rest: float, reserve: float = 0.0) -> float | None:
        """A deadline ``share_of_rest`` of the way through what is left (minus a final reserve)."""
        if self.total_s is None:
            return None
        end = self.t_start + self.total_s * (1.0 - reserve)
        now = time.perf_counter()
        return now + max(0.0, end - now) * share_of_rest
