"""How close a teacher runs to the motors' torque-speed envelope (kernels/pd_torque.py, docs/robot.md).

    python -m experiments.motor_envelope --checkpoint /work/gpu_run/teacher_policy.pt \\
        --decoders pretrained/tvae/apt_module.pt --speeds 3 5

For each commanded speed, the deterministic actor on flat ground (the eval env, envelope on) for
``--duration`` seconds; at every policy step (the joint state after its last substep) per joint
kind: the largest |qd|, its 99th percentile, the share of joint-steps faster than the corner speed,
and the share whose applied torque drives along the motion at the envelope's bound (within 1 %) --
the samples where the envelope takes torque away. Writes experiments/results/motor_envelope_<card>.json.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from bench.common import card_tag, device_name, init_bench, print_table, write_json
from experiments import RESULTS_DIR


def run_speed(args, vx: float, decoders) -> list[dict]:
    import numpy as np
    import torch

    from apt_warp.eval.rollout import EvalCase, hold_commands, load_policy, make_eval_env
    from robots import JOINT_KINDS, NUM_LEGS

    case = EvalCase(vx_m_s=vx, tau_dec_scale=1.0)
    env = make_eval_env(case, decoders, num_envs=args.num_envs, duration_s=args.duration, device=args.device,
                        seed=args.seed)
    policy, _ = load_policy(args.checkpoint, env, args.device)
    spec = env.spec
    corner = torch.as_tensor(spec.speed_limit_rad_s, dtype=torch.float32)
    no_load = torch.as_tensor(spec.no_load_speed_rad_s, dtype=torch.float32)
    peak = torch.as_tensor(spec.torque_limit_Nm, dtype=torch.float32)
    qd_all, on_bound = [], []
    obs = env.get_observations()
    alive = torch.ones(args.num_envs, dtype=torch.bool)
    with torch.inference_mode():
        for _ in range(int(round(args.duration / env.cfg.policy_dt_s))):
            obs, _, done, _ = env.step(policy(obs))
            hold_commands(env, case)
            qd, tau = env.sim.qd.clone(), env.sim.torque.clone()
            s = qd.abs()
            bound = torch.where(s > corner, peak * ((no_load - s).clamp(min=0) / (no_load - corner)), peak)
            driving = tau * qd > 0
            qd_all.append(s[alive])
            on_bound.append((driving & (s > corner) & (tau.abs() >= 0.99 * bound))[alive])
            alive &= ~done.bool()
    s = torch.cat(qd_all).numpy().reshape(-1, NUM_LEGS, len(JOINT_KINDS))
    b = torch.cat(on_bound).numpy().reshape(-1, NUM_LEGS, len(JOINT_KINDS))
    rows = []
    for k, kind in enumerate(JOINT_KINDS):
        v = s[:, :, k].ravel()
        rows.append({"vx_m_s": vx, "joint": kind, "corner_rad_s": float(spec.speed_limit_rad_s[k]),
                     "max_qd_rad_s": float(v.max()), "p99_qd_rad_s": float(np.percentile(v, 99)),
                     "above_corner_share": float((v > spec.speed_limit_rad_s[k]).mean()),
                     "on_envelope_share": float(b[:, :, k].mean()), "joint_steps": int(v.size)})
    return rows


COLUMNS = [("vx_m_s", "vx", "g"), ("joint", "joint", "s"), ("corner_rad_s", "corner", "g"),
           ("max_qd_rad_s", "max |qd|", ".1f"), ("p99_qd_rad_s", "p99 |qd|", ".1f"),
           ("above_corner_share", "> corner", ".4f"), ("on_envelope_share", "on envelope", ".4f")]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--decoders", default="pretrained/tvae/apt_module.pt")
    p.add_argument("--speeds", type=float, nargs="+", default=[1.0, 2.0])
    p.add_argument("--num-envs", type=int, default=8)
    p.add_argument("--duration", type=float, default=5.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="cpu")
    p.add_argument("--out", default=None, help="JSON path (default experiments/results/motor_envelope_<card>.json)")
    args = p.parse_args()
    init_bench(args.device)
    from apt_warp.tvae.source import load_decoders

    decoders = load_decoders(argparse.Namespace(decoders=args.decoders, stub_decoders=False, seed=args.seed), args.device)
    rows = [r for vx in args.speeds for r in run_speed(args, vx, decoders)]
    print_table(rows, COLUMNS)
    out = Path(args.out) if args.out else RESULTS_DIR / f"motor_envelope_{card_tag(args.device)}.json"
    write_json(out, {"device": device_name(args.device), "checkpoint": args.checkpoint, "decoders": args.decoders,
                     "num_envs": args.num_envs, "duration_s": args.duration, "rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
