"""Do the reference trajectories already make the trot pay more joint-acceleration penalty than the bound?

    python -m experiments.gait_joint_acceleration --dataset artifacts/dataset/motion.npz    # CPU, seconds

In RL training the S3 term joint_acceleration (weight -1e-5, per second, qdd = (qd_t - qd_{t-1}) / 0.01 s
at the 100 Hz policy rate, apt_warp/env/buffers.py) costs a policy forced to trot far more than one that
bounds. This probe measures the same quantity, r_acc = sum over the 12 joints of qdd_i^2 [(rad/s^2)^2], on
the motion dataset itself (``train.py --task dataset``), per gait and per speed bin of the dataset's grid
(GridConfig: 1 m/s bins from speed_min_mps). qd is MOTION_STATE ``joint_vel`` at 100 Hz (``meta.dt_s``);
qdd is the forward difference over one frame inside each trajectory, never across two of them. Every
trajectory is one periodic cycle of period T = stance + swing sampled at t = 0, dt, .., (L-1) dt with
L = ceil(T / dt), so the step across the cycle boundary is taken from ``joint_vel_hist2`` of row 1, which
is qd(T - dt): (qd(0) - qd(T - dt)) / dt, a difference over exactly one frame as the env takes it
(``--no-wrap`` drops it). Per (gait, bin): trajectories, mean r_acc per step (steps pooled), that times
1e-5 (the per-second penalty at S3's weight), the interior-only mean (no wrap step) as a check, the HFE
and KFE shares, and the mean positive mechanical power sum_i max(tau_i qd_i, 0) per step. A second table
gives trot minus bound per bin. The dataset is 2-D: HAA joints are 0 throughout.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from bench.common import print_table
from experiments import write_cpu_rows
from kernels.rewards import REWARD_TERMS

S3_WEIGHT = -dict(REWARD_TERMS)["joint_acceleration"]  # per second
COLUMNS = [("gait", "gait", "s"), ("speed_bin", "bin [m/s]", "s"), ("trajectories", "n", "d"),
           ("steps", "steps", "d"), ("r_acc", "r_acc [(rad/s2)2]", ".4g"), ("penalty_per_s", "1e-5 r_acc /s", ".3f"),
           ("r_acc_interior", "r_acc no wrap", ".4g"), ("hfe_share", "HFE", ".2f"), ("kfe_share", "KFE", ".2f"),
           ("pos_power_w", "P+ [W]", ".1f")]
DELTA_COLUMNS = [("speed_bin", "bin [m/s]", "s"), ("r_acc_trot", "r_acc trot", ".4g"),
                 ("r_acc_bound", "r_acc bound", ".4g"), ("penalty_delta_per_s", "trot - bound 1e-5 r_acc /s", ".3f"),
                 ("ratio", "trot / bound", ".2f"), ("pos_power_delta_w", "trot - bound P+ [W]", ".1f")]


def trajectory_differences(qd: np.ndarray, start: np.ndarray, length: np.ndarray, dt: float,
                           prev: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Forward differences (qd[k+1] - qd[k]) / dt inside each trajectory ``start[i]:start[i]+length[i]``
    of ``qd`` [T, J], never across two trajectories; returns (qdd [M, J], trajectory index [M]).

    With ``prev`` [N, J], the value one frame before each trajectory's first row (the periodic wrap),
    each trajectory also gets (qd[start] - prev) / dt, so it contributes ``length`` rows, else ``length - 1``.
    """
    qd = np.asarray(qd, dtype=np.float64)
    start, length = np.asarray(start, dtype=np.int64), np.asarray(length, dtype=np.int64)
    owner = np.repeat(np.arange(start.shape[0]), length)  # trajectory of every row, rows in trajectory order
    rows = np.concatenate([np.arange(s, s + n) for s, n in zip(start, length)]) if start.size else np.zeros(0, int)
    last = np.concatenate([[False], owner[1:] != owner[:-1]])  # row k starts a new trajectory
    inside = ~last[1:]  # pair (rows[k], rows[k+1]) lies within one trajectory
    qdd = (qd[rows[1:]] - qd[rows[:-1]])[inside] / dt
    who = owner[1:][inside]
    if prev is not None:
        wrap = (qd[start] - np.asarray(prev, dtype=np.float64)) / dt
        qdd, who = np.concatenate([wrap, qdd]), np.concatenate([np.arange(start.shape[0]), who])
        order = np.argsort(who, kind="stable")
        qdd, who = qdd[order], who[order]
    return qdd, who


