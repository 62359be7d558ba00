"""Is the teacher's gait choice a function of the state, or a clock? The gait of each 2 Hz switch, per robot.

    python -m experiments.gait_sequence --checkpoint pretrained/teacher_gpu_gd15_promote2/teacher_policy.pt

The cards read the bound share as a coin (0.45-0.52 on every case, flat ground included, 2026-12-24), and the
Fig. 6B trend (more bound with speed and difficulty) is missing. A coin and a schedule give the same share.
This runs the eval's rollout (fixed straight command, friction 0.85, the policy's mean action) and records the
gait ``psi`` that each robot holds after each switch instant (the first step of a run and every
``gait_switch_period_steps`` after it), for flat ground at several speeds and obstacle lanes at 2 m/s. Per case:
the bound share, each robot's sequence (``B``/``T``), the share of robots whose sequence is the case's most
common one, and how many switches change the gait. If the sequences agree across robots, speeds and terrains,
the choice is a schedule that the S3 gait-diversity term (``(psi_bar - 0.5)^2`` over the last 10 switches)
pays for, not a choice by the state.
"""

from __future__ import annotations

import argparse
from collections import Counter

from bench.common import require_positive
from experiments import cpu_decoders, write_cpu_rows

CASES = (("flat", 1.0), ("flat", 2.0), ("flat", 3.0), ("flat", 5.0),
         ("hurdle", 2.0), ("high_step", 2.0), ("gap", 2.0), ("stairs", 2.0))


def sequences(checkpoint: str, decoders, terrain: str, speed: float, level: int, num_envs: int, seconds: float,
              seed: int) -> tuple[list[str], int]:
    """Each robot's gait after every switch instant while it lives ('B' bound, 'T' trot), and its iteration."""
    import torch

    from apt_warp.eval.rollout import (EvalCase, as_batch, batch_commands, hold_commands, load_policy,
                                       make_eval_env)

    case = EvalCase(speed, 1.0) if terrain == "flat" else EvalCase(speed, 1.0, terrain=terrain, level=level)
    env = make_eval_env(case, decoders, num_envs=num_envs, duration_s=seconds, device="cpu", seed=seed)
    policy, info = load_policy(checkpoint, env, "cpu")
    batch = as_batch(case, num_envs)
    held = batch_commands(batch, batch.env_case(env), env.device)
    obs, alive = env.get_observations(), torch.ones(num_envs, dtype=torch.bool)
    out = [""] * num_envs
    for _ in range(int(round(seconds / env.cfg.policy_dt_s))):
        switch = env.gait_switch_due().clone()  # the step about to run reads the gait output
        with torch.no_grad():
            obs, _, done, _ = env.step(policy(obs))
        hold_commands(env, held)
        alive &= ~done
        for i in torch.nonzero(switch & alive).flatten().tolist():
            out[i] += "B" if float(env.b.psi[i]) > 0.5 else "T"
    return out, int(info["iteration"])


def describe(seqs: list[str]) -> dict:
    """Bound share over all switches, the modal sequence and its share, gait changes per switch."""
    n = sum(len(s) for s in seqs)
    common, count = Counter(seqs).most_common(1)[0]
    changes = sum(sum(a != b for a, b in zip(s, s[1:])) for s in seqs)
    steps = sum(max(len(s) - 1, 0) for s in seqs)
    return {"bound_share": sum(s.count("B") for s in seqs) / max(n, 1), "modal_sequence": common,
            "modal_share": count / len(seqs), "changes_per_switch": changes / max(steps, 1)}


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--checkpoint", default="pretrained/teacher_gpu_gd15_promote2/teacher_policy.pt")
    p.add_argument("--decoders", default="pretrained/tvae/apt_module.pt")
    p.add_argument("--level", type=int, default=4, help="the obstacle lanes' paper level (1..10)")
    p.add_argument("--num-envs", type=int, default=8, help="robots per case")
    p.add_argument("--seconds", type=float, default=8.0, help="run length [s] (16 switches at 2 Hz)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    require_positive(p, num_envs=args.num_envs, seconds=args.seconds)
    decoders = cpu_decoders(p, args.checkpoint, args.decoders)
    rows, iteration = [], None
    for terrain, speed in CASES:
        seqs, iteration = sequences(args.checkpoint, decoders, terrain, speed, args.level, args.num_envs,
                                    args.seconds, args.seed)
        rows.append({"terrain": terrain, "speed_m_s": speed, **describe(seqs), "sequences": seqs})
    write_cpu_rows("gait_sequence", args, rows, [("terrain", "terrain", "s"), ("speed_m_s", "v [m/s]", "g"),
                                             ("bound_share", "bound", ".2f"), ("modal_share", "same seq", ".2f"),
                                             ("changes_per_switch", "changes", ".2f"), ("modal_sequence", "modal", "s")],
                          what=__doc__.split("\n")[0], checkpoint=args.checkpoint, iteration=iteration)


if __name__ == "__main__":
    main()
