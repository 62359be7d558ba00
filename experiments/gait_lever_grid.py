"""Which reward re-weighting pays each gait where the paper chooses it, on steps already recorded?

    python -m experiments.gait_reward_terms --checkpoint P --save-steps /tmp/grt_P.npz   # record once (CPU)
    python -m experiments.gait_lever_grid --steps /tmp/grt_P.npz [--standing /tmp/grt_S.npz] \\
        --scale joint_acceleration=1,3,6 foot_clearance=1,2 --temperatures 25 10

Every combination of the ``--scale`` values (a term's weight times K) and ``--temperatures`` (the 'exp'
composition's T [1/s]) prices the recorded forced-gait rollouts again (:func:`apt_warp.eval.replay.recompose_steps`):
per lane, the reward per second alive of the trot and of the bound. The rollouts stay the policy's own, so this
says what a re-weighted reward would pay today's behaviour, not what PPO would learn from it.

A combination is scored against the gait the paper chooses (Fig. 6B): the trot on flat ground below
:data:`BOUND_FROM_M_S`, the bound from it and on the level-6-and-up hurdle, high-step and gap lanes; other lanes
(the stairs) count for neither. ``min margin`` is the smallest (wanted - other) / |other| over the scored lanes:
positive where every scored lane pays the wanted gait. With ``--standing`` (a recording of a policy that stands,
e.g. the T = 3 branch's iteration 10303), ``run / stand`` is, on each flat lane where that recording stands
(both gaits under :data:`STANDS_BELOW_M_S`), the better gait's reward per second over the standing robot's:
below 1 a standing policy is paid more than running.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

import numpy as np

from experiments import write_cpu_rows

BOUND_FROM_M_S = 4.0  # flat-ground speeds from which the paper's teacher bounds (Fig. 6B)
BOUND_LANES = ("hurdle", "high_step", "gap")  # elevated bound fraction at level 6 and above (Fig. 6B)
STANDS_BELOW_M_S = 0.1  # a --standing lane counts where both its forced gaits move slower than this (M1's stand)


def load_steps(path: str) -> tuple[dict, list[dict]]:
    """``meta`` and the rows (each with its ``steps`` [S, N, K] and ``alive_s`` [N]) of a ``--save-steps`` file."""
    with np.load(path) as z:
        meta = json.loads(str(z["meta"]))
        meta["composed"] = z["composed"]
        rows = [{**r, "steps": z[f"steps_{i}"], "alive_s": z[f"alive_s_{i}"]} for i, r in enumerate(meta["rows"])]
    return meta, rows


def wanted_gait(row: dict) -> str | None:
    """The gait the paper chooses on the row's lane, or None where it does not say."""
    if row["terrain"] is None:
        return "bound" if row["speed_m_s"] >= BOUND_FROM_M_S else "trot"
    if row["terrain"] in BOUND_LANES and row["level"] >= 6:
        return "bound"
    return None


def price(rows: list[dict], meta: dict, scales: dict[str, float], temperature_per_s: float) -> dict[str, float]:
    """Reward per second alive, the mean over robots, of each row ("<lane>|<gait>") under the scales and T."""
    import torch

    from apt_warp.eval.replay import recompose_steps, term_scale_vector

    scale = term_scale_vector(scales, meta["terms"])
    composed = torch.as_tensor(meta["composed"])
    out = {}
    for r in rows:
        ret = recompose_steps(torch.as_tensor(r["steps"]), composed, temperature_per_s, meta["policy_dt_s"], scale)
        out[f"{r['lane']}|{r['gait']}"] = float((ret.numpy() / r["alive_s"]).mean())
    return out


def standing_lanes(rows: list[dict]) -> set[str]:
    """The flat lanes of a --standing recording on which both forced gaits stand (|v| < STANDS_BELOW_M_S)."""
    fast = {r["lane"] for r in rows if abs(r["forward_speed_m_s"]) >= STANDS_BELOW_M_S}
    return {r["lane"] for r in rows if r["terrain"] is None and r["lane"] not in fast}


