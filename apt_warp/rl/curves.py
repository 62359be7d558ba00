"""Learning curves of a teacher run, read from its tensorboard events, as one PNG.

The paper's Fig. 3C plots the velocity-tracking reward and the terrain level against iterations; the
other panels are what explains them (resets that moved a level, terminations, gait and torque
shares, return, episode length). Every process of a run (the first and each ``--resume``) writes its
own events file into the run directory, so the curves merge all files; a newer file replaces the older
ones' points from its first iteration on (a run resumed from an earlier checkpoint abandons what
followed that checkpoint).

``python -m apt_warp.rl.curves RUN_DIR [--out PNG]`` plots any run directory.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from kernels.rewards import REWARD_TERMS
from kernels.terminations import EPISODE_END_KEYS, EPISODE_ENDS

_WEIGHT = dict(REWARD_TERMS)  # a tracking term's reward per second peaks at its S3 weight

# (panel title, [(tag, label)]): tags as the env and rsl-rl's logger write them
PANELS: tuple[tuple[str, tuple[tuple[str, str], ...]], ...] = (
    ("velocity tracking [reward/s]",
     (("Episode_Reward/lin_vel_tracking", f"linear (max {_WEIGHT['lin_vel_tracking']:g})"),
      ("Episode_Reward/ang_vel_tracking", f"yaw rate (max {_WEIGHT['ang_vel_tracking']:g})"))),
    ("terrain curriculum", (("Curriculum/terrain_mean_level", "mean level index (0-1 flat, index k = paper level k - 1)"),
                            ("Curriculum/command_vx_max_m_s", "top of vx command [m/s]"))),
    ("share of resets", (("Curriculum/promoted_share", "promoted"), ("Curriculum/demoted_share", "demoted"),
                         ("Env/terminated_fraction", "terminated (per step)"))),
    ("gait and torque", (("Gait/bound_fraction", "bound selected"), ("Torque/decoder_share", "decoder torque share"))),
    ("return", (("Train/mean_reward", "mean episode return"),)),
    ("episode length [steps]", (("Train/mean_episode_length", "mean"),)),
    ("why episodes end [share of the ended]",
     tuple((key, name.replace("_", " ")) for key, name in zip(EPISODE_END_KEYS, EPISODE_ENDS))),
)
PNG_NAME = "training_curves.png"


def event_files(run_dir: str | Path) -> list[Path]:
    """The run's tensorboard event files, oldest first (by the creation time in their names, then mtime)."""
    files = list(Path(run_dir).glob("events.out.tfevents.*"))

    def when(p: Path) -> tuple[float, float]:
        parts = p.name.split(".")
        stamp = float(parts[3]) if len(parts) > 3 and parts[3].isdigit() else 0.0
        return stamp, p.stat().st_mtime

    return sorted(files, key=when)


def read_scalars(run_dir: str | Path, tags: list[str] | None = None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{tag: (iterations, values)}`` over every events file of ``run_dir``, sorted by iteration."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    merged: dict[str, dict[int, float]] = {}
    for f in event_files(run_dir):
        acc = EventAccumulator(str(f), size_guidance={"scalars": 0})  # 0: keep every point
        acc.Reload()
        for tag in acc.Tags().get("scalars", []):
            if tags is None or tag in tags:
                new = {int(e.step): float(e.value) for e in acc.Scalars(tag)}
                if not new:
                    continue
                start = min(new)  # a later process replaces the history from where it started
                old = {s: v for s, v in merged.get(tag, {}).items() if s < start}
                merged[tag] = {**old, **new}
    out = {}
    for tag, points in merged.items():
        steps = np.array(sorted(points), dtype=np.int64)
        out[tag] = (steps, np.array([points[s] for s in steps], dtype=np.float64))
    return out


def smooth(values: np.ndarray, weight: float) -> np.ndarray:
    """Tensorboard's display smoothing: an exponential moving average, debiased at the start."""
    out = np.empty(len(values))
    acc, norm = 0.0, 0.0
    for i, v in enumerate(values):
        acc = weight * acc + (1.0 - weight) * v
        norm = weight * norm + (1.0 - weight)
        out[i] = acc / norm
    return out


def plot_training_curves(run_dir: str | Path, path: str | Path | None = None, title: str | None = None,
                         smoothing: float = 0.9) -> Path:
    """Write the curves of ``run_dir`` to ``path`` (default ``RUN_DIR/training_curves.png``); returns it.
    Each series is drawn raw (faint) and smoothed as tensorboard does with ``smoothing``.

    Raises ``FileNotFoundError`` when the directory holds no events file, ``ValueError`` when none of
    the plotted tags is in them.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    if not event_files(run_dir):
        raise FileNotFoundError(f"{run_dir}: no tensorboard events file (events.out.tfevents.*)")
    wanted = [tag for _, series in PANELS for tag, _ in series]
    data = read_scalars(run_dir, wanted)
    if not data:
        raise ValueError(f"{run_dir}: the events files hold none of the plotted scalars {wanted}")
    cols = -(-len(PANELS) // 2)
    fig, axes = plt.subplots(2, cols, figsize=(5 * cols, 7.5), sharex=True)
    for ax in axes.flat[len(PANELS):]:
        ax.set_visible(False)
    for ax, (name, series) in zip(axes.flat, PANELS):
        for tag, label in series:
            if tag in data:
                steps, values = data[tag]
                line, = ax.plot(steps, values, lw=0.8, alpha=0.3)
                ax.plot(steps, smooth(values, smoothing), color=line.get_color(), lw=1.5, label=label)
        ax.set_title(name)
        ax.grid(alpha=0.3)
        if ax.has_data():
            ax.legend(fontsize=8)
        else:
            ax.text(0.5, 0.5, "not logged", ha="center", va="center", transform=ax.transAxes, color="gray")
    for ax in axes[-1]:
        ax.set_xlabel("PPO iteration")
    fig.suptitle(title or f"teacher training: {run_dir.name}")
    fig.tight_layout()
    path = Path(path) if path is not None else run_dir / PNG_NAME
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m apt_warp.rl.curves", description=__doc__.splitlines()[0])
    p.add_argument("run_dir", help="a --task teacher output directory (holds events.out.tfevents.*)")
    p.add_argument("--out", default=None, help=f"PNG path (default RUN_DIR/{PNG_NAME})")
    args = p.parse_args(argv)
    try:
        print(plot_training_curves(args.run_dir, args.out))
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
