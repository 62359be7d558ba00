"""Can the terrain curriculum climb at all under the env's commands? A Monte Carlo of its rule.

    python -m experiments.curriculum_rule_mc                   # 100k episodes per row, vx tops 1.5 3 7 m/s

Episodes of the env's length draw commands from the env's own sampler (``CommandSampler``: vx, vy,
heading, the fast-vx rule, standing mode, a resample every ``resample_s``) and are followed by an
ideal robot: it turns at the env's yaw-rate command and moves at the commanded body velocity,
or at most ``--speed-caps`` [m/s] (a policy that walks no faster). At the end each episode gets the
rule's verdict (``terrains.curriculum.level_moves``: promote past the first obstacle along +x,
demote under half the commanded distance). The table gives the shares promoted and demoted per
reset for each top of the vx range (the vx curriculum's start, its middle, the paper's 7 m/s) on
the CPU and the paper course: where promotions outnumber demotions a policy that tracks this well
climbs. No physics, no terrain, no falls: an upper bound on what a real policy can do.

    python -m experiments.curriculum_rule_mc --policy pretrained/teacher_gpu_bc/teacher_policy.pt

adds a row for a trained teacher: its deterministic actions in the env on the CPU obstacle course
(``--policy-envs`` worlds, ``--policy-seconds`` of simulated time, the full curriculum from levels 0-1,
the vx curriculum at its start), the shares taken from the env's own ``Curriculum/promoted_share``
and ``demoted_share`` weighted by the resets of each step; one row per ``--policy-global-noise`` mode
(``TerrainConfig.global_noise``: the rough noise of the other lanes by level, or drawn uniformly).
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from bench.common import print_table, write_json
from experiments import RESULTS_DIR
from terrains.config import GLOBAL_NOISE_MODES


def run_row(course: str, vx_top: float, speed_cap: float | None, args) -> dict:
    import torch

    from apt_warp.env.commands import CommandSampler
    from apt_warp.env.config import EnvConfig
    from terrains.curriculum import CurriculumConfig, level_moves

    env_cfg = EnvConfig.preset(course)
    tc, cc, rc = env_cfg.terrain, env_cfg.commands, env_cfg.randomization
    cmd_cfg = dataclasses.replace(cc, vx_curriculum=True, vx_curriculum_init_max_m_s=vx_top)
    n, dt = args.episodes, args.dt_s
    gen = torch.Generator().manual_seed(args.seed)
    sampler = CommandSampler(cmd_cfg, n, "cpu", gen)
    everyone = torch.ones(n, dtype=torch.bool)
    sampler.resample(everyone)
    lo, hi = rc.init_yaw_range_rad
    yaw = lo + (hi - lo) * torch.rand(n, generator=gen)
    pos = torch.zeros(n, 2)
    commanded = torch.zeros(n)
    steps = int(round(env_cfg.episode_length_s / dt))
    every = None if cmd_cfg.resample_s is None else int(round(cmd_cfg.resample_s / dt))
    for k in range(steps):
        if every and k > 0 and k % every == 0:
            sampler.resample(everyone)
        sampler.update_yaw_rate(yaw)
        v = sampler.vel[:, :2]
        commanded += v.norm(dim=1) * dt
        if speed_cap is not None:
            v = v * torch.clamp(speed_cap / v.norm(dim=1).clamp(min=1e-9), max=1.0).unsqueeze(1)
        c, s = torch.cos(yaw), torch.sin(yaw)
        pos += torch.stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1]], 1) * dt
        yaw = yaw + sampler.vel[:, 2] * dt
    cur = env_cfg.curriculum or CurriculumConfig()  # the env's own rule, as LaneCurriculum builds it
    promote_m = cur.promote_distance_for(tc)
    up, down = level_moves(pos, commanded, promote_m, cur.demote_ratio, tc.spawn_to_lane_end_m)
    return {
        "course": course, "vx_top_m_s": vx_top, "speed_cap_m_s": speed_cap, "follower": "ideal",
        "promote_distance_m": promote_m,
        "promoted_share": float(up.float().mean()), "demoted_share": float(down.float().mean()),
        "net_level_per_reset": float(up.float().mean() - down.float().mean()),
        "median_commanded_m": float(commanded.median()), "median_forward_progress_m": float(pos[:, 0].median()),
    }


def policy_row(args, global_noise: str) -> dict:
    import torch

    from apt_warp.eval.rollout import load_policy
    from apt_warp.tasks.command import add_common_arguments
    from apt_warp.tasks import teacher as T
    from apt_warp.tvae.source import load_decoders

    parser = argparse.ArgumentParser()
    add_common_arguments(parser)
    T.add_arguments(parser)
    targs = parser.parse_args(["--preset", "paper", "--num-envs", str(args.policy_envs), "--env-preset", "obstacles",
                               "--curriculum", "full", "--seed", str(args.seed), "--device", "cpu"])
    cfg = T.make_config(targs)
    env = T.make_env(targs, cfg, load_decoders(targs, "cpu"), "cpu", terrain_changes={"global_noise": global_noise})
    policy, _ = load_policy(args.policy, env, "cpu")
    cur = env.curriculum
    resets = promoted = demoted = 0.0
    obs = env.get_observations()
    with torch.no_grad():
        for _ in range(int(round(args.policy_seconds / env.cfg.policy_dt_s))):
            obs, _, done, _ = env.step(policy(obs))
            n = float(done.float().sum())
            resets += n
            promoted += n * float(cur.promoted_share)
            demoted += n * float(cur.demoted_share)
    share = lambda x: x / max(resets, 1.0)  # noqa: E731
    return {"course": "obstacles", "vx_top_m_s": float(env.commands.vx_max), "speed_cap_m_s": None,
            "follower": f"policy {args.policy}", "global_noise": global_noise, "promote_distance_m": cur.promote_distance_m,
            "promoted_share": share(promoted), "demoted_share": share(demoted),
            "net_level_per_reset": share(promoted - demoted), "resets": int(resets),
            "mean_level_end": float(cur.mean_level())}


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--episodes", type=int, default=100_000)
    p.add_argument("--vx-tops", type=float, nargs="+", default=[1.5, 3.0, 7.0], help="tops of the vx range [m/s]")
    p.add_argument("--speed-caps", type=float, nargs="+", default=[0.0, 1.0],
                   help="the ideal robot's top speed [m/s]; 0: none (it follows every command)")
    p.add_argument("--courses", nargs="+", default=["obstacles", "paper"], choices=["obstacles", "paper"])
    p.add_argument("--dt-s", type=float, default=0.02, help="integration step [s]")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--policy", help="also a row for this teacher policy file or checkpoint, in the env")
    p.add_argument("--policy-envs", type=int, default=64)
    p.add_argument("--policy-seconds", type=float, default=60.0, help="simulated time of the policy row [s]")
    p.add_argument("--policy-global-noise", nargs="+", default=["by_level"], choices=list(GLOBAL_NOISE_MODES),
                   help="a policy row for each of these TerrainConfig.global_noise modes")
    p.add_argument("--out", default=str(RESULTS_DIR / "curriculum_rule_mc_cpu.json"))
    args = p.parse_args(argv)
    if args.episodes < 1 or not args.dt_s > 0 or any(c < 0 for c in args.speed_caps):
        p.error("--episodes must be >= 1, --dt-s > 0 and --speed-caps >= 0")
    if args.policy and (args.policy_envs < 1 or not args.policy_seconds > 0 or not Path(args.policy).is_file()):
        p.error("--policy needs an existing file, --policy-envs >= 1 and --policy-seconds > 0")
    rows = [run_row(course, top, cap or None, args)
            for course in args.courses for top in args.vx_tops for cap in args.speed_caps]
    if args.policy:
        rows += [policy_row(args, mode) for mode in args.policy_global_noise]
    print_table(rows, [("follower", "follower", ""), ("course", "course", ""), ("global_noise", "noise", ""), ("vx_top_m_s", "vx top [m/s]", ".1f"),
                       ("speed_cap_m_s", "speed cap [m/s]", ".1f"), ("promote_distance_m", "promote at [m]", ".2f"),
                       ("promoted_share", "promoted", ".3f"), ("demoted_share", "demoted", ".3f"),
                       ("net_level_per_reset", "net / reset", "+.3f"),
                       ("median_commanded_m", "median commanded [m]", ".1f"),
                       ("median_forward_progress_m", "median +x [m]", ".1f")])
    write_json(Path(args.out), {"what": __doc__.split("\n")[0], "episodes_per_row": args.episodes, "dt_s": args.dt_s,
                          "seed": args.seed, "rows": rows})


if __name__ == "__main__":
    main()