def score(rows: list[dict], paid: dict[str, float], standing: dict[str, float] | None,
          stand_lanes: set[str] = frozenset()) -> dict:
    """Per lane the gait paid more and its margin; the count and smallest margin of the scored lanes; and, on the
    ``stand_lanes`` of ``standing``, the better gait's reward over the standing robot's."""
    lanes, ok, margins, run_stand = {}, 0, [], {}
    for r in rows:
        if r["gait"] != "trot":
            continue
        trot, bound = paid[f"{r['lane']}|trot"], paid[f"{r['lane']}|bound"]
        want = wanted_gait(r)
        lanes[r["lane"]] = f"{'bound' if bound > trot else 'trot'} {100 * (bound - trot) / max(abs(trot), 1e-9):+.1f}%"
        if want is not None:
            hi, lo = (bound, trot) if want == "bound" else (trot, bound)
            margins.append((hi - lo) / max(abs(lo), 1e-9))
            ok += hi > lo
        if standing is not None and r["lane"] in stand_lanes:
            stand = max(standing[f"{r['lane']}|trot"], standing[f"{r['lane']}|bound"])
            run_stand[r["lane"]] = max(trot, bound) / stand if stand > 0 else float("inf")
    return {"lanes": lanes, "scored": len(margins), "as_paper": ok,
            "min_margin": min(margins) if margins else float("nan"), "run_over_stand": run_stand}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", required=True, help="a gait_reward_terms --save-steps file (forced trot and bound)")
    p.add_argument("--standing", default=None, help="the same for a policy that stands (its flat lanes are used)")
    p.add_argument("--scale", nargs="*", default=[], metavar="TERM=K1,K2")
    p.add_argument("--temperatures", type=float, nargs="+", default=[25.0])
    p.add_argument("--out", default=None)
    args = p.parse_args()
    for f in (args.steps, args.standing):
        if f is not None and not Path(f).is_file():
            p.error(f"not found: {f}")
    if any(not t > 0 for t in args.temperatures):
        p.error(f"--temperatures must be > 0, got {args.temperatures}")
    from experiments.gait_reward_terms import parse_term_values

    grid = parse_term_values(p, args.scale, many=True)
    meta, rows = load_steps(args.steps)
    smeta, srows = load_steps(args.standing) if args.standing else (None, None)
    if smeta is not None and smeta["terms"] != meta["terms"]:
        p.error("--standing was recorded with other reward terms than --steps")
    stand_lanes = standing_lanes(srows) if srows else set()
    if srows and not stand_lanes:
        p.error(f"--standing {args.standing}: it stands on no flat lane (|v| < {STANDS_BELOW_M_S} m/s)")

    out = []
    for values in itertools.product(*grid.values()):
        scales = dict(zip(grid, values))
        for t in args.temperatures:
            paid = price(rows, meta, scales, t)
            stand = price(srows, smeta, scales, t) if srows else None
            s = score(rows, paid, stand, stand_lanes)
            out.append({"scales": scales, "temperature_per_s": t, **s, "reward_per_s": paid,
                        "standing_reward_per_s": stand,
                        "setting": " ".join(f"{k}x{v:g}" for k, v in scales.items()) + f" T{t:g}",
                        "as_paper_of": f"{s['as_paper']}/{s['scored']}",
                        "run_stand": " ".join(f"{k.split()[1]}:{v:.2f}" for k, v in s["run_over_stand"].items())})
    lanes = list(out[0]["lanes"])
    table = [{**r, **{f"L{i}": r["lanes"][ln] for i, ln in enumerate(lanes)}} for r in out]
    print("lanes: " + "; ".join(f"L{i} {ln}" for i, ln in enumerate(lanes)) + "  (the gait paid more, bound - trot)")
    columns = [("setting", "setting", "s"), ("as_paper_of", "as paper", "s"), ("min_margin", "min margin", "+.3f"),
               ("run_stand", "run/stand", "s")] + [(f"L{i}", f"L{i}", "s") for i in range(len(lanes))]
    write_cpu_rows("gait_lever_grid", args, table, columns, steps_checkpoint=meta["checkpoint"],
                   standing_checkpoint=smeta["checkpoint"] if smeta else None)
    return 0


if __name__ == "__main__":
    sys.exit(main())
