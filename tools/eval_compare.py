"""Compare ``train.py --task eval`` results of several policies case by case, with the scorecard's success.

    python -m tools.eval_compare OLD/eval.json NEW/eval.json [--labels it5080 it6141] [--out table.json]

Every eval JSON keeps its per-agent arrays, so success is computed here the way the scorecard does it
(alive after the run and at least 80 % of the commanded distance, ``apt_warp.eval.scorecard.distance_success``);
``success_rate`` in the eval JSON itself is the share alive. Prints one row per case (terrain, level, speed,
gait, tau_dec scale) with each file's success / alive / bound fraction, then the mean success over the cases
all files share, overall and per level. Cases missing from a file show as ``-``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from apt_warp.eval.scorecard import ScorecardConfig, distance_success

KEY_FIELDS = ("terrain_type", "level", "speed_m_s", "gait", "tau_dec_scale")


def case_rows(path: str | Path, share: float) -> dict[tuple, dict]:
    """case key -> {success, alive, bound} of one eval JSON."""
    d = json.loads(Path(path).read_text())
    if "runs" not in d or "policy_dt_s" not in d:
        raise ValueError(f"{path}: not a train.py --task eval result (no 'runs' / 'policy_dt_s')")
    out = {}
    for r in d["runs"]:
        if "agents" not in r:
            raise ValueError(f"{path}: a run has no per-agent arrays ('agents'); re-run the eval")
        success, _ = distance_success(r, abs(r["speed_m_s"]), share, d["policy_dt_s"])
        key = tuple(r.get(k) for k in KEY_FIELDS)
        out[key] = {"success": success, "alive": r["success_rate"], "bound": r["bound_fraction"]}
    return out


def _mean(values: list[float]) -> float:
    values = [v for v in values if v is not None and math.isfinite(v)]
    return sum(values) / len(values) if values else math.nan


def compare(tables: list[dict[tuple, dict]]) -> dict:
    """Mean success per file over the cases every file has, overall and per level."""
    shared = [k for k in tables[0] if all(k in t for t in tables[1:])]
    levels = sorted({k[1] for k in shared if k[1] is not None})
    return {"cases": len(shared),
            "mean_success": [_mean([t[k]["success"] for k in shared]) for t in tables],
            "by_level": {str(lv): [_mean([t[k]["success"] for k in shared if k[1] == lv]) for t in tables]
                         for lv in levels}}


def _f(x) -> str:
    return "   -" if x is None or not math.isfinite(x) else f"{x:4.2f}"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("evals", nargs="+", help="eval.json files (train.py --task eval --out DIR writes DIR/eval.json)")
    p.add_argument("--labels", nargs="+", default=None, help="one per file (default: the file names)")
    p.add_argument("--success-distance-share", type=float, default=ScorecardConfig().success_distance_share)
    p.add_argument("--out", default=None, help="also write the rows and means as JSON")
    args = p.parse_args(argv)
    labels = args.labels or [Path(e).stem for e in args.evals]
    if len(labels) != len(args.evals):
        p.error(f"{len(args.evals)} files but {len(labels)} labels")
    if not 0.0 < args.success_distance_share <= 1.0:
        p.error(f"--success-distance-share must be in (0, 1], got {args.success_distance_share}")
    try:
        tables = [case_rows(e, args.success_distance_share) for e in args.evals]
    except (OSError, ValueError, KeyError) as e:
        print(f"eval_compare: {e}", file=sys.stderr)
        return 2
    keys = list(dict.fromkeys(k for t in tables for k in t))
    print(f"{'terrain':>16} {'L':>2} {'vx':>4} {'gait':>5} {'tau':>4} | "
          + " | ".join(f"{lab[:20]:>20}" for lab in labels))
    print(f"{'':>36} | " + " | ".join(f"{'succ alive bound':>20}" for _ in labels))
    for k in keys:
        cells = []
        for t in tables:
            r = t.get(k)
            cells.append(f"{'':>6}{'-':>14}" if r is None else f"{'':>4}{_f(r['success'])} {_f(r['alive'])}  {_f(r['bound'])}")
        terrain, level, speed, gait, tau = k
        print(f"{terrain or 'flat':>16} {level if level is not None else '':>2} {speed:4g} {gait:>5} {tau:4g} | "
              + " | ".join(cells))
    summary = compare(tables)
    print(f"mean success over {summary['cases']} shared cases: "
          + ", ".join(f"{lab} {_f(v)}" for lab, v in zip(labels, summary["mean_success"])))
    for lv, vals in summary["by_level"].items():
        print(f"  level {lv}: " + ", ".join(f"{lab} {_f(v)}" for lab, v in zip(labels, vals)))
    if args.out:
        rows = [{**dict(zip(KEY_FIELDS, k)), **{lab: t.get(k) for lab, t in zip(labels, tables)}} for k in keys]
        Path(args.out).write_text(json.dumps({"labels": labels, "files": args.evals, "rows": rows, **summary}, indent=1))
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
