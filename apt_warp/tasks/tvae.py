"""``train.py --task tvae``: TVAE state encoder, then one torque decoder per gait (SPEC 5).

Reads the motion dataset of ``--task dataset``, writes under ``--out`` (default ``artifacts/tvae``):
``apt_module.pt`` (the artefact), ``checkpoint.pt`` (every epoch; ``--resume`` it), ``summary.json``
(losses, per-gait torque RMSE), ``latent_pca.png`` and ``tb/`` (tensorboard).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from apt_warp.tasks.registry import register_task

DEFAULT_OUT = Path("artifacts/tvae")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--dataset", default="artifacts/dataset/motion.npz", help="motion dataset (from --task dataset)")
    parser.add_argument("--data-fraction", type=float, default=None, help="share of trajectories to train on (ablation: 0.01 0.1 0.5 1.0)")
    parser.add_argument("--batch-size", type=int, default=None, help="override the preset's batch size (paper: 500)")
    parser.add_argument("--lr", type=float, default=None, help="override the preset's learning rate (paper: 1e-3)")
    parser.add_argument("--steps-per-epoch", type=int, default=None, help="cap on optimiser steps per epoch (default preset: 40)")
    parser.add_argument("--encoder-epochs", type=int, default=None, help="override encoder epochs (--max-iterations caps both stages)")
    parser.add_argument("--decoder-epochs", type=int, default=None, help="override decoder epochs")
    parser.add_argument("--time-budget-min", type=float, default=None, help="wall-time budget of the training: each stage stops at an epoch end to fit it")
    parser.add_argument("--no-progress", action="store_true", help="no tqdm bar (one line per epoch instead)")


def out_dir_of(out: str | None) -> Path:
    """``--out`` is a directory, or the artefact path ``.../name.pt`` (then its folder is used)."""
    if out is None:
        return DEFAULT_OUT
    p = Path(out)
    return p.parent if p.suffix == ".pt" else p


def make_config(args: argparse.Namespace):
    from dataclasses import replace

    from apt_warp.tvae.config import train_config

    cfg = train_config(getattr(args, "preset", "default"))
    over = {}
    for flag, key in (("data_fraction", "data_fraction"), ("batch_size", "batch_size"), ("lr", "lr"),
                      ("steps_per_epoch", "steps_per_epoch"), ("encoder_epochs", "encoder_epochs"),
                      ("decoder_epochs", "decoder_epochs")):
        value = getattr(args, flag, None)
        if value is not None:
            over[key] = value
    budget = getattr(args, "time_budget_min", None)
    if budget is not None:
        over["time_budget_s"] = 60.0 * budget
    cfg = replace(cfg, **over)
    cap = getattr(args, "max_iterations", None)
    if cap is not None:
        cfg = replace(cfg, encoder_epochs=min(cfg.encoder_epochs, cap), decoder_epochs=min(cfg.decoder_epochs, cap))
    return cfg


@register_task(
    "tvae",
    "TVAE state encoder + trot/bound torque decoders -> artifacts/tvae/apt_module.pt",
    add_arguments=add_arguments,
    presets=("default", "paper"),
    order=20,
)
def run(args: argparse.Namespace) -> int:
    import torch

    from apt_warp.usage import UsageError
    from apt_warp.tvae.config import TVAENetConfig
    from apt_warp.tvae.data import DatasetMissingError, file_fingerprint, load_motion_file, to_tensors
    from apt_warp.tvae.runner import TVAERunner

    dataset_path = Path(getattr(args, "dataset", None) or "artifacts/dataset/motion.npz")
    try:
        ds = load_motion_file(dataset_path)
        cfg = make_config(args)
    except (DatasetMissingError, ValueError) as e:
        raise UsageError(str(e)) from None
    device = torch.device(args.device)  # "cpu", "cuda" (the current CUDA device) or "cuda:N"
    data = to_tensors(ds, device)
    del ds
    info = file_fingerprint(dataset_path, data)
    out_dir = out_dir_of(getattr(args, "out", None))
    print(f"[tvae] dataset {dataset_path}: {info['trajectories']} trajectories "
          f"({info['trot_trajectories']} trot, {info['bound_trajectories']} bound), {info['rows']} rows; "
          f"device {device}; preset {args.preset}; encoder {cfg.encoder_epochs} epochs, decoders "
          f"{cfg.decoder_epochs} epochs, batch {cfg.batch_size}, lr {cfg.lr}, data fraction {cfg.data_fraction}")
    runner = TVAERunner(data, TVAENetConfig(), cfg, out_dir, seed=args.seed, dataset_info=info,
                        progress=not getattr(args, "no_progress", False))
    try:
        if getattr(args, "resume", None):
            try:
                runner.resume(args.resume)
            except (FileNotFoundError, ValueError) as e:
                raise UsageError(str(e)) from None
        out = getattr(args, "out", None)
        artifact = Path(out) if out and Path(out).suffix == ".pt" else out_dir / "apt_module.pt"
        summary = runner.run(artifact)
    finally:
        runner.close()
    return 0 if summary else 1
