"""Does a CUDA-graphed env step (``EnvConfig.cuda_graphs``) compute what the plain step computes?

    python -m bench.env_graph_check --device cuda      # on a CPU (a dry run) graphs stay off

One env with graphs on runs some steps (the segments get captured), then, from each of several saved
states, takes the same step three times: graphed, plain, and plain again. The table gives the
largest difference of every output between graphed and plain, beside plain against plain (the
floor set by run-to-run differences of the physics on this device, e.g. atomics' order).
Short episodes make resets, and so the captured buffers' life across resets, part of the check.
A GPU-side check, kept beside the benchmarks because CUDA graphs need a CUDA device: on the CPU the
same comparison runs against emulated graphs in ``tests/test_graph_replay.py``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from bench.common import RESULTS_DIR, card_tag, device_name, init_bench, print_table, write_json


def step_outputs(env, actions) -> dict:
    obs, rewards, done, extras = env.step(actions)
    out = {f"obs/{k}": v.clone() for k, v in obs.items()}
    out.update(rewards=rewards.clone(), done=done.float(), time_outs=extras["time_outs"].float())
    return out


def max_diff(a: dict, b: dict) -> dict:
    return {k: float((a[k] - b[k]).abs().max()) for k in a}


def run(n: int, device: str, warm_steps: int, trials: int) -> dict:
    import torch

    from apt_warp.env import AptEnv, EnvConfig
    from apt_warp.tvae.frozen import FrozenDecoders

    cfg = EnvConfig.preset("obstacles", num_envs=n, device=device, cuda_graphs=True, episode_length_s=0.3)
    # random decoders: graphed and plain steps must agree for any weights
    env = AptEnv(cfg, decoders=FrozenDecoders.random_init(seed=0))
    g = torch.Generator(device=env.device).manual_seed(0)
    draw = lambda: 0.5 * torch.randn(n, env.num_actions, device=env.device, generator=g)  # noqa: E731
    for _ in range(warm_steps):
        env.step(draw())
    graphed_vs_plain, plain_vs_plain, resets = [], [], 0
    for _ in range(trials):
        actions, saved = draw(), env.state_dict()
        env.load_state_dict(saved)  # all three steps start from a loaded state
        graphed = step_outputs(env, actions)
        env.graphs.enabled = False
        env.load_state_dict(saved)
        plain = step_outputs(env, actions)
        env.load_state_dict(saved)
        again = step_outputs(env, actions)
        env.graphs.enabled = True
        graphed_vs_plain.append(max_diff(graphed, plain))
        plain_vs_plain.append(max_diff(plain, again))
        resets += int(plain["done"].sum())
        for _ in range(3):  # move on, graphed
            env.step(draw())
    rows = [{"output": k, "graphed_vs_plain": max(d[k] for d in graphed_vs_plain),
             "plain_vs_plain": max(d[k] for d in plain_vs_plain)} for k in graphed_vs_plain[0]]
    return {"worlds": n, "trials": trials, "resets_in_checked_steps": resets, "captured": env.graphs.captured,
            "capture_failure": env.graphs.failure, "rows": rows}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cuda")
    p.add_argument("--worlds", type=int, default=256)
    p.add_argument("--warm-steps", type=int, default=20)
    p.add_argument("--trials", type=int, default=8)
    p.add_argument("--out", default=None)
    args = p.parse_args()
    if not init_bench(args.device):
        print("no CUDA device: graphs stay off, both columns compare plain steps (a dry run of the check)")
    res = run(args.worlds, args.device, args.warm_steps, args.trials)
    res["device"] = device_name(args.device)
    out = Path(args.out) if args.out else RESULTS_DIR / f"env_graph_check_{card_tag(args.device)}.json"
    write_json(out, res)
    print(f"device: {res['device']}; {res['worlds']} worlds, {res['trials']} checked steps with "
          f"{res['resets_in_checked_steps']} resets; captured segments: {res['captured']}"
          + (f"; CAPTURE FAILED: {res['capture_failure']}" if res["capture_failure"] else ""))
    print_table(res["rows"], [("output", "output", "s"), ("graphed_vs_plain", "graphed vs plain", ".3g"),
                              ("plain_vs_plain", "plain vs plain", ".3g")])
    return 0


if __name__ == "__main__":
    sys.exit(main())
