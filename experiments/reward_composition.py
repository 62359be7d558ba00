"""How much learning signal each reward composition gives the initial teacher policy.

    python -m experiments.reward_composition                  # 64 flat worlds on the CPU, 300 policy steps

Actions are drawn like the untrained APT head's: N(0, 1) on the latent and aux components, N(0, 2)
on the gait logit. Per composition ('sum', 'clip', 'exp'; apt_warp.env.config.RewardConfig) the
table gives the per-second step reward with the termination penalty taken out (what PPO sees
besides termination), its spread, and the share of steps where it is non-zero and positive, beside
the three largest weighted S3 penalties per second (before composition): the reason a plain sum
favours ending episodes and a clipped sum is zero.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from bench.common import card_tag, device_name, print_table, write_json
from experiments import RESULTS_DIR


def run_row(composition: str, args) -> dict:
    import torch

    from apt_warp.env import AptEnv, EnvConfig
    from apt_warp.layouts import ACTION
    from apt_warp.tvae.source import SHIPPED_DECODERS
    from apt_warp.tvae.frozen import FrozenDecoders
    from kernels.rewards import REWARD_TERMS, TERM_INDEX

    cfg = EnvConfig.preset("default", num_envs=args.num_envs, device=args.device, seed=args.seed)
    cfg.rewards.composition = composition
    cfg.rewards.exp_temperature_per_s = args.exp_temperature
    env = AptEnv(cfg, decoders=FrozenDecoders.from_artifact(SHIPPED_DECODERS, device=args.device))
    g = torch.Generator(device=env.device).manual_seed(args.seed + 1)
    dt, k_term = cfg.policy_dt_s, TERM_INDEX["termination"]
    weights = torch.tensor([w for _, w in REWARD_TERMS], device=env.device)
    rewards, term_sums = [], torch.zeros(len(REWARD_TERMS), device=env.device)
    for _ in range(args.steps):
        a = torch.randn(args.num_envs, ACTION.dim, device=env.device, generator=g)
        a[:, ACTION["gait_logit"]] *= 2.0 ** 0.5
        _, r, _, _ = env.step(a)
        rewards.append((r - env.b.terms[:, k_term] * weights[k_term] * dt) / dt)
        term_sums += env.b.terms.mean(dim=0) * weights
    per_s = torch.stack(rewards)
    term_means = {name: float(term_sums[k] / args.steps) for name, k in TERM_INDEX.items()}
    worst = sorted(((v, n) for n, v in term_means.items() if n != "termination"))[:3]
    return {"composition": composition, "mean_per_s": float(per_s.mean()), "std_per_s": float(per_s.std()),
            "nonzero_share": float((per_s.abs() > 1e-9).float().mean()),
            "positive_share": float((per_s > 0).float().mean()),
            "largest_penalties_per_s": {n: v for v, n in worst}, "term_means_per_s": term_means}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cpu")
    p.add_argument("--num-envs", type=int, default=64)
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--exp-temperature", type=float, default=25.0, help="T [reward/s] of the 'exp' row")
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args()
    import torch

    torch.set_num_threads(2)
    rows = [run_row(c, args) for c in ("sum", "clip", "exp")]
    for r in rows:
        r["largest"] = ", ".join(f"{n} {v:.1f}" for n, v in r["largest_penalties_per_s"].items())
    print_table(rows, [("composition", "composition", "s"), ("mean_per_s", "mean [1/s]", ".3f"),
                       ("std_per_s", "std [1/s]", ".3f"), ("nonzero_share", "non-zero", ".4f"),
                       ("positive_share", "positive", ".4f"), ("largest", "largest S3 penalties [1/s]", "s")])
    for r in rows:
        del r["largest"]
    out = args.out or RESULTS_DIR / f"reward_composition_{card_tag(args.device)}.json"
    write_json(out, {"device": device_name(args.device), "num_envs": args.num_envs, "steps": args.steps,
                     "seed": args.seed, "exp_temperature_per_s": args.exp_temperature,
                     "policy": "untrained APT head: N(0,1) latent and aux, N(0,2) gait logit",
                     "env": "preset default (flat), shipped decoders", "rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
