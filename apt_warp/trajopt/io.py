"""The motion dataset file: one versioned ``.npz`` written by ``train.py --task dataset``.

Layout of the file (every array a top-level key of the archive):

- ``states``   [T, 69] float32, rows follow :data:`apt_warp.layouts.MOTION_STATE`, 100 Hz.
- ``torques``  [T, 12] float32, project joint order (:data:`robots.JOINT_NAMES`) [N m].
- per trajectory (N of them): ``start`` int64 and ``length`` int64 (rows ``start:start+length``
  of ``states``/``torques``), ``gait`` int8 (:data:`apt_warp.layouts.GAIT_ID`), and float32
  ``speed`` [m/s], ``height`` [m], ``stance`` [s], ``swing`` [s], ``residual`` (periodicity cost).
- ``format_version`` int64 scalar and ``meta``: a JSON string (format version, robot parameters,
  grid, seed, ...), decoded to a dict on load.

Readers use :func:`load_motion_dataset`; it refuses files of another format version and
truncated or inconsistent files with a message that says what to do.
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from apt_warp.layouts import MOTION_STATE, TORQUE_DIM

FORMAT_VERSION = 1
"""Bump when the meaning or layout of any key changes; old files are then refused."""

DEFAULT_PATH = Path("artifacts/dataset/motion.npz")

_PER_TRAJ_DTYPES: dict[str, type] = {
    "start": np.int64,
    "length": np.int64,
    "gait": np.int8,
    "speed": np.float32,
    "height": np.float32,
    "stance": np.float32,
    "swing": np.float32,
    "residual": np.float32,
}
_REQUIRED_KEYS = ("format_version", "meta", "states", "torques", *_PER_TRAJ_DTYPES)


class MotionDatasetError(ValueError):
    """The file is not a usable motion dataset (wrong version, truncated, inconsistent)."""


@dataclass
class MotionDataset:
    """A whole motion dataset in memory; see the module docstring for shapes and units."""

    states: np.ndarray
    torques: np.ndarray
    start: np.ndarray
    length: np.ndarray
    gait: np.ndarray
    speed: np.ndarray
    height: np.ndarray
    stance: np.ndarray
    swing: np.ndarray
    residual: np.ndarray
    meta: dict = field(default_factory=dict)

    @property
    def num_trajectories(self) -> int:
        return int(self.start.shape[0])

    @property
    def num_steps(self) -> int:
        return int(self.states.shape[0])

    def trajectory(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """(states [L, 69], torques [L, 12]) of trajectory ``i``."""
        s = slice(int(self.start[i]), int(self.start[i] + self.length[i]))
        return self.states[s], self.torques[s]


def _check(ds: MotionDataset, where: str) -> None:
    """Raise MotionDatasetError unless shapes, dtypes and index ranges are consistent."""
    if ds.states.ndim != 2 or ds.states.shape[1] != MOTION_STATE.dim:
        raise MotionDatasetError(f"{where}: states must be [T, {MOTION_STATE.dim}], got {ds.states.shape}")
    if ds.torques.shape != (ds.states.shape[0], TORQUE_DIM):
        raise MotionDatasetError(
            f"{where}: torques must be [T, {TORQUE_DIM}] with T = {ds.states.shape[0]}, got {ds.torques.shape}"
        )
    n = ds.start.shape[0] if ds.start.ndim == 1 else -1
    for name in _PER_TRAJ_DTYPES:
        a = getattr(ds, name)
        if a.ndim != 1 or a.shape[0] != n:
            raise MotionDatasetError(f"{where}: {name} must be a 1-d array of {n} trajectories, got {a.shape}")
    if n and (ds.start.min() < 0 or ds.length.min() <= 0 or (ds.start + ds.length).max() > ds.states.shape[0]):
        raise MotionDatasetError(f"{where}: start/length index rows outside states [0, {ds.states.shape[0]})")


def save_motion_dataset(
    path: str | Path,
    *,
    states: np.ndarray,
    torques: np.ndarray,
    start: np.ndarray,
    length: np.ndarray,
    gait: np.ndarray,
    speed: np.ndarray,
    height: np.ndarray,
    stance: np.ndarray,
    swing: np.ndarray,
    residual: np.ndarray,
    meta: dict | None = None,
    compress: bool = False,
) -> Path:
    """Write a motion dataset to ``path`` (``.npz``) and return the path.

    Arrays are cast to the file dtypes. The file is written next to its final name and renamed
    at the end, so an interrupted run never leaves a half-written dataset under ``path``.
    """
    ds = MotionDataset(
        states=np.ascontiguousarray(states, dtype=np.float32),
        torques=np.ascontiguousarray(torques, dtype=np.float32),
        **{k: np.asarray(v, dtype=_PER_TRAJ_DTYPES[k]) for k, v in dict(
            start=start, length=length, gait=gait, speed=speed, height=height,
            stance=stance, swing=swing, residual=residual).items()},
        meta=dict(meta or {}),
    )
    _check(ds, str(path))
    ds.meta["format_version"] = FORMAT_VERSION
    path = Path(path)
    if path.suffix != ".npz":
        raise ValueError(f"motion dataset path must end in .npz, got {path}")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    arrays = {k: getattr(ds, k) for k in ("states", "torques", *_PER_TRAJ_DTYPES)}
    writer = np.savez_compressed if compress else np.savez
    writer(tmp, format_version=np.int64(FORMAT_VERSION), meta=np.array(json.dumps(ds.meta)), **arrays)
    os.replace(tmp, path)
    return path


def load_motion_dataset(path: str | Path = DEFAULT_PATH) -> MotionDataset:
    """Read a dataset written by :func:`save_motion_dataset`.

    Raises FileNotFoundError (naming the task that makes the file) when it is missing and
    :class:`MotionDatasetError` when it is truncated, of another format version, or inconsistent.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"motion dataset not found: {path}; make it with `python train.py --task dataset`")
    hint = "regenerate it with `python train.py --task dataset`"
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in _REQUIRED_KEYS if k not in z.files]
            if missing:
                raise MotionDatasetError(f"{path}: not a motion dataset (missing keys {missing}); {hint}")
            version = int(z["format_version"])
            if version != FORMAT_VERSION:
                raise MotionDatasetError(
                    f"{path}: motion dataset format version {version}, this code reads version "
                    f"{FORMAT_VERSION}; {hint}"
                )
            meta = json.loads(str(z["meta"]))
            arrays = {k: z[k] for k in ("states", "torques", *_PER_TRAJ_DTYPES)}
    except MotionDatasetError:
        raise
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError) as e:
        # A truncated npz shows up as a bad zip (central directory gone) or a short member read.
        raise MotionDatasetError(f"{path}: cannot read the motion dataset (truncated or corrupt: {e}); {hint}") from e
    for k, dt in (("states", np.float32), ("torques", np.float32), *_PER_TRAJ_DTYPES.items()):
        if arrays[k].dtype != dt:
            raise MotionDatasetError(f"{path}: {k} has dtype {arrays[k].dtype}, expected {np.dtype(dt)}; {hint}")
    ds = MotionDataset(**arrays, meta=meta)
    _check(ds, str(path))
    return ds
