#!/usr/bin/env python3
"""Dataset-size ablation of the TVAE state encoder (paper, "Effect of dataset size").

Trains the encoder on 1%, 10%, 50% and 100% of the training trajectories with the same number of
epochs (an epoch is one pass over that subset, as in the paper), evaluates every epoch on the same
held-out trajectories, and plots the encoder loss (recon + 0.1 KL) per epoch for each fraction.
Writes ``experiments/results/tvae_data_ablation.{json,png}``.

    python -m experiments.tvae_data_ablation                                # CPU size, synthetic if no dataset
    python -m experiments.tvae_data_ablation --dataset artifacts/dataset/motion.npz --max-trajectories 2000
    python -m experiments.tvae_data_ablation --device cuda --epochs 50 --max-trajectories 0   # full dataset
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import asdict, replace
from pathlib import Path

FRACTIONS = (0.01, 0.1, 0.5, 1.0)


def _subsample(ds, max_traj: int, seed: int):
    """Keep ``max_traj`` random trajectories (half per gait where possible); rows stay in place."""
    import numpy as np

    if max_traj <= 0 or ds.start.shape[0] <= max_traj:
        return ds
    rng = np.random.default_rng(seed)
    keep = []
    gaits = np.unique(ds.gait)
    for g in gaits:
        idx = np.flatnonzero(ds.gait == g)
        keep.append(rng.choice(idx, size=min(len(idx), max_traj // len(gaits)), replace=False))
    keep = np.sort(np.concatenate(keep))
    for name in ("start", "length", "gait", "speed"):
        setattr(ds, name, getattr(ds, name)[keep])
    return ds


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", default="artifacts/dataset/motion.npz", help="motion dataset; synthetic if missing")
    ap.add_argument("--synthetic", type=int, default=1000, help="trajectories per gait of the synthetic fallback")
    ap.add_argument("--max-trajectories", type=int, default=2000, help="use at most this many trajectories (0: all)")
    ap.add_argument("--epochs", type=int, default=12)
    ap.add_argument("--batch-size", type=int, default=500)
    ap.add_argument("--fractions", type=float, nargs="+", default=list(FRACTIONS))
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--label", default=None, help="machine label for the JSON, e.g. 'CPU, 2 cores'")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "tvae_data_ablation"))
    args = ap.parse_args(argv)

    import torch

    from apt_warp.tvae.config import TVAENetConfig, TVAETrainConfig
    from apt_warp.tvae.data import load_motion_file, to_tensors
    from apt_warp.tvae.runner import TVAERunner
    from apt_warp.tvae.synthetic import make_synthetic_motion

    if args.threads:
        torch.set_num_threads(args.threads)
    if Path(args.dataset).is_file():
        ds = load_motion_file(args.dataset)
        grid = ds.meta.get("config", {}).get("grid", {})
        source = f"trajopt dataset ({ds.meta.get('preset', '?')} preset, {grid.get('samples_per_bin', '?')} per bin and gait)"
    else:
        ds, source = make_synthetic_motion(trajectories_per_gait=args.synthetic, seed=args.seed), "synthetic"
        print(f"{args.dataset} not found: using a synthetic dataset ({args.synthetic} trajectories per gait)")
    ds = _subsample(ds, args.max_trajectories, args.seed)
    data = to_tensors(ds, args.device)
    net = TVAENetConfig()
    base = TVAETrainConfig(batch_size=args.batch_size, encoder_epochs=args.epochs, decoder_epochs=0,
                           val_fraction=0.1, pca_points=10, log_every_steps=10**9)
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for frac in args.fractions:
            cfg = replace(base, data_fraction=frac)
            t = time.perf_counter()
            r = TVAERunner(data, net, cfg, Path(tmp) / f"f{frac}", seed=args.seed, tensorboard=False, progress=False,
                           log=lambda *_: None)
            r.run(finish=False)  # the task's own loop; decoder_epochs=0 trains the encoder only
            hist = [{"epoch": h["epoch"], "train_loss": h["loss"], "val_loss": h["val_loss"], "val_recon": h["val_recon"],
                     "val_kl": h["val_kl"], "steps": h["steps"], "wall_s": h["wall_s"]} for h in r.history["encoder"]]
            wall = time.perf_counter() - t
            runs.append({"fraction": frac, "train_trajectories": len(r.train_traj), "train_windows": len(r.train_w),
                         "val_windows": min(len(r.val_w), cfg.val_max_windows), "wall_s": wall, "history": hist,
                         "final_train_loss": hist[-1]["train_loss"], "final_val_loss": hist[-1]["val_loss"]})
            print(f"fraction {frac:5.2f}: {len(r.train_w):7d} windows, {hist[-1]['steps']:5d} steps/epoch, "
                  f"final train loss {hist[-1]['train_loss']:8.3f}, val loss {hist[-1]['val_loss']:8.3f} ({wall:.0f} s)")

    finals = [r["final_val_loss"] for r in runs]
    monotone = all(a > b for a, b in zip(finals, finals[1:]))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    payload = {"label": args.label or args.device, "device": args.device, "threads": torch.get_num_threads(),
               "dataset": source, "dataset_path": str(args.dataset), "trajectories": int(data.num_trajectories), "rows": int(data.length.sum()),
               "epochs": args.epochs, "train_config": asdict(base), "net_config": asdict(net), "seed": args.seed,
               "final_val_loss_decreases_with_data": monotone, "runs": runs}
    out.with_suffix(".json").write_text(json.dumps(payload, indent=2))
    _plot(runs, out.with_suffix(".png"), f"{payload['label']}, {source}, {data.num_trajectories} trajectories")
    print(f"final validation loss falls as data grows: {monotone}")
    print(f"wrote {out.with_suffix('.json')} and {out.with_suffix('.png')}")
    return 0


def _plot(runs, path: Path, subtitle: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
    for r in runs:
        ep = [h["epoch"] for h in r["history"]]
        line, = ax.plot(ep, [h["train_loss"] for h in r["history"]], label=f"{100 * r['fraction']:g}% train")
        ax.plot(ep, [h["val_loss"] for h in r["history"]], "--", color=line.get_color(), label=f"{100 * r['fraction']:g}% held-out")
    ax.set_yscale("log")
    ax.set_xlabel("epoch (one pass over the fraction's windows)")
    ax.set_ylabel("encoder loss: sum sq. recon + 0.1 KL")
    ax.set_title(f"TVAE encoder loss vs dataset fraction\n{subtitle}", fontsize=10)
    ax.legend(ncol=2, fontsize=8)
    ax.grid(alpha=0.3, which="both")
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
