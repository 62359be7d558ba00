"""``teacher_lineage.png``: a lineage's chunks from the ledger (with a branch's parent chunks up to the
branch point) against cumulative samples (one point per chunk, at its end): tracking, terrain level and
vx top, bound and decoder shares, throughput, why episodes end, and the scorecard's headline numbers
where a chunk has one."""

from __future__ import annotations

from pathlib import Path

import numpy as np

# (panel title, [(line attribute or scorecard summary key, label)])
PANELS = (
    ("velocity tracking [reward/s] (last window)", (("tracking_lin_per_s", "linear (max 1.5)"),
                                                    ("tracking_yaw_per_s", "yaw rate (max 0.5)"))),
    ("terrain curriculum (last window)", (("terrain_mean_level", "mean level index"),
                                          ("command_vx_max_m_s", "top of vx command [m/s]"))),
    ("gait and torque (last window)", (("bound_fraction", "bound selected"),
                                       ("decoder_torque_share", "decoder torque share"))),
    ("throughput [M samples/s]", (("samples_per_s_end_to_end", "end to end"),
                                  ("samples_per_s_collection", "collection"))),
    ("why episodes end [share of the ended]", None),  # every termination share the lines hold
    ("scorecard headline", (("flat_speed_ratio_min_1_4", "flat speed/cmd min 1-4 m/s"),
                            ("obstacle_success_L2_6", "obstacle success L2-6"),
                            ("obstacle_success_L8_10", "obstacle success L8-10"),
                            ("bound_fraction_high_step_hurdle_gap_L6plus", "bound frac high-step/hurdle/gap L6+"),
                            ("stand_abs_speed_m_s", "stand |v| [m/s]"))),
)


def _series(lines, key: str, scorecard: bool = False):
    x, y = [], []
    for ln in lines:
        v = ((ln.scorecard or {}).get("summary") or {}).get(key) if scorecard else getattr(ln, key, None)
        if isinstance(v, (int, float)):
            x.append(ln.cumulative_samples / 1e6)
            y.append(v / 1e6 if key.startswith("samples_per_s") else v)
    return np.array(x), np.array(y)


def plot_ledger(ledger: str | Path, path: str | Path, lineage: str | None = None) -> Path:
    """Write ``path`` from the ledger file: the chunks of ``lineage`` (default: that of the ledger's last
    line) with, for a branch, its parent's up to the branch point. Raises ``ValueError`` for an empty
    ledger or an unknown lineage."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from apt_warp.rl.ledger import lineage_chain, read_ledger

    every = read_ledger(ledger)
    lines = lineage_chain(every, lineage or every[-1].lineage) if every else []
    if not lines:
        raise ValueError(f"{ledger}: no ledger lines" + (f" of lineage {lineage!r}" if lineage else ""))
    fig, axes = plt.subplots(2, 3, figsize=(16, 8.5), sharex=True)
    for ax, (title, series) in zip(axes.flat, PANELS):
        if series is None:
            names = list(dict.fromkeys(k for ln in lines for k in ln.termination_shares))
            for name in names:
                x = [ln.cumulative_samples / 1e6 for ln in lines if name in ln.termination_shares]
                y = [ln.termination_shares[name] for ln in lines if name in ln.termination_shares]
                if max(y, default=0) > 0:
                    ax.plot(x, y, "o-", label=name.replace("_", " "))
        for key, label in series or ():
            x, y = _series(lines, key, scorecard=title == "scorecard headline")
            if len(x):
                ax.plot(x, y, "o-", label=label)
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
        if ax.has_data():
            ax.legend(fontsize=7)
        else:
            ax.text(0.5, 0.5, "no chunk has it", ha="center", va="center", transform=ax.transAxes, color="gray")
    for ax in axes.flat:  # chunk boundaries: where each chunk ended
        for ln in lines:
            ax.axvline(ln.cumulative_samples / 1e6, color="gray", lw=0.5, alpha=0.4)
    for ax in axes[-1]:
        ax.set_xlabel("lineage cumulative samples [M]")
    last = lines[-1]
    fig.suptitle(f"teacher lineage {last.lineage!r}: {len(lines)} chunks, iteration {last.last_iteration}, "
                 f"{last.cumulative_samples / 1e6:.1f} M samples (one point per chunk, at its end)", fontsize=11)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
