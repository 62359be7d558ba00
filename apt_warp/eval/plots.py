"""PNG of an evaluation: one panel per metric, bars per commanded speed, one bar per (terrain, gait mode,
tau_dec scale)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

PANELS = (
    ("success_rate", "success rate", (0.0, 1.05)),
    ("tracking_score", "distance tracking  (d_des - |d_des - d_real|) / d_des", None),
    ("inv_cot_mech", "1 / COT_mech  (m g sum d / sum E)", None),
    ("bound_fraction", "bound fraction (share of alive time)", (0.0, 1.05)),
)


def _value(run: dict, key: str) -> float:
    v = run.get(key)
    return np.nan if v is None else float(v)


def _key(run: dict) -> tuple[str, str, float]:
    """(terrain, gait mode, tau_dec scale) of a run; older JSONs without them: flat plane, ``auto``."""
    return run.get("terrain", "flat plane"), run.get("gait", "auto"), run["tau_dec_scale"]


def _series(runs: list) -> list[tuple[str, str, float]]:
    """The runs' distinct :func:`_key` in run order."""
    seen = []
    for r in runs:
        if _key(r) not in seen:
            seen.append(_key(r))
    return seen


def _label(key: tuple[str, str, float], terrains: bool, gaits: bool) -> str:
    t, g, s = key
    return ", ".join([*([t] if terrains else []), *([g] if gaits else []), f"tau_dec x {s:g}"])


def plot_eval(result: dict, path: str | Path) -> Path:
    """Write ``path`` from the evaluation JSON dict (``runs`` with ``speed_m_s``, ``tau_dec_scale`` and
    optionally ``gait``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = result["runs"]
    speeds = sorted({r["speed_m_s"] for r in runs})
    series = _series(runs)
    many_terrains, many_gaits = len({k[0] for k in series}) > 1, len({k[1] for k in series}) > 1
    width = 0.8 / max(len(series), 1)
    colors = plt.get_cmap("viridis")(np.linspace(0.15, 0.85, max(len(series), 1)))
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5))
    for ax, (key, title, ylim) in zip(axes.flat, PANELS):
        for k, sk in enumerate(series):
            by_speed = {r["speed_m_s"]: _value(r, key) for r in runs if _key(r) == sk}
            y = np.array([by_speed.get(v, np.nan) for v in speeds])
            x = np.arange(len(speeds)) + (k - (len(series) - 1) / 2) * width
            label = _label(sk, many_terrains, many_gaits)
            ax.bar(x, np.nan_to_num(y), width, color=colors[k], label=label)
            for xi, yi in zip(x, y):
                below = not np.isnan(yi) and yi < 0
                ax.annotate("n/a" if np.isnan(yi) else f"{yi:.2f}", (xi, 0 if np.isnan(yi) else yi),
                            ha="center", va="top" if below else "bottom", fontsize=7,
                            xytext=(0, -1 if below else 1), textcoords="offset points")
        ax.set_xticks(np.arange(len(speeds)), [f"{v:g}" for v in speeds])
        ax.set_xlabel("commanded speed vx [m/s]")
        ax.set_title(title, fontsize=10)
        ax.axhline(0.0, color="k", lw=0.6)
        if key == "tracking_score":
            ax.axhline(1.0, color="k", lw=0.8, ls="--")  # exact tracking
            lo, hi = ax.get_ylim()
            ax.set_ylim(min(lo, 0.0), max(hi, 1.1))
        if ylim is not None:
            ax.set_ylim(*ylim)
        ax.margins(y=0.08)
        ax.grid(axis="y", alpha=0.3)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper right", bbox_to_anchor=(0.99, 0.955), ncol=min(len(series), 4), fontsize=8,
               frameon=False)
    who = "student" if "student" in result else "teacher"
    where = result.get("terrain", "flat plane") if not many_terrains else "terrain lanes"
    fig.suptitle(f"{who} eval: {Path(result['checkpoint']).name} (iteration {result['iteration']}), {where}, "
                 f"friction {result['friction']:g}, {result['num_envs']} envs x {result['duration_s']:g} s",
                 fontsize=11, x=0.02, ha="left")
    fig.tight_layout(rect=(0, 0, 1, 0.93))  # the title, then the legend's row
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
