"""The teacher flags that a card's update-graphs rows prove safe: ``tools/gpu_suite.sh`` adds them to every
teacher chunk of a call (``GRAPHED=auto``, its default), so no person has to read the rows between two
calls of a warm machine.

    python -m tools.graph_flags bench/results/teacher_update_graphs_<card>.json

prints the ``--set teacher.*`` flags (nothing when no graphed row qualifies) and, on stderr, why. A row
qualifies when it ran (no ``error``), its first-update losses agree with the sync-free row's (the eager
loop it captures) within :data:`LOSS_RTOL`, and it is faster than the loop it replaces: the graphed
update's ``update_s`` against the sync-free row's, the graphed rollout's ``policy_rollout_s`` against the
graphed update row's (the rollout graphs ride on the graphed update). The capture mode is the one the row
ran with.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

LOSS_RTOL = 1e-3  # rsl-rl's and the sync-free loop's own first updates agree to 2e-4 (surrogate, H100)
LOSS_ATOL = 1e-6


def _rows(card: dict) -> dict[str, dict]:
    return {r.get("update_loop"): r for r in card.get("rows", [])}


def _losses_agree(row: dict, ref: dict) -> tuple[bool, str]:
    a, b = row.get("first_update_losses") or {}, ref.get("first_update_losses") or {}
    if not b or set(a) != set(b):
        return False, "no first-update losses to compare"
    for k in sorted(b):
        x, y = float(a[k]), float(b[k])
        if not (math.isfinite(x) and abs(x - y) <= LOSS_ATOL + LOSS_RTOL * abs(y)):
            return False, f"first-update {k} loss {x:.6g} against {y:.6g}"
    return True, "first-update losses agree"


def _qualifies(row: dict | None, ref: dict | None, time_key: str, faster_than: dict | None) -> tuple[bool, str]:
    if row is None or ref is None:
        return False, "no row"
    if row.get("error"):
        return False, f"failed: {str(row['error'])[:120]}"
    ok, why = _losses_agree(row, ref)
    if not ok:
        return False, why
    t, t0 = row.get(time_key), (faster_than or {}).get(time_key)
    if t is None or t0 is None or not t < t0:
        return False, f"{time_key} {t} s is not below {t0} s"
    return True, f"{why}; {time_key} {t:.3f} s against {t0:.3f} s"


def graph_flags(card: dict) -> tuple[list[str], list[str]]:
    """(the flags, one reason line per graphed row) for an update-graphs result ``card``."""
    rows = _rows(card)
    eager, graphed, rollout = rows.get("sync-free"), rows.get("graphed"), rows.get("graphed-rollout")
    ok_update, why_update = _qualifies(graphed, eager, "update_s", eager)
    reasons = [f"graphed: {why_update}"]
    if not ok_update:
        return [], reasons + ["graphed-rollout: needs the graphed update"]
    mode = graphed.get("graph_capture_mode") or "global"
    flags = ["--set", "teacher.sync_free_update=true", "--set", "teacher.graphed_update=true",
             "--set", f"teacher.graph_capture_mode={mode}"]
    ok_rollout, why_rollout = _qualifies(rollout, eager, "policy_rollout_s", graphed)
    if ok_rollout and (rollout.get("graph_capture_mode") or "global") != mode:
        ok_rollout, why_rollout = False, f"captured in mode {rollout.get('graph_capture_mode')}, the update in {mode}"
    if ok_rollout:
        flags += ["--set", "teacher.graphed_rollout=true"]
    return flags, reasons + [f"graphed-rollout: {why_rollout}"]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("result", type=Path, help="bench/results/teacher_update_graphs_<card>.json")
    args = p.parse_args(argv)
    if not args.result.is_file():
        print(f"graph flags: no {args.result}; the teacher trains eagerly", file=sys.stderr)
        return 0
    try:
        card = json.loads(args.result.read_text())
    except json.JSONDecodeError as e:
        print(f"graph flags: {args.result} is not JSON ({e}); the teacher trains eagerly", file=sys.stderr)
        return 0
    flags, reasons = graph_flags(card)
    for line in reasons:
        print(f"graph flags ({card.get('device', '?')}): {line}", file=sys.stderr)
    print(" ".join(flags))
    return 0


if __name__ == "__main__":
    sys.exit(main())
