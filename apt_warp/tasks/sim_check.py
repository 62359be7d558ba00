"""``--task sim-check``: build N worlds, hold the standing pose under the PD law, report the result."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from apt_warp.tasks.registry import register_task


def _add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--duration", type=float, default=3.0, help="simulated time [s] (default 3)")
    p.add_argument("--no-feedforward", action="store_true",
                   help="PD only (tau_dec = 0): the paper's kp = 80 N m/rad alone lets the robot sag")
    p.add_argument("--no-graph", action="store_true", help="step without graph capture")


@register_task("sim-check", "stand N HOUND worlds under the PD law; print height, joint error, throughput",
               add_arguments=_add_arguments, order=0)
def run(args: argparse.Namespace) -> int:
    import time

    import numpy as np
    import torch
    import warp as wp

    from apt_warp.sim import QuadrupedSim, SimConfig
    from apt_warp.sim.stance import static_stance_torque

    if args.duration <= 0:
        raise SystemExit("--duration must be positive")
    num = args.num_envs or 16
    cfg = SimConfig(num_worlds=num, device=args.device, use_cuda_graph=not args.no_graph)
    t0 = time.perf_counter()
    sim = QuadrupedSim(cfg)
    build_s = time.perf_counter() - t0
    if not args.no_feedforward:
        sim.tau_dec[:] = torch.as_tensor(static_stance_torque(sim.spec), dtype=torch.float32)

    steps = max(1, round(args.duration / cfg.policy_dt_s))
    start_xy = sim.base_pos_w[:, :2].clone()
    wp.synchronize_device(sim.device)
    t0 = time.perf_counter()
    for _ in range(steps):
        sim.step()
    wp.synchronize_device(sim.device)
    wall = time.perf_counter() - t0

    h = sim.base_pos_w[:, 2]
    q_err = (sim.q - sim.default_joint_q[7:]).abs()
    drift = (sim.base_pos_w[:, :2] - start_xy).norm(dim=1)
    finite = torch.isfinite(sim.joint_q).all(dim=1)
    report = {
        "device": str(sim.device),
        "num_worlds": num,
        "simulated_s": steps * cfg.policy_dt_s,
        "feedforward": not args.no_feedforward,
        "nominal_base_height_m": sim.spec.nominal_base_height_m,
        "base_height_mean_m": float(h.mean()),
        "base_height_min_m": float(h.min()),
        "joint_error_max_rad": float(q_err.max()),
        "joint_error_mean_rad": float(q_err.mean()),
        "horizontal_drift_max_m": float(drift.max()),
        "worlds_non_finite": int((~finite).sum()),
        "build_s": build_s,
        "policy_steps_per_s": steps * num / wall,
        "physics_steps_per_s": steps * num * cfg.decimation / wall,
    }
    print(f"sim-check on {report['device']}: {num} worlds, {report['simulated_s']:.2f} s simulated "
          f"({'PD + static feed-forward' if report['feedforward'] else 'PD only'})")
    print(f"  base height  mean {report['base_height_mean_m']:.4f} m  min {report['base_height_min_m']:.4f} m  "
          f"(nominal {report['nominal_base_height_m']:.4f} m)")
    print(f"  joint error  max {report['joint_error_max_rad']:.4f} rad  mean {report['joint_error_mean_rad']:.4f} rad")
    print(f"  drift        max {report['horizontal_drift_max_m']:.4f} m   non-finite worlds {report['worlds_non_finite']}")
    print(f"  throughput   {report['policy_steps_per_s']:,.0f} policy steps/s  "
          f"{report['physics_steps_per_s']:,.0f} physics steps/s  (build {build_s:.1f} s)")
    if args.out:
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(report, indent=2))
        print(f"  wrote {out}")
    return 0 if report["worlds_non_finite"] == 0 and np.isfinite(report["base_height_mean_m"]) else 1
