#!/usr/bin/env python3
"""How violent are the first steps after a reset? Spawn lift on and off, same seeds, same policy.

    python -m experiments.reset_stability                    # CPU: 32 worlds x 500 steps, obstacles course
    python -m experiments.reset_stability --device cuda --worlds 4096

A policy (default: the shipped teacher, actions = its mean + N(0, --action-std) noise, as in
training) runs on the obstacles course held on its two flat levels (rough noise included), so
episodes end and worlds respawn all the time. Per variant the table gives the largest and the
99th-percentile per-world-step sum of squared joint accelerations [rad^2/s^4], the largest body
shaking term, the largest joint speed [rad/s] and the worlds the instability guard reset.
"with lift" is the env default (``RandomizationConfig.spawn_foot_clearance_m``); "no lift" spawns
at the standing height whatever the joint noise and the ground under the feet do.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from bench.common import card_tag, device_name, init_bench, print_table, write_json
from experiments import RESULTS_DIR


def run(variant: str, args) -> dict:
    import numpy as np
    import torch

    from apt_warp.env import AptEnv, EnvConfig
    from apt_warp.eval.rollout import load_policy
    from apt_warp.tvae.frozen import FrozenDecoders
    from kernels.rewards import TERM_INDEX

    torch.manual_seed(args.seed)
    cfg = EnvConfig.preset("obstacles", num_envs=args.worlds, seed=args.seed, device=args.device)
    if variant == "no lift":
        cfg.randomization = dataclasses.replace(cfg.randomization, spawn_foot_clearance_m=-1.0e9)
    env = AptEnv(cfg, decoders=FrozenDecoders.from_artifact(args.decoders, device=args.device))
    env.set_curriculum_max_level(1)
    env._reset(torch.ones(env.num_envs, dtype=torch.bool, device=env.device))
    policy, _ = load_policy(args.policy, env, args.device)
    obs = env.get_observations()
    ja, bs = TERM_INDEX["joint_acceleration"], TERM_INDEX["body_shaking"]
    qdd2, shake, speed = [], [], []
    g = torch.Generator(device=env.device).manual_seed(args.seed)
    for _ in range(args.steps):
        with torch.no_grad():
            a = policy(obs)
        a = a + args.action_std * torch.randn(a.shape, generator=g, device=env.device)
        obs, _, _, _ = env.step(a)
        qdd2.append(env.b.terms[:, ja].clone())
        shake.append(env.b.terms[:, bs].clone())
        speed.append(env.sim.qd.abs().amax(dim=1).clone())
    q = torch.stack(qdd2).flatten().cpu().numpy()
    return {"variant": variant, "worlds": args.worlds, "steps": args.steps,
            "max_qdd2": float(q.max()), "p99_qdd2": float(np.percentile(q, 99)),
            "max_body_shaking": float(torch.stack(shake).max()), "max_joint_speed_rad_s": float(torch.stack(speed).max()),
            "guard_resets": int(env.b.nonfinite_count)}


COLUMNS = [("variant", "variant", "s"), ("max_qdd2", "max sum qdd^2", ".3g"), ("p99_qdd2", "p99 sum qdd^2", ".3g"),
           ("max_body_shaking", "max shaking", ".3g"), ("max_joint_speed_rad_s", "max |qd| [rad/s]", ".1f"),
           ("guard_resets", "guard resets", "d")]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cpu")
    p.add_argument("--worlds", type=int, default=32)
    p.add_argument("--steps", type=int, default=500)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--policy", default="pretrained/teacher/teacher_policy.pt")
    p.add_argument("--decoders", default="pretrained/tvae/apt_module.pt")
    p.add_argument("--action-std", type=float, default=0.78, help="exploration noise (the H100 run's last std)")
    p.add_argument("--out", default=None)
    args = p.parse_args()
    if args.worlds <= 0 or args.steps <= 0:
        p.error("--worlds and --steps must be positive")
    init_bench(args.device, cpu_threads=2)
    rows = [run(v, args) for v in ("with lift", "no lift")]
    out = Path(args.out) if args.out else RESULTS_DIR / f"reset_stability_{card_tag(args.device)}.json"
    write_json(out, {"device": device_name(args.device), "policy": args.policy, "action_std": args.action_std,
                     "rows": rows})
    print(f"device: {device_name(args.device)}; {args.worlds} worlds x {args.steps} steps, obstacles course "
          f"(flat levels), policy {args.policy}")
    print_table(rows, COLUMNS)
    return 0


if __name__ == "__main__":
    sys.exit(main())
