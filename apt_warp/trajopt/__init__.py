"""Trajectory-optimisation motion dataset (SPEC section 4): sagittal single-rigid-body model,
gait schedules, Bezier ground-reaction forces, batched Newton solve, joint-space conversion.

Readers of the dataset only need :func:`load_motion_dataset` (see :mod:`apt_warp.trajopt.io`).
"""

from apt_warp.trajopt.io import (
    DEFAULT_PATH,
    FORMAT_VERSION,
    MotionDataset,
    MotionDatasetError,
    load_motion_dataset,
    save_motion_dataset,
)

__all__ = [
    "DEFAULT_PATH",
    "FORMAT_VERSION",
    "MotionDataset",
    "MotionDatasetError",
    "load_motion_dataset",
    "save_motion_dataset",
]
