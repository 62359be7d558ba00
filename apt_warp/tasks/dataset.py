"""``train.py --task dataset``: the trajectory-optimisation motion dataset (SPEC section 4).

Writes one versioned ``.npz`` (default ``artifacts/dataset/motion.npz``; ``--out`` a file or a
directory), PNG plots of a few trajectories per gait next to it, and prints a summary.
"""

from __future__ import annotations

import argparse

from apt_warp.tasks.registry import register_task


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--samples-per-bin", type=int, default=None,
                        help="trajectories per 1 m/s speed bin and gait (default preset 24, paper 10000)")
    parser.add_argument("--gaits", default=None, help="comma-separated gaits (default: trot,bound)")
    parser.add_argument("--workers", type=int, default=2, help="worker processes for the batched solve (default 2)")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    parser.add_argument("--compress", action="store_true", help="zip-compress the arrays (smaller, slower)")
    parser.add_argument("--no-progress", action="store_true", help="no tqdm bar")


def _output_path(out: str | None):
    from pathlib import Path

    from apt_warp.trajopt.io import DEFAULT_PATH

    if out is None:
        return DEFAULT_PATH
    p = Path(out)
    return p if p.suffix == ".npz" else p / DEFAULT_PATH.name


def format_summary(s: dict, path) -> str:
    rej = ", ".join(f"{k} {v}" for k, v in s["rejected_by_reason"].items() if v)
    lines = [
        f"motion dataset -> {path}",
        f"  trajectories kept {s['trajectories_kept']:,} of {s['trajectories_attempted']:,}"
        f" (rejected {s['trajectories_rejected']:,}{': ' + rej if rej else ''})",
        f"  steps {s['steps']:,} at 100 Hz = {s['hours']:.2f} h of motion; mean duration {s['mean_duration_s']:.3f} s",
        f"  mean solve {s['mean_solve_us']:.1f} us/trajectory (body model + Newton, {s['mean_newton_iterations']:.2f}"
        f" iterations, max {s['max_newton_iterations']}); all stages {s['mean_total_us_per_traj']:.1f} us/trajectory",
        f"  max periodicity residual {s['max_residual']:.2e}; wall {s['wall_s']:.1f} s (solve), {s['total_wall_s']:.1f} s total",
    ]
    for gait, counts in s["kept_per_gait_and_speed_bin"].items():
        lines.append(f"  kept per speed bin, {gait}: {counts}")
    return "\n".join(lines)


@register_task(
    "dataset",
    "2D trajectory optimisation -> motion dataset (states 69-d, torques 12-d, 100 Hz)",
    add_arguments=add_arguments,
    presets=("default", "paper"),
    order=10,
)
def run(args: argparse.Namespace) -> int:
    import dataclasses
    import json
    import time

    from apt_warp.usage import UsageError
    from apt_warp.trajopt.build import build_dataset
    from apt_warp.trajopt.config import dataset_preset
    from apt_warp.trajopt.io import FORMAT_VERSION, save_motion_dataset
    from apt_warp.trajopt.plots import plot_gaits
    from robots import load_robot_spec

    t0 = time.perf_counter()
    overrides = {"seed": args.seed}
    if args.samples_per_bin is not None:
        if args.samples_per_bin <= 0:
            raise UsageError("--samples-per-bin must be positive")
        overrides["samples_per_bin"] = args.samples_per_bin
    if args.gaits:
        overrides["gaits"] = tuple(g.strip() for g in args.gaits.split(",") if g.strip())
    cfg = dataset_preset(args.preset, **overrides)
    if args.max_iterations is not None:
        cfg = dataclasses.replace(cfg, solver=dataclasses.replace(cfg.solver, max_iterations=args.max_iterations))
    if args.device != "cpu":
        print(f"dataset: the solver runs on numpy (CPU); --device {args.device} is ignored")
    try:
        arrays, summary = build_dataset(cfg, workers=args.workers,
                                        progress=not getattr(args, "no_progress", False))
    except KeyError as e:
        raise UsageError(e.args[0]) from None
    if summary["trajectories_kept"] == 0:
        raise UsageError("no trajectory passed the checks; widen the grid or raise --samples-per-bin")
    spec = load_robot_spec()
    meta = {
        "format_version": FORMAT_VERSION,
        "preset": args.preset,
        "seed": args.seed,
        "config": cfg.to_dict(),
        "robot": {
            "mjcf": spec.mjcf_path.name, "mass_kg": spec.total_mass_kg, "pitch_inertia_kgm2": spec.body_pitch_inertia_kgm2,
            "hfe_pos_b_m": spec.hfe_pos_b_m.tolist(), "thigh_m": spec.thigh_length_m, "shank_m": spec.shank_length_m,
            "foot_radius_m": spec.foot_radius_m, "torque_limit_Nm": spec.torque_limit_Nm.tolist(),
            "speed_limit_rad_s": spec.speed_limit_rad_s.tolist(),
        },
        "dt_s": cfg.model.dt_s,
        "summary": summary,
    }
    path = _output_path(args.out)
    arrays.pop("bin")
    save_motion_dataset(path, **arrays, meta=meta, compress=args.compress)
    if not args.no_plots:
        plot_gaits(arrays, cfg, path.parent, stem=path.stem)
    summary["total_wall_s"] = time.perf_counter() - t0
    print(format_summary(summary, path))
    with open(path.with_suffix(".summary.json"), "w") as f:
        json.dump(summary, f, indent=1)
    return 0
