"""A trained teacher on the obstacle course with either ground-contact path: does the physics change?

    python -m experiments.contact_paths --checkpoint pretrained/teacher_gpu_bc/teacher_policy.pt

Builds the same env (``obstacles`` preset, same seed, so the same lanes, commands and spawns) once
with our foot contacts (``SimConfig.ground_contacts="warp"``) and once with MuJoCo-Warp's own
heightfield collider (``"mujoco"``), runs the deterministic actor for ``--steps`` policy steps and
reports terminations, mean reward per step, mean forward speed and the wall time. The two rollouts
diverge chaotically after a while, so read the numbers as rates, not step-for-step.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

from bench.common import card_tag, device_name, init_bench, print_table, write_json
from experiments import RESULTS_DIR


def run(mode: str, args) -> dict:
    import torch

    from apt_warp.env import AptEnv, EnvConfig
    from apt_warp.eval.rollout import load_policy
    from apt_warp.tvae.source import load_decoders

    dec_args = argparse.Namespace(decoders=args.decoders, stub_decoders=False, seed=args.seed)
    cfg = EnvConfig.preset(args.preset, num_envs=args.num_envs, device=args.device, seed=args.seed)
    cfg.sim = dataclasses.replace(cfg.sim, ground_contacts=mode)
    env = AptEnv(cfg, decoders=load_decoders(dec_args, args.device))
    policy, _ = load_policy(args.checkpoint, env, args.device)
    obs = env.get_observations()
    term = torch.zeros((), device=env.device)
    reward = torch.zeros((), device=env.device)
    vx = torch.zeros((), device=env.device)
    t0 = time.perf_counter()
    with torch.inference_mode():
        for _ in range(args.steps):
            obs, rew, dones, extras = env.step(policy(obs))
            term += (dones.bool() & ~extras["time_outs"].bool()).sum()
            reward += rew.mean()
            vx += env.sim.base_lin_vel_b[:, 0].mean()
    wall = time.perf_counter() - t0
    return {"ground_contacts": mode, "envs": args.num_envs, "steps": args.steps,
            "terminations": int(term), "terminations_per_env_s": float(term) / (args.num_envs * args.steps * cfg.policy_dt_s),
            "mean_reward_per_step": float(reward) / args.steps, "mean_forward_speed_m_s": float(vx) / args.steps,
            "nonfinite_resets": int(env.b.nonfinite_count), "wall_s": wall}


COLUMNS = [("ground_contacts", "contacts", "s"), ("terminations", "terminations", "d"),
           ("terminations_per_env_s", "per env-s", ".3f"), ("mean_reward_per_step", "reward/step", ".4f"),
           ("mean_forward_speed_m_s", "v_x [m/s]", ".3f"), ("nonfinite_resets", "NaN resets", "d"),
           ("wall_s", "wall [s]", ".1f")]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", default="pretrained/teacher_gpu_bc/teacher_policy.pt")
    p.add_argument("--decoders", default="pretrained/tvae/apt_module.pt")
    p.add_argument("--device", default="cpu")
    p.add_argument("--preset", default="obstacles")
    p.add_argument("--num-envs", type=int, default=32)
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None)
    args = p.parse_args()
    init_bench(args.device)
    rows = [run(mode, args) for mode in ("warp", "mujoco")]
    print(f"device: {device_name(args.device)}; {args.checkpoint} on the {args.preset} course")
    print_table(rows, COLUMNS)
    out = Path(args.out) if args.out else RESULTS_DIR / f"contact_paths_{card_tag(args.device)}.json"
    write_json(out, {"device": device_name(args.device), "checkpoint": args.checkpoint, "preset": args.preset,
                     "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
