"""PNG plots of a few trajectories per gait over one cycle, to see that the motions look right."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from apt_warp.layouts import GAIT_ID
from apt_warp.trajopt.config import DatasetConfig
from robots import LEGS

_LEG_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red")
_LEG_WIDTH = (3.2, 2.4, 1.6, 0.9)  # legs that move together overlap: the wider line stays visible


def pick_examples(arrays: dict, gait: str, speeds=(1.0, 3.5, 6.0)) -> np.ndarray:
    """Indices of the kept trajectories of ``gait`` closest to each target speed [m/s]."""
    idx = np.flatnonzero(arrays["gait"] == GAIT_ID[gait])
    if idx.size == 0:
        return idx
    sp = arrays["speed"][idx]
    return np.unique([idx[np.argmin(np.abs(sp - v))] for v in speeds])


def plot_gaits(arrays: dict, cfg: DatasetConfig, out_dir: Path, stem: str = "motion", samples: int = 200) -> list[Path]:
    """One PNG per gait (``<stem>_<gait>.png``): body height and pitch, GRFs, foot heights, joint
    angles and torques of up to three trajectories, re-solved on a dense time grid."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from apt_warp.trajopt.build import Robot, solve_batch
    from apt_warp.trajopt.motion import evaluate
    from apt_warp.trajopt.srb import ForceShapes

    robot = Robot.load(cfg.model.gravity_mps2)
    shapes = ForceShapes(cfg.model.grf_bezier)
    paths = []
    for gait in cfg.grid.gaits:
        sel = pick_examples(arrays, gait)
        if sel.size == 0:
            continue
        f64 = lambda k: arrays[k][sel].astype(np.float64)  # noqa: E731
        body, sol = solve_batch(gait, f64("speed"), f64("height"), f64("stance"), f64("swing"), cfg, robot, shapes)
        t = body.period[:, None] * np.linspace(0.0, 1.0, samples, endpoint=False)[None, :]
        mo = evaluate(body, sol.u, t, robot.leg, cfg.model.swing_height_m, cfg.model.swing_profile_c,
                      cfg.model.swing_lift_power)
        fig, axes = plt.subplots(6, sel.size, figsize=(4.6 * sel.size, 15), squeeze=False, sharex="col")
        for c in range(sel.size):
            tc = t[c]
            ax = axes[0, c]
            ax.plot(tc, mo.base_pos[c, :, 1], "k", label="base height z [m]")
            ax.set_title(f"{gait} v={body.speed[c]:.2f} m/s h={body.height[c]:.3f} m\n"
                         f"stance {body.stance[c]:.3f} s swing {body.swing[c]:.3f} s")
            ax2 = ax.twinx()
            ax2.plot(tc, np.degrees(mo.base_pos[c, :, 2]), "m--", label="pitch [deg] (+ nose down)")
            ax.legend(loc="upper left", fontsize=7)
            ax2.legend(loc="upper right", fontsize=7)
            for leg in range(4):
                col = _LEG_COLORS[leg]
                kw = dict(color=col, lw=_LEG_WIDTH[leg])
                axes[1, c].plot(tc, mo.grf[c, :, leg, 1], **kw, label=f"{LEGS[leg]} Fz")
                axes[1, c].plot(tc, mo.grf[c, :, leg, 0], **kw, ls=":", label=f"{LEGS[leg]} Fx")
                axes[2, c].plot(tc, 100 * (mo.foot_pos[c, :, leg, 1] - robot.leg.foot_radius_m), **kw, label=LEGS[leg])
                axes[3, c].plot(tc, mo.q[c, :, leg, 0], **kw, label=f"{LEGS[leg]} HFE")
                axes[3, c].plot(tc, mo.q[c, :, leg, 1], **kw, ls="--", label=f"{LEGS[leg]} KFE")
                axes[4, c].plot(tc, mo.tau[c, :, leg, 0], **kw, label=f"{LEGS[leg]} HFE")
                axes[5, c].plot(tc, mo.tau[c, :, leg, 1], **kw, ls="--", label=f"{LEGS[leg]} KFE")
            axes[1, c].set_ylabel("GRF [N]")
            axes[2, c].set_ylabel("foot height [cm]")
            axes[3, c].set_ylabel("joint angle [rad]")
            axes[4, c].set_ylabel("HFE torque [N m]")
            axes[5, c].set_ylabel("KFE torque [N m]")
            axes[5, c].set_xlabel("time in cycle [s]")
            for r in range(1, 6):
                axes[r, c].legend(fontsize=6, ncol=2)
                axes[r, c].grid(alpha=0.3)
        fig.tight_layout()
        path = Path(out_dir) / f"{stem}_{gait}.png"
        fig.savefig(path, dpi=80)
        plt.close(fig)
        paths.append(path)
    return paths
