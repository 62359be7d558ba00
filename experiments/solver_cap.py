"""Does a trained teacher behave the same with MuJoCo-Warp's Newton iterations capped below 20?

    python -m experiments.solver_cap                  # CPU: the shipped teacher, caps 20 (today) 3 2

Inside a CUDA graph the solver's loop runs until the slowest world has converged, so every world pays
the largest iteration count of the step (6.4 on the course at 8192 worlds against 1.37 on average,
docs/performance.md); a cap (``SimConfig.solver_iterations``) bounds that cost. A cap is adopted only
if behaviour holds: this runs ``--task eval`` of the teacher under each cap (``--set
env.sim.solver_iterations=N``), 16 robots x 10 s, on flat ground at 1, 2 and 3 m/s and on the hurdle,
high-step and stairs lanes of level 4 at 2 m/s, and tabulates share alive, speed and COT per case.
The GPU side (what a cap saves) is ``bench/env_throughput.py --solver-caps``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from bench.common import print_table, require_positive
from experiments import write_cpu_rows

COLUMNS = [("solver_iterations", "cap", "d"), ("case", "case", "s"), ("alive", "alive", ".2f"),
           ("speed_m_s", "v [m/s]", ".2f"), ("cot", "COT", ".3f")]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", default="pretrained/teacher_gpu/teacher_policy.pt")
    p.add_argument("--caps", type=int, nargs="+", default=[20, 3, 2], help="SimConfig.solver_iterations values")
    p.add_argument("--num-envs", type=int, default=16)
    p.add_argument("--duration-s", type=float, default=10.0)
    p.add_argument("--out", default=None)
    args = p.parse_args()
    require_positive(p, num_envs=args.num_envs, duration_s=args.duration_s)
    if any(c < 1 for c in args.caps):
        p.error(f"--caps must be >= 1, got {args.caps}")

    from apt_warp.tasks.command import run_argv

    common = ["--task", "eval", "--checkpoint", args.checkpoint, "--tau-dec-scales", "1", "--num-envs",
              str(args.num_envs), "--duration", str(args.duration_s), "--no-progress"]
    runs = (("flat", ["--speeds", "1", "2", "3"]),
            ("obstacles", ["--terrain", "hurdle", "high_step", "stairs", "--levels", "4", "--speeds", "2"]))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for cap in args.caps:
            for name, extra in runs:
                out = Path(tmp) / f"{name}_{cap}"
                if run_argv([*common, *extra, "--set", f"env.sim.solver_iterations={cap}", "--out", str(out)]) != 0:
                    raise SystemExit(f"the eval of cap {cap} ({name}) failed")
                for r in json.loads((out / "eval.json").read_text())["runs"]:
                    case = f"flat {r['vx_m_s']:g} m/s" if r["terrain_type"] is None else f"{r['terrain']} 2 m/s"
                    rows.append({"solver_iterations": cap, "case": case, "alive": r["success_rate"],
                                 "speed_m_s": r["mean_speed_m_s"], "cot": r["cot_mech"],
                                 "tracking": r["tracking_score"], "fall_reasons": r["fall_reasons"]})
                print_table([r for r in rows if r["solver_iterations"] == cap], COLUMNS, flush=True)
    write_cpu_rows("solver_cap", args, rows, COLUMNS, checkpoint=args.checkpoint)
    return 0


if __name__ == "__main__":
    sys.exit(main())
