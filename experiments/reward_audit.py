"""Does the teacher's reward pay a walking policy more than a standing one, per second alive?

    python -m experiments.reward_audit            # CPU: 3 drivers x 3 commands x 16 flat worlds x 10 s

Not in the paper. The CPU teacher runs from the cloned trot (docs/teacher.md) drift from walking
back to standing while their return rises. This audit evaluates fixed drivers from the stance under
fixed forward commands (the eval env: friction 0.85, no added mass, flat) with the reward weights
of training iteration ``--iteration`` and reports, per second alive, the composed reward the
teacher sees, its positive part (tracking, airtime), the sum of the weighted penalties and the
largest ones. Drivers:

- ``walk``: the shipped walking teacher (pretrained/teacher_bc), trots at about 0.46 m/s at 0.5 m/s;
- ``stand (tau_dec x 0)``: the same actor with its decoder torque scaled to zero: it stands in place
  (the PD law on its aux action alone), so its penalties are those of this actor standing;
- ``stand (GPU teacher)``: pretrained/teacher, the H100 run that stays up and does not walk.

Every number is measured in the env's own reward code (the tally of experiments/decoder_probe.py).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from bench.common import print_table, require_positive
from experiments import write_cpu_rows
from experiments.decoder_probe import RewardTally, rollout_row

ROOT = Path(__file__).resolve().parents[1]
DRIVERS = (("walk", "pretrained/teacher_bc/teacher_policy.pt", 1.0),
           ("stand (tau_dec x 0)", "pretrained/teacher_bc/teacher_policy.pt", 0.0),
           ("stand (GPU teacher)", "pretrained/teacher/teacher_policy.pt", 1.0))
COLUMNS = [("driver", "driver", "s"), ("cmd_vx_m_s", "cmd vx", ".1f"), ("survived", "alive", ".2f"),
           ("forward_speed_m_s", "v [m/s]", ".2f"), ("reward_per_s", "reward/s", ".3f"),
           ("positive_per_s", "pos/s", ".3f"), ("penalties_per_s", "pen/s", ".2f"),
           ("lin_vel_tracking_per_s", "lin/s", ".3f"), ("largest", "largest penalties /s", "s")]


def run(label: str, path: str, tau_scale: float, vx: float, decoders, args) -> dict:
    from apt_warp.eval.rollout import EvalCase, load_policy, make_eval_env, rollout
    from kernels.rewards import REWARD_TERMS

    case = EvalCase(vx_m_s=vx, tau_dec_scale=tau_scale)
    env = make_eval_env(case, decoders, num_envs=args.num_envs, duration_s=args.duration_s, device="cpu",
                        seed=args.seed)
    env.set_training_iteration(args.iteration)
    policy, _ = load_policy(ROOT / path, env, "cpu")
    tally = RewardTally(env)
    out = rollout(tally, policy, case, int(round(args.duration_s / env.cfg.policy_dt_s)))
    row = rollout_row(env, tally, out)
    alive_s = np.maximum(out["time_survived_s"], env.cfg.policy_dt_s)
    per_s = {name: float(np.mean(tally.terms[:, k].numpy() / alive_s)) for k, (name, _) in enumerate(REWARD_TERMS)}
    weight = dict(REWARD_TERMS)
    penalties = {n: v for n, v in per_s.items() if weight[n] < 0 and n != "termination"}
    largest = sorted(penalties.items(), key=lambda kv: kv[1])[:3]
    return {"driver": label, "policy": path, "tau_dec_scale": tau_scale, "cmd_vx_m_s": vx, **row,
            "positive_per_s": float(sum(v for n, v in per_s.items() if weight[n] > 0)),
            "penalties_per_s": float(sum(penalties.values())),
            "largest": ", ".join(f"{n} {v:.2f}" for n, v in largest), "terms_per_s": per_s}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--speeds", type=float, nargs="+", default=[0.5, 1.0, 1.5], help="commanded vx [m/s]")
    p.add_argument("--num-envs", type=int, default=16)
    p.add_argument("--duration-s", type=float, default=10.0)
    p.add_argument("--iteration", type=int, default=880, help="training iteration of the gait-term schedules")
    p.add_argument("--decoders", default=None, help="TVAE artefact (default: the shipped one)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None)
    args = p.parse_args()
    require_positive(p, num_envs=args.num_envs, duration_s=args.duration_s)

    from apt_warp.warp_init import init_warp

    init_warp()
    import torch

    from apt_warp.env.config import EnvConfig
    from apt_warp.tvae.source import SHIPPED_DECODERS
    from apt_warp.tvae.frozen import FrozenDecoders

    torch.manual_seed(args.seed)
    artefact = Path(args.decoders) if args.decoders else SHIPPED_DECODERS
    decoders = FrozenDecoders.from_artifact(artefact)
    rows = []
    for vx in args.speeds:
        for label, path, tau_scale in DRIVERS:
            rows.append(run(label, path, tau_scale, vx, decoders, args))
            print_table(rows[-1:], COLUMNS, flush=True)
    rew = EnvConfig().rewards
    write_cpu_rows("reward_audit", args, rows, COLUMNS, decoders=str(artefact),
                   reward={"composition": rew.composition, "exp_temperature_per_s": rew.exp_temperature_per_s})
    return 0


if __name__ == "__main__":
    sys.exit(main())
