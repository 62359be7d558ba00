"""Command line of ``train.py``: parse (:mod:`apt_warp.tasks.command`), check the device, run the task,
print bad input as one line."""

from __future__ import annotations

import sys

from apt_warp.tasks.command import parse_args
from apt_warp.usage import UsageError


def check_device(device: str) -> None:
    """Fail early, with a clear message, when a CUDA device is asked for but not available."""
    if device == "cpu":
        return
    try:
        import warp as wp
    except ImportError:  # the torch-only stages (dataset, tvae) run without Warp: ask torch
        import torch

        names = [f"cuda:{i}" for i in range(torch.cuda.device_count())]
    else:
        from apt_warp.warp_init import init_warp

        init_warp()
        names = [str(d) for d in wp.get_cuda_devices()]
    wanted = "cuda:0" if device == "cuda" else device
    if wanted not in names:
        have = ", ".join(names) or "none"
        raise UsageError(f"--device {device}: no such CUDA device (available: {have}); use --device cpu")


def main(argv: list[str] | None = None) -> int:
    try:
        task, args = parse_args(argv)
        check_device(args.device)
        rc = task.run(args)
    except UsageError as e:
        print(f"train.py: error: {e}", file=sys.stderr)
        return 2
    return int(rc or 0)
