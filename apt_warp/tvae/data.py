"""The motion dataset as the TVAE sees it: device tensors, 3-frame windows, train/val splits.

A window is ``(s_t, s_t+1, s_t+2)`` of ONE trajectory (rows ``start[i]:start[i]+length[i]``);
frames never cross a trajectory boundary. The dataset's trajectories are periodic gait cycles, so
with ``wrap=True`` a window that runs past the last row of its cycle continues at the cycle's first
row (``t + k mod length``): every row starts exactly one window. With ``wrap=False`` only the
``length - 2`` windows that fit are used.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from apt_warp.layouts import DECODER_GAITS, GAIT_ID, MOTION_STATE, TORQUE_DIM

DEFAULT_DATASET = Path("artifacts/dataset/motion.npz")


class DatasetMissingError(FileNotFoundError):
    """The motion dataset file does not exist; the message names the task that makes it."""


@dataclass
class MotionTensors:
    """Rows [T, ...] and per-trajectory arrays [N], all on one device."""

    states: torch.Tensor  # [T, 69] float32, MOTION_STATE layout
    torques: torch.Tensor  # [T, 12] float32 [N m]
    start: torch.Tensor  # [N] int64 first row of each trajectory
    length: torch.Tensor  # [N] int64 rows per trajectory
    gait: torch.Tensor  # [N] int64 GAIT_ID
    speed: torch.Tensor  # [N] float32 commanded forward speed [m/s]

    @property
    def device(self) -> torch.device:
        return self.states.device

    @property
    def num_trajectories(self) -> int:
        return int(self.start.shape[0])


def load_motion_file(path: str | Path):
    """Load the dataset file with the dataset stage's own reader; a clear error when it is missing."""
    path = Path(path)
    if not path.is_file():
        raise DatasetMissingError(
            f"motion dataset not found: {path}. Make it first with `python train.py --task dataset` "
            f"(or pass --dataset PATH to an existing motion.npz)."
        )
    from apt_warp.trajopt.io import load_motion_dataset

    return load_motion_dataset(path)


def to_tensors(ds, device: str | torch.device = "cpu", gaits: tuple[str, ...] = DECODER_GAITS) -> MotionTensors:
    """Check a MotionDataset-like object and copy the trajectories of ``gaits`` to ``device`` once.

    ``ds`` needs ``states [T,69]``, ``torques [T,12]`` and per-trajectory ``start``, ``length``,
    ``gait`` (GAIT_ID) and ``speed``. Trajectories of other gaits are dropped (the TVAE is the
    trot/bound prior); rows are not copied around, only the trajectory table is filtered.
    """
    states = np.asarray(ds.states, dtype=np.float32)
    torques = np.asarray(ds.torques, dtype=np.float32)
    start = np.asarray(ds.start, dtype=np.int64)
    length = np.asarray(ds.length, dtype=np.int64)
    gait = np.asarray(ds.gait, dtype=np.int64)
    speed = np.asarray(ds.speed, dtype=np.float32)
    if states.ndim != 2 or states.shape[1] != MOTION_STATE.dim:
        raise ValueError(f"dataset states must be [T, {MOTION_STATE.dim}], got {states.shape}")
    if torques.shape != (states.shape[0], TORQUE_DIM):
        raise ValueError(f"dataset torques must be [{states.shape[0]}, {TORQUE_DIM}], got {torques.shape}")
    n = start.shape[0]
    if not (length.shape == gait.shape == speed.shape == (n,)):
        raise ValueError("dataset start/length/gait/speed must all be [num_trajectories]")
    if n and (start.min() < 0 or (start + length).max() > states.shape[0] or length.min() < 1):
        raise ValueError("dataset trajectory table (start, length) does not fit the rows")
    keep = np.isin(gait, [GAIT_ID[g] for g in gaits])
    if not keep.any():
        raise ValueError(f"dataset has no trajectories of gaits {gaits}")
    dev = torch.device(device)

    def put(a):
        return torch.from_numpy(np.ascontiguousarray(a)).to(dev)

    return MotionTensors(put(states), put(torques), put(start[keep]), put(length[keep]), put(gait[keep]), put(speed[keep]))


def window_rows(start: torch.Tensor, length: torch.Tensor, frames: int = 3, wrap: bool = True):
    """Row indices of every window of the given trajectories.

    Returns ``rows [W, frames]`` int64 (``rows[w, k]`` is frame k of window w) and ``traj [W]``,
    the position in ``start`` of each window's trajectory. Built on the device of ``start``.
    """
    per = length if wrap else (length - frames + 1).clamp(min=0)
    traj = torch.repeat_interleave(torch.arange(len(start), device=start.device), per)
    first = torch.cumsum(per, 0) - per  # window number of each trajectory's first window
    t = torch.arange(len(traj), device=start.device) - first[traj]  # offset inside the trajectory
    k = torch.arange(frames, device=start.device)
    offs = t[:, None] + k[None, :]
    if wrap:
        offs = offs % length[traj][:, None]
    return start[traj][:, None] + offs, traj


def split_trajectories(
    gait: torch.Tensor, val_fraction: float, data_fraction: float, seed: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per gait, a fixed random validation set and a nested training subset.

    For one seed the validation trajectories do not depend on ``data_fraction`` and the training
    subsets are nested (1% is inside 10% is inside 50%), so the dataset-size ablation compares like
    with like. Each gait keeps at least one training trajectory. Returns (train_idx, val_idx).
    """
    g = np.random.default_rng(seed)
    gait_np = gait.cpu().numpy()
    train, val = [], []
    for gid in np.unique(gait_np):
        idx = np.flatnonzero(gait_np == gid)
        idx = idx[g.permutation(len(idx))]
        n_val = int(round(val_fraction * len(idx)))
        n_val = min(max(n_val, 1 if val_fraction > 0 else 0), len(idx) - 1)
        rest = idx[n_val:]
        n_train = max(1, int(np.ceil(data_fraction * len(rest) - 1e-9)))
        val.append(idx[:n_val])
        train.append(rest[:n_train])
    dev = gait.device
    return (
        torch.from_numpy(np.sort(np.concatenate(train))).to(dev),
        torch.from_numpy(np.sort(np.concatenate(val))).to(dev),
    )


def file_fingerprint(path: str | Path, data: MotionTensors | None = None) -> dict:
    """sha256 of the file plus sizes, to tie an artefact to the dataset that trained it."""
    from apt_warp.files import file_sha256

    path = Path(path)
    out = {"path": str(path), "sha256": file_sha256(path), "bytes": path.stat().st_size}
    if data is not None:
        out.update(tensor_summary(data))
    return out


def tensor_summary(data: MotionTensors) -> dict:
    gait = data.gait.cpu()
    rows = data.length.cpu()
    out = {"rows": int(data.states.shape[0]), "trajectories": data.num_trajectories}
    for name in DECODER_GAITS:
        sel = gait == GAIT_ID[name]
        out[f"{name}_trajectories"] = int(sel.sum())
        out[f"{name}_rows"] = int(rows[sel].sum())
    return out
