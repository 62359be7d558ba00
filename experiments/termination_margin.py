"""Is the joint-limit termination the cause of a fall or a symptom of it? The eval rollout with a margin.

    python -m experiments.termination_margin            # shipped GPU teacher, rough levels 4 and 7, 1 m/s, 16 x 10 s

Runs the eval's rollout (``apt_warp.eval.rollout``: fixed command, friction 0.85, one lane per run)
once per (level, margin), the margin being ``TerminationConfig.joint_limit_margin_rad`` (0 = the
paper's rule: a joint past its MJCF range ends the episode). If the robots that a joint limit ends
at margin 0 would have walked on, more of them survive with the margin; if the limit only comes just
before they fall, they end a moment later by another rule and the survival stays. The table gives
the survivors, the mean time survived, and which rules and joints ended the rest.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from bench.common import print_table, write_json
from experiments import RESULTS_DIR, cpu_decoders


def run_row(level: int, margin: float, args, decoders) -> dict:
    from apt_warp.eval.metrics import fall_reasons, limit_joints
    from apt_warp.eval.rollout import EvalCase, load_policy, make_eval_env, rollout

    case = EvalCase(args.speed, 1.0, terrain=args.terrain, level=level)
    env = make_eval_env(case, decoders, num_envs=args.num_envs, duration_s=args.duration, device="cpu",
                        seed=args.seed)
    env.cfg.terminations.joint_limit_margin_rad = margin  # read by the termination kernel at every step
    policy, _ = load_policy(args.checkpoint, env, "cpu")
    agents = rollout(env, policy, case, int(round(args.duration / env.cfg.policy_dt_s)), seed=args.seed)
    reasons = fall_reasons(agents["survived"], agents["end_reason"])
    return {"terrain": f"{args.terrain} level {level}", "margin_rad": margin,
            "survived": int(agents["survived"].sum()), "num_envs": args.num_envs,
            "mean_time_survived_s": float(agents["time_survived_s"].mean()),
            "fall_reasons": reasons, "limit_joints": limit_joints(agents["survived"], agents["end_joint"]),
            "ended_by": ", ".join(f"{k} {v}" for k, v in reasons.items() if v) or "-"}


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--checkpoint", default="pretrained/teacher_gpu_bc/teacher_policy.pt")
    p.add_argument("--decoders", default="pretrained/tvae/apt_module.pt")
    p.add_argument("--terrain", default="rough")
    p.add_argument("--levels", type=int, nargs="+", default=[4, 7], help="the paper's levels 1..10")
    p.add_argument("--margins", type=float, nargs="+", default=[0.0, 0.1], help="joint-limit margins [rad]")
    p.add_argument("--speed", type=float, default=1.0, help="forward command [m/s]")
    p.add_argument("--num-envs", type=int, default=16)
    p.add_argument("--duration", type=float, default=10.0, help="[s]")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=str(RESULTS_DIR / "termination_margin_cpu.json"))
    args = p.parse_args(argv)
    if any(m < 0 for m in args.margins) or args.num_envs < 1 or not args.duration > 0:
        p.error("--margins must be >= 0, --num-envs >= 1, --duration > 0")
    decoders = cpu_decoders(p, args.checkpoint, args.decoders)
    rows = [run_row(level, m, args, decoders) for level in args.levels for m in args.margins]
    print_table(rows, [("terrain", "terrain", ""), ("margin_rad", "margin [rad]", ".2f"), ("survived", "survived", "d"),
                       ("num_envs", "of", "d"), ("mean_time_survived_s", "mean t [s]", ".2f"),
                       ("ended_by", "ended by (rule: robots)", "")])
    write_json(Path(args.out), {"what": __doc__.split("\n")[0], "checkpoint": args.checkpoint,
                                "decoders": args.decoders, "speed_m_s": args.speed, "duration_s": args.duration,
                                "seed": args.seed, "device": "cpu", "rows": rows})


if __name__ == "__main__":
    main()
