"""``train.py --task bc``: behaviour cloning of the dataset's decoder trot onto the teacher actor
(:mod:`apt_warp.rl.bc`; docs/teacher.md, "A cloned trot as the starting actor").

Reads the motion dataset (``--dataset``, from ``--task dataset``) and the TVAE artefact (``--decoders``;
default as the teacher's: ``artifacts/tvae/apt_module.pt``, else the shipped one), and writes under
``--out`` (default ``artifacts/bc``): ``bc_policy.pt``, a policy file of the checkpoint module
(``--task eval --checkpoint``, ``--task teacher --init-policy``), ``bc_summary.json`` (samples,
per-epoch losses, the closed-loop evaluation) and ``resolved_config.json``. ``--preset pretrained``
is the shipped ``pretrained/bc/`` (2-3 min on 2 CPU cores); the default a CPU check in well under a
minute. Any ``BcConfig`` field: ``--set bc.FIELD=VALUE``; the eval envs' dynamics: ``--set env.*``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from apt_warp.tasks.registry import register_task

DEFAULT_OUT = Path("artifacts/bc")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from apt_warp.trajopt.io import DEFAULT_PATH as DEFAULT_DATASET

    parser.add_argument("--dataset", default=str(DEFAULT_DATASET), help="motion dataset (from --task dataset)")
    parser.add_argument("--decoders", default=None, help="TVAE artefact: encoder and frozen decoders")


def _shown(path: Path) -> str:
    """``path`` relative to the repository where it lies inside it (what the shipped files record)."""
    root = Path(__file__).resolve().parents[2]
    p = path.resolve()
    return str(p.relative_to(root)) if p.is_relative_to(root) else str(path)


@register_task("bc", "behaviour cloning of the dataset's decoder trot onto the teacher actor -> artifacts/bc/bc_policy.pt",
               add_arguments=add_arguments, presets=("default", "pretrained"), settable=("bc", "env"))
def run(args: argparse.Namespace) -> int:
    import dataclasses
    import json

    import torch

    from apt_warp.usage import UsageError, apply_sets
    from apt_warp.config_set import write_resolved_config
    from apt_warp.env.config import EnvConfig
    from apt_warp.files import file_sha256
    from apt_warp.rl.bc import PRESETS, BcConfig, Sources, clone, collect_all, eval_rows
    from apt_warp.rl.checkpoint import write_actor_file
    from apt_warp.tvae.source import decoders_source
    from apt_warp.trajopt.io import MotionDatasetError, load_motion_dataset
    from apt_warp.tvae.artifact import load_encoder
    from apt_warp.tvae.frozen import FrozenDecoders
    from apt_warp.warp_init import init_warp

    if args.device != "cpu":
        raise UsageError("--task bc runs on the CPU (its envs are small); drop --device")
    try:
        cfg = BcConfig(**PRESETS[args.preset])
    except ValueError as e:
        raise UsageError(str(e)) from None
    if args.num_envs is not None:
        cfg = dataclasses.replace(cfg, num_envs=args.num_envs)
    if args.max_iterations is not None:
        cfg = dataclasses.replace(cfg, epochs=args.max_iterations)
    cfg = apply_sets(cfg, args, "bc")
    fixed = {"num_envs": "bc.num_envs / bc.eval_envs", "device": "the CPU", "seed": "--seed"}
    env_cfg = apply_sets(EnvConfig(), args, "env", fixed=fixed)
    init_warp()
    artefact = Path(decoders_source(args))
    if not artefact.is_file():
        raise UsageError(f"TVAE artefact not found: {artefact}. Make it with `python train.py --task tvae` or pass "
                         f"--decoders PATH")
    try:
        ds = load_motion_dataset(args.dataset)
    except (FileNotFoundError, MotionDatasetError) as e:
        raise UsageError(f"--dataset: {e}. Make it with `python train.py --task dataset`") from None
    src = Sources(dataset=ds, encoder=load_encoder(artefact), decoders=FrozenDecoders.from_artifact(artefact),
                  env_cfg=env_cfg)
    out = Path(args.out) if args.out else DEFAULT_OUT
    write_resolved_config(out, {"bc": cfg, "env": env_cfg}, getattr(args, "set", []), "bc")

    t0 = time.perf_counter()
    data, collected = collect_all(src, cfg, args.seed)
    collect_s = time.perf_counter() - t0
    actor, train_cfg, history = clone(data, cfg, args.seed)
    clone_s = time.perf_counter() - t0 - collect_s
    samples = int(data["label"].shape[0])
    print(f"[bc] {samples} samples; collect {collect_s:.0f} s, clone {clone_s:.0f} s")
    record = {"decoders": _shown(artefact), "decoders_sha256": file_sha256(artefact), "dataset": args.dataset,
              "seed": args.seed, "bc_cfg": dataclasses.asdict(cfg), "env_cfg": env_cfg.to_dict(),
              "made_by": "train.py --task bc"}
    policy = write_actor_file(out / "bc_policy.pt", actor.state_dict(), train_cfg, record,
                              {"made_by": "train.py --task bc", "samples": samples})
    rows = eval_rows(src, actor, cfg, args.seed) if cfg.eval_s > 0 else []
    summary = {"decoders": record["decoders"], "dataset": args.dataset, "seed": args.seed,
               "bc_cfg": record["bc_cfg"], "collected": collected, "samples": samples, "collect_s": collect_s,
               "clone_s": clone_s, "history": history, "rows": rows, "policy_file": str(policy),
               "torch_threads": torch.get_num_threads()}
    (out / "bc_summary.json").write_text(json.dumps(summary, indent=1))
    first, last = history[0], history[-1]
    print(f"[bc] action MSE {first['train_mse']:.4f} (epoch 1) -> train {last['train_mse']:.4f} / held-out "
          f"{last['val_mse']:.4f} (epoch {last['epoch']}); wrote {policy} and {out / 'bc_summary.json'}")
    return 0
