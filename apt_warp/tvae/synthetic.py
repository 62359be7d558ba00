"""Small synthetic motion datasets with the dataset stage's layout, for tests and benchmarks.

Each trajectory is one periodic cycle: every state feature is a speed-dependent offset plus a
sinusoid of the cycle phase whose amplitude and phase depend on the gait and the speed; the
torques are a fixed smooth function of the same phase (HAA torques zero, as in the 2D data).
It only has to look like gait cycles to the networks, not be physical.
"""

from __future__ import annotations

import numpy as np

from apt_warp.layouts import GAIT_ID, MOTION_STATE, TORQUE_DIM

HAA = np.arange(0, TORQUE_DIM, 3)


def make_synthetic_motion(
    trajectories_per_gait: int = 40,
    length: int | tuple[int, int] = (28, 34),
    gaits: tuple[str, ...] = ("trot", "bound"),
    speed_range: tuple[float, float] = (-2.0, 7.0),
    seed: int = 0,
):
    """A :class:`apt_warp.trajopt.io.MotionDataset` of sinusoidal gait cycles."""
    from apt_warp.trajopt.io import MotionDataset

    rng = np.random.default_rng(seed)
    fixed = np.random.default_rng(1234)  # the same gait "signatures" for every seed
    d = MOTION_STATE.dim
    sig = {g: (fixed.normal(size=d), fixed.uniform(0, 2 * np.pi, size=d), fixed.normal(size=(TORQUE_DIM, 4)))
           for g in gaits}
    offset_per_speed = fixed.normal(size=d) * 0.3
    states, torques, start, lens, gait_ids, speeds = [], [], [], [], [], []
    row = 0
    for g in gaits:
        amp, phase, tq = sig[g]
        for _ in range(trajectories_per_gait):
            n = int(rng.integers(length[0], length[1] + 1)) if isinstance(length, tuple) else int(length)
            v = float(rng.uniform(*speed_range))
            phi = 2 * np.pi * np.arange(n) / n
            s = offset_per_speed * v + amp * (1 + 0.1 * v) * np.sin(phi[:, None] + phase + 0.05 * v)
            s += 0.02 * rng.normal(size=s.shape)
            basis = np.stack([np.sin(phi), np.cos(phi), np.sin(2 * phi), np.cos(2 * phi)], 1)
            t = 10.0 * (1 + 0.1 * v) * basis @ tq.T
            t[:, HAA] = 0.0
            states.append(s)
            torques.append(t)
            start.append(row)
            lens.append(n)
            gait_ids.append(GAIT_ID[g])
            speeds.append(v)
            row += n
    k = len(start)
    return MotionDataset(
        states=np.concatenate(states).astype(np.float32),
        torques=np.concatenate(torques).astype(np.float32),
        start=np.asarray(start, np.int64),
        length=np.asarray(lens, np.int64),
        gait=np.asarray(gait_ids, np.int8),
        speed=np.asarray(speeds, np.float32),
        height=np.full(k, 0.47, np.float32),
        stance=np.full(k, 0.16, np.float32),
        swing=np.full(k, 0.18, np.float32),
        residual=np.zeros(k, np.float32),
        meta={"synthetic": True, "seed": seed},
    )


def save_synthetic_motion(path, **kwargs):
    """Write :func:`make_synthetic_motion` to ``path`` with the dataset stage's writer."""
    from apt_warp.trajopt.io import save_motion_dataset

    ds = make_synthetic_motion(**kwargs)
    fields = ("states", "torques", "start", "length", "gait", "speed", "height", "stance", "swing", "residual")
    return save_motion_dataset(path, **{f: getattr(ds, f) for f in fields}, meta=ds.meta)
