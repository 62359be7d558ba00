"""Does the gait-diversity term pay a teacher for using both gaits, at S3's weight and at a stronger one?

    python -m experiments.gait_incentive          # CPU: the shipped teacher, 4 lanes x 2 gait modes x 2 weights

Under the default ``exp`` composition the S3 gait-diversity term (-15 (psi_bar - 0.5)^2 /s) only damps
the positive reward, by about 8 % for the shipped teacher's trot-heavy choice (docs/teacher.md, "Reward
composition"); adding it outside the composition collapsed a GPU run. A larger weight inside the
composition keeps every step's reward >= 0 (ending an episode never pays) while one gait costs more:
at weight w and schedule coefficient c a robot that keeps one gait keeps exp(-w c / 4 / T) of its
positive reward. This probe measures, in the env's own reward code, what PPO would see: the shipped
teacher's own gait choice (``auto``) against a fair coin at every 2 Hz switch (``random``, what a policy
that samples both gaits does) on flat ground and on the hurdle, high-step and gap lanes, 2 m/s, each
under ``--weights``. The dynamics of a (lane, mode) pair are the same under every weight (same seed;
the weight changes only the reward), which the table shows in its alive and speed columns. Both
readings of psi_bar are run (``--means``: ``filled``, the 10-entry history that the first choice fills,
under which the shipped lineage trained; ``episode``, the mean of the episode's choices so far). Per run:
share alive, speed, bound fraction, the return per robot over the run (reward of every step it lived,
the termination penalty included), that return per second alive and the gait-diversity term per
second (weighted, before composition). Where ``random`` returns more than ``auto`` under a
weight, that weight makes sampling both gaits pay for this policy.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from bench.common import print_table, require_positive
from experiments import write_cpu_rows

ROOT = Path(__file__).resolve().parents[1]
LANES = ((None, None), ("hurdle", 4), ("high_step", 4), ("gap", 4))
COLUMNS = [("lane", "lane", "s"), ("gait", "gait", "s"), ("gait_diversity_mean", "psi_bar", "s"),
           ("gait_diversity_weight", "w_gd", "g"),
           ("survived", "alive", ".2f"), ("forward_speed_m_s", "v [m/s]", ".2f"), ("bound_fraction", "bound", ".2f"),
           ("return_per_robot", "return", ".2f"), ("reward_per_s", "reward/s", ".3f"),
           ("gait_diversity_per_s", "gd/s", ".3f")]


def run(lane, gait: str, mean: str, weight: float, decoders, ckpt: Path, args) -> dict:
    from apt_warp.eval.replay import RewardTally
    from apt_warp.eval.rollout import EvalCase, rollout
    from apt_warp.rl.checkpoint import read_checkpoint
    from apt_warp.tasks.eval import case_env
    from kernels.rewards import TERM_INDEX

    terrain, level = lane
    case = EvalCase(vx_m_s=args.speed, tau_dec_scale=1.0, gait=gait, terrain=terrain, level=level)
    env, (policy, info, meta) = case_env(case, decoders, ckpt, num_envs=args.num_envs, duration_s=args.duration_s,
                                         device="cpu", seed=args.seed, tag="gait_incentive",
                                         env_changes={"rewards.weights.gait_diversity": weight,
                                                      "rewards.gait_diversity_mean": mean})
    iteration = args.iteration if args.iteration is not None else int(read_checkpoint(ckpt).get("iteration") or 0)
    env.set_training_iteration(iteration)
    c_gd, _ = env.gait_coefficients()
    tally = RewardTally(env)
    out = rollout(tally, policy, case, int(round(args.duration_s / env.cfg.policy_dt_s)), seed=args.seed)
    alive_s = np.maximum(out["time_survived_s"], env.cfg.policy_dt_s)
    lived = np.maximum(out["alive_steps"], 1)
    return {"lane": "flat" if terrain is None else f"{terrain} L{level}", "terrain": terrain, "level": level,
            "gait": gait, "gait_diversity_mean": mean, "gait_diversity_weight": weight, "c_gd": float(c_gd), "iteration": iteration,
            "survived": float(out["survived"].mean()), "time_survived_s": float(out["time_survived_s"].mean()),
            "forward_speed_m_s": float(np.mean(out["distance_m"] / alive_s)),
            "bound_fraction": float(out["bound_steps"].sum() / lived.sum()),
            "return_per_robot": float(tally.ret.mean()),
            "reward_per_s": float(np.mean(tally.ret.numpy() / alive_s)),
            "gait_diversity_per_s": float(np.mean(tally.terms[:, TERM_INDEX["gait_diversity"]].numpy() / alive_s))}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", default="pretrained/teacher_gpu/teacher_policy.pt")
    p.add_argument("--weights", type=float, nargs="+", default=[-15.0, -75.0],
                   help="gait-diversity weights to compare (S3: -15)")
    p.add_argument("--means", nargs="+", default=["filled", "episode"], choices=["filled", "episode"],
                   help="what psi_bar averages (RewardConfig.gait_diversity_mean)")
    p.add_argument("--speed", type=float, default=2.0, help="commanded vx [m/s]")
    p.add_argument("--num-envs", type=int, default=16)
    p.add_argument("--duration-s", type=float, default=10.0)
    p.add_argument("--iteration", type=int, default=None,
                   help="training iteration of the gait-term schedules (default: the checkpoint's)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None)
    args = p.parse_args()
    require_positive(p, num_envs=args.num_envs, duration_s=args.duration_s)
    if any(w > 0 for w in args.weights):
        p.error(f"--weights are penalties (<= 0), got {args.weights}")

    from apt_warp.warp_init import init_warp

    init_warp()
    import torch

    from apt_warp.tasks.teacher import match_checkpoint_file_decoders
    from apt_warp.tvae.source import load_decoders

    torch.manual_seed(args.seed)
    ckpt = ROOT / args.checkpoint
    source = argparse.Namespace(decoders=None, stub_decoders=False, seed=args.seed)
    match_checkpoint_file_decoders(source, ckpt)  # the decoders the teacher was trained with
    decoders = load_decoders(source, "cpu")
    rows = []
    for lane in LANES:
        for gait in ("auto", "random"):
            for mean in args.means:
                for weight in args.weights:
                    rows.append(run(lane, gait, mean, weight, decoders, ckpt, args))
                    print_table(rows[-1:], COLUMNS, flush=True)
    write_cpu_rows("gait_incentive", args, rows, COLUMNS, checkpoint=args.checkpoint)
    return 0


if __name__ == "__main__":
    sys.exit(main())