def speed_bins(speed: np.ndarray, grid: dict) -> tuple[np.ndarray, list[str]]:
    """Bin index of every trajectory on the dataset's grid (GridConfig fields) and the bins' labels."""
    lo, width = float(grid["speed_min_mps"]), float(grid["speed_bin_mps"])
    nb = int(round((float(grid["speed_max_mps"]) - lo) / width))
    idx = np.clip(np.floor((np.asarray(speed, dtype=np.float64) - lo) / width).astype(int), 0, nb - 1)
    return idx, [f"{lo + b * width:+g}..{lo + (b + 1) * width:+g}" for b in range(nb)]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dataset", default="artifacts/dataset/motion.npz", help="motion.npz of train.py --task dataset")
    p.add_argument("--no-wrap", action="store_true", help="no difference across the cycle boundary")
    p.add_argument("--out", default=None)
    args = p.parse_args()

    from apt_warp.layouts import GAITS, MOTION_STATE
    from apt_warp.trajopt.io import load_motion_dataset

    ds = load_motion_dataset(args.dataset)
    dt = float(ds.meta["dt_s"])
    hist = int(ds.meta["config"]["model"]["hist_steps"])
    if hist != 2:
        p.error(f"the wrap step reads joint_vel_hist2 as qd two frames back; this dataset has hist_steps {hist}")
    qd = ds.states[:, MOTION_STATE["joint_vel"]]
    if (ds.length < 2).any():
        p.error("a trajectory shorter than 2 frames")
    prev = ds.states[ds.start + 1, MOTION_STATE["joint_vel_hist2"]]  # qd(T - dt) of each cycle
    qdd, who = trajectory_differences(qd, ds.start, ds.length, dt, None if args.no_wrap else prev)
    qdd_in, who_in = trajectory_differences(qd, ds.start, ds.length, dt)
    acc2 = (qdd**2).reshape(-1, 4, 3)  # legs x (HAA, HFE, KFE)
    r_acc, r_in = acc2.sum((1, 2)), (qdd_in**2).sum(1)
    power = np.maximum(ds.torques.astype(np.float64) * qd, 0.0).sum(1)
    row_owner = np.repeat(np.arange(ds.num_trajectories), ds.length)
    bins, labels = speed_bins(ds.speed, ds.meta["config"]["grid"])

    rows = []
    for g in sorted(set(ds.gait.tolist())):
        for b, label in enumerate(labels):
            sel = (ds.gait == g) & (bins == b)
            if not sel.any():
                continue
            m, m_in, m_row = sel[who], sel[who_in], sel[row_owner]
            r = float(r_acc[m].mean())
            rows.append({"gait": GAITS[g], "gait_id": int(g), "speed_bin": label, "bin": b,
                         "trajectories": int(sel.sum()), "steps": int(m.sum()),
                         "mean_speed_m_s": float(ds.speed[sel].mean()), "r_acc": r,
                         "penalty_per_s": S3_WEIGHT * r, "r_acc_interior": float(r_in[m_in].mean()),
                         "haa_share": float(acc2[m][:, :, 0].sum() / acc2[m].sum()),
                         "hfe_share": float(acc2[m][:, :, 1].sum() / acc2[m].sum()),
                         "kfe_share": float(acc2[m][:, :, 2].sum() / acc2[m].sum()),
                         "pos_power_w": float(power[m_row].mean())})
    deltas = trot_minus_bound(rows)
    out = write_cpu_rows("gait_joint_acceleration", args, rows, COLUMNS, dataset=str(args.dataset), dt_s=dt,
                         weight=S3_WEIGHT, deltas=deltas)
    print("trot minus bound:")
    print_table(deltas, DELTA_COLUMNS)
    print(f"(in {out})")
    return 0


def trot_minus_bound(rows: list[dict]) -> list[dict]:
    by = {(r["gait"], r["bin"]): r for r in rows}
    deltas = []
    for (gait, b), t in sorted(by.items(), key=lambda kv: kv[0][1]):
        if gait != "trot" or ("bound", b) not in by:
            continue
        bd = by[("bound", b)]
        deltas.append({"speed_bin": t["speed_bin"], "r_acc_trot": t["r_acc"], "r_acc_bound": bd["r_acc"],
                       "penalty_delta_per_s": t["penalty_per_s"] - bd["penalty_per_s"],
                       "ratio": t["r_acc"] / bd["r_acc"], "pos_power_delta_w": t["pos_power_w"] - bd["pos_power_w"]})
    return deltas


if __name__ == "__main__":
    sys.exit(main())
