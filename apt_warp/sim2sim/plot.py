"""PNG of a sim-to-sim comparison: per metric, bars per (terrain, commanded speed), MuJoCo beside Newton."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from apt_warp.eval.plots import PANELS

SIM2SIM_PANELS = (*PANELS, ("mean_speed_m_s", "mean speed [m/s]", None))


def plot_sim2sim(result: dict, path: str | Path) -> Path:
    """One panel per metric of :data:`SIM2SIM_PANELS`; ``result["runs"]``: dicts with ``simulator``,
    ``terrain`` (a label), ``vx_m_s`` and the metrics (None where undefined)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = result["runs"]
    cases = list(dict.fromkeys((r["terrain"], r["vx_m_s"]) for r in runs))
    many = len({t for t, _ in cases}) > 1
    sims = list(dict.fromkeys(r["simulator"] for r in runs))
    fig, axes = plt.subplots(1, len(SIM2SIM_PANELS), figsize=(4 * len(SIM2SIM_PANELS), 3.4))
    width = 0.8 / max(len(sims), 1)
    for ax, (key, title, ylim) in zip(axes, SIM2SIM_PANELS):
        for j, sim in enumerate(sims):
            vals = [next((np.nan if r.get(key) is None else float(r[key]) for r in runs
                          if r["simulator"] == sim and (r["terrain"], r["vx_m_s"]) == c), np.nan) for c in cases]
            ax.bar(np.arange(len(cases)) + (j - (len(sims) - 1) / 2) * width, vals, width, label=sim)
        ax.set_xticks(np.arange(len(cases)), [f"{t}\n{v:g}" if many else f"{v:g}" for t, v in cases],
                      fontsize=7 if many else None)
        ax.set_xlabel("terrain, commanded vx [m/s]" if many else "commanded vx [m/s]")
        ax.set_title(title, fontsize=9)
        if ylim:
            ax.set_ylim(*ylim)
    axes[0].legend(fontsize=8)
    fig.suptitle(result.get("title", "sim-to-sim"), fontsize=10)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
