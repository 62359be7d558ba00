"""Does the terrain curriculum promote the robots that the scorecard counts as successes? A policy's runs.

    python -m experiments.promotion_vs_success --checkpoint pretrained/teacher_gpu_gd15/teacher_policy.pt

The training's levels and the scorecard's success at a level disagree (2026-12-24: the hurdle, high-step
and gap lanes stand at paper levels 6.4-7.1 in training, while 6-15 % of the card's robots cross those
lanes at level 6 at 2 m/s). This runs the eval's rollout (fixed straight command, friction 0.85, the
lanes of each type at each level, ``--seconds`` like a training episode) at several speeds and gives
each robot the verdict of each candidate rule at its episode's end (death or time-out), as
``terrains.curriculum.level_moves`` gives it in training: ``p`` the progress along the lane, ``d`` the
distance from the spawn point, ``c`` the commanded distance ``v t`` up to the end:

* ``one obstacle``: promote if ``p`` is past the first section's longest obstacle (the default rule);
* ``two obstacles``: promote if ``p`` is past the second section's (one section further:
  ``--set env.curriculum.promote_distance_m``, 13.9 m on the paper course);
* ``two obstacles and alive``: the same, and the robot lives to the episode's end;
* ``two obstacles, full-episode demotion``: promote as ``two obstacles``, and ``c`` is the command over the
  whole episode (``--seconds``), as ``--set env.curriculum.demote_over_full_episode=true`` scores it;

and demote if ``d < 0.5 c`` and not promoted (each rule's). ``success`` is the scorecard's: alive at the
end and ``p`` at least 0.8 of the commanded distance. Per (speed, level) the table gives the shares
over the types; where a rule promotes more than it demotes at a level, training climbs past it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from bench.common import print_table, write_json
from experiments import RESULTS_DIR, cpu_decoders

RULES = ("one obstacle", "two obstacles", "two obstacles and alive", "two obstacles, full-episode demotion")


def verdicts(p, d, survived, t, speed: float, first_end_m: float, section_m: float, lane_m: float,
             episode_s: float, demote_ratio: float = 0.5) -> dict:
    """Shares of the agents (numpy arrays [N]: progress ``p`` [m], distance ``d`` [m], ``survived``,
    time survived ``t`` [s]) that each rule promotes / demotes (``terrains.curriculum.level_moves``, the
    training's rule; ``episode_s`` the episode's length for the full-episode demotion)."""
    import numpy as np
    import torch

    from terrains.curriculum import level_moves

    along = torch.as_tensor(p, dtype=torch.float32)
    disp = torch.stack([along, torch.as_tensor(np.sqrt(np.maximum(d ** 2 - p ** 2, 0.0)), dtype=torch.float32)], 1)
    c = torch.as_tensor(speed * t, dtype=torch.float32)
    alive = torch.as_tensor(survived > 0.5)
    moves = {rule: level_moves(disp, c, dist, demote_ratio, lane_m)
             for rule, dist in (("one obstacle", first_end_m), ("two obstacles", first_end_m + section_m))}
    _, short = level_moves(disp, c, float("inf"), demote_ratio, lane_m)  # fell short of its commands
    up = moves["two obstacles"][0] & alive
    moves["two obstacles and alive"] = (up, short & ~up)
    full = torch.full_like(c, speed * episode_s)
    moves["two obstacles, full-episode demotion"] = level_moves(disp, full, first_end_m + section_m, demote_ratio, lane_m)
    out = {}
    for rule in RULES:
        out[f"{rule}: promoted"] = float(moves[rule][0].float().mean())
        out[f"{rule}: demoted"] = float(moves[rule][1].float().mean())
    return out


def run_speed(speed: float, args, decoders) -> list[dict]:
    from apt_warp.eval.rollout import CaseBatch, EvalCase, eval_terrain, load_policy, make_eval_env, rollout
    from apt_warp.eval.scorecard import ScorecardConfig, distance_success

    cases = tuple(EvalCase(speed, 1.0, terrain=t, level=lv) for t in args.types for lv in args.levels)
    batch = CaseBatch(cases, args.num_envs)
    env = make_eval_env(batch, decoders, num_envs=batch.num_envs, duration_s=args.seconds, device="cpu",
                        seed=args.seed)
    tc, _ = eval_terrain(batch, batch.num_envs, args.seconds, args.seed)
    policy, info = load_policy(args.checkpoint, env, "cpu")
    num_steps = int(round(args.seconds / env.cfg.policy_dt_s))
    agents = rollout(env, policy, batch, num_steps, seed=args.seed)
    rows = []
    for k, case in enumerate(batch.cases):
        a = {key: v[agents["env_case"] == k] for key, v in agents.items()}
        success, _ = distance_success({"agents": a, "num_steps": num_steps}, speed,
                                      ScorecardConfig().success_distance_share, env.cfg.policy_dt_s)
        rows.append({"speed_m_s": speed, "terrain_type": case.terrain, "level": case.level,
                     "iteration": info["iteration"], "success": success, **verdicts(
                         a["distance_m"], a["displacement_m"], a["survived"], a["time_survived_s"], speed,
                         tc.first_obstacle_end_m, tc.section_length_m, tc.spawn_to_lane_end_m, args.seconds)})
    return rows


def summary(rows: list[dict], speeds, levels) -> list[dict]:
    """Per (speed, level): the shares averaged over the types."""
    import numpy as np

    keys = ["success"] + [f"{r}: {m}" for r in RULES for m in ("promoted", "demoted")]
    out = []
    for s in speeds:
        for lv in levels:
            sel = [r for r in rows if r["speed_m_s"] == s and r["level"] == lv]
            out.append({"speed_m_s": s, "level": lv, **{k: float(np.mean([r[k] for r in sel])) for k in keys}})
    return out


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--checkpoint", default="pretrained/teacher_gpu_gd15/teacher_policy.pt")
    p.add_argument("--decoders", default="pretrained/tvae/apt_module.pt")
    p.add_argument("--types", nargs="+", default=["stairs", "stepping_stones", "hurdle", "discrete", "high_step", "gap"])
    p.add_argument("--levels", type=int, nargs="+", default=[4, 6, 8], help="the paper's levels 1..10")
    p.add_argument("--speeds", type=float, nargs="+", default=[6.0, 4.0, 2.0, 1.0], help="forward commands [m/s]")
    p.add_argument("--num-envs", type=int, default=24, help="robots per (type, level, speed)")
    p.add_argument("--seconds", type=float, default=20.0, help="run length [s] (a training episode: 20)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=str(RESULTS_DIR / "promotion_vs_success_cpu.json"))
    args = p.parse_args(argv)
    if args.num_envs < 1 or not args.seconds > 0 or any(s <= 0 for s in args.speeds):
        p.error("--num-envs must be >= 1, --seconds > 0, --speeds > 0")
    decoders = cpu_decoders(p, args.checkpoint, args.decoders)
    rows = [r for s in args.speeds for r in run_speed(s, args, decoders)]
    table = summary(rows, args.speeds, args.levels)
    short = {"one obstacle": "1", "two obstacles": "2", "two obstacles and alive": "2+alive",
             "two obstacles, full-episode demotion": "2+full"}
    print_table(table, [("speed_m_s", "v [m/s]", "g"), ("level", "level", "d"), ("success", "success", ".2f")]
                + [(f"{r}: {m}", f"{short[r]} {m[:4]}", ".2f") for r in RULES for m in ("promoted", "demoted")])
    write_json(Path(args.out), {"what": __doc__.split("\n")[0], "checkpoint": args.checkpoint,
                                "decoders": args.decoders, "num_envs": args.num_envs, "seconds": args.seconds,
                                "seed": args.seed, "device": "cpu", "rules": list(RULES),
                                "by_speed_and_level": table, "cases": rows})


if __name__ == "__main__":
    main()
