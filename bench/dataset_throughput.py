"""Wall time of the trajectory-optimisation dataset (``train.py --task dataset``) end to end.

    python -m bench.dataset_throughput                      # paper preset, 180,000 trajectories, 2 workers
    python -m bench.dataset_throughput --workers 1,2        # also single-process
    python -m bench.dataset_throughput --samples-per-bin 500 --out /tmp/d.json   # quick look

The solver is batched numpy on the CPU (no torch / warp path), so there is no --device flag.
Columns: solve = body model + Newton per trajectory and thread (the paper's "optimization
solving time"); all stages adds joint-space conversion, checks and 69-d packing; build = wall
time of the batched solve with the worker pool (build CPU: CPU time of this process and its
workers);
save = writing the .npz; total = build + save. The machine is shared: the JSON records the load
average, and wall times on a loaded machine are upper bounds.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from bench.common import RESULTS_DIR, device_name, print_table, write_json

PAPER = {"trajectories": 180_000, "steps": 5_560_286, "hours": 15.5, "mean_duration_s": 0.31, "solve_us": 21.582,
         "total_s": 8 * 60}


def _cpu_s() -> float:
    """CPU seconds of this process and its finished children (the worker processes)."""
    import os

    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def run_once(preset: str, samples_per_bin: int | None, workers: int, save: bool) -> dict:
    from apt_warp.trajopt.build import build_dataset
    from apt_warp.trajopt.config import dataset_preset
    from apt_warp.trajopt.io import save_motion_dataset

    cfg = dataset_preset(preset) if samples_per_bin is None else dataset_preset(preset, samples_per_bin=samples_per_bin)
    t0, c0 = time.perf_counter(), _cpu_s()
    arrays, s = build_dataset(cfg, workers=workers, progress=False)
    t_build, cpu_build = time.perf_counter() - t0, _cpu_s() - c0
    t_save = None
    if save:
        arrays.pop("bin")
        with tempfile.TemporaryDirectory() as d:
            t1 = time.perf_counter()
            save_motion_dataset(Path(d) / "motion.npz", **arrays, meta={"bench": True})
            t_save = time.perf_counter() - t1
    return {
        "workers": workers, "trajectories": s["trajectories_attempted"], "kept": s["trajectories_kept"],
        "rejected_by_reason": s["rejected_by_reason"], "steps": s["steps"], "hours": s["hours"],
        "mean_duration_s": s["mean_duration_s"], "solve_us": s["mean_solve_us"], "all_stages_us": s["mean_total_us_per_traj"],
        "newton_iterations": s["mean_newton_iterations"], "build_s": t_build, "save_s": t_save,
        "total_s": t_build + (t_save or 0.0), "build_cpu_s": cpu_build,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", default="paper", choices=("default", "paper"))
    ap.add_argument("--samples-per-bin", type=int, default=None)
    ap.add_argument("--workers", default="2", help="comma-separated worker-process counts (default 2)")
    ap.add_argument("--no-save", action="store_true", help="do not time writing the .npz")
    ap.add_argument("--out", default=str(RESULTS_DIR / "dataset_cpu.json"))
    args = ap.parse_args()
    rows = [run_once(args.preset, args.samples_per_bin, int(w), not args.no_save) for w in args.workers.split(",")]
    ref = {"workers": None, "kept": PAPER["trajectories"], "steps": PAPER["steps"], "hours": PAPER["hours"],
           "mean_duration_s": PAPER["mean_duration_s"], "solve_us": PAPER["solve_us"], "total_s": PAPER["total_s"]}
    table = [{**r, "source": "measured"} for r in rows] + [{**ref, "source": "paper"}]
    print(f"device: {device_name('cpu')}; preset {args.preset}")
    print_table(table, [
        ("source", "source", "s"), ("workers", "workers", "d"), ("trajectories", "tried", ",d"), ("kept", "kept", ",d"),
        ("steps", "steps", ",d"), ("hours", "hours", ".2f"), ("mean_duration_s", "mean dur [s]", ".3f"),
        ("solve_us", "solve [us/traj]", ".1f"), ("all_stages_us", "all stages [us/traj]", ".1f"),
        ("build_s", "build [s]", ".1f"), ("build_cpu_s", "build CPU [s]", ".1f"), ("save_s", "save [s]", ".1f"),
        ("total_s", "total [s]", ".1f"),
    ])
    import os

    load = os.getloadavg()  # the CPU is shared: a busy machine slows every row
    print(f"load average at the end (1/5/15 min): {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    write_json(Path(args.out), {"device": "CPU, 2 cores" if "2 cores" in device_name("cpu") else device_name("cpu"),
                                "preset": args.preset, "samples_per_bin": args.samples_per_bin, "runs": rows,
                                "load_average_1_5_15min": list(load), "paper": PAPER})
    return 0


if __name__ == "__main__":
    sys.exit(main())
