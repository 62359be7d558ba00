#!/usr/bin/env python3
"""Cost of the learning side of one teacher iteration (paper networks), without the simulator.

On the fake env (``apt_warp.rl.fake_env``) with table S4's PPO settings: times the policy side of
the rollout (``AptPPO.act`` + ``process_env_step`` per step, env stepping subtracted) and the update
(5 epochs x 5 mini-batches of PPO, then the same for the estimator). Prints a table, writes JSON.

    python -m bench.teacher_update --device cpu --num-envs 256
    python -m bench.teacher_update --device cuda --num-envs 4096 --matmul-precision highest high

``--matmul-precision`` times each row under torch's float32 matmul precisions ('high' lets CUDA use
TF32, as the teacher's ``--matmul-precision high`` does); each row records the losses of its first
update, from the same seed and rollout in every row, so a row shows whether a precision keeps them.
``--loops rsl-rl sync-free graphed graphed-rollout`` times rsl-rl's PPO loop (four host syncs per
mini-batch), AptPPO's on-device one (``--set teacher.sync_free_update=true``, one sync per update), that
loop's steps replayed as CUDA graphs (``teacher.graphed_update=true`` as well) and, on top, the rollout's
policy side graphed (``teacher.graphed_rollout=true``; both CUDA only) side by side. The graphed row's
first-update losses should agree closely with the sync-free row's (the same rollout; float rounding, and
the mini-batch order if the capture moves the random stream, may differ); the graphed-rollout row samples
other actions (a graph draws its own random numbers), so only its times compare. On CUDA each graphed row
runs in a process of its own (``--in-process`` turns that off); a failed capture prints its traceback, and
``experiments/graph_capture_probe.py`` then finds the call that broke it.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

from bench.common import RESULTS_DIR, card_tag, device_name, print_table, write_json


def _sync(device: str) -> None:
    import torch

    if device.startswith("cuda"):
        torch.cuda.synchronize()


def measure(device: str, num_envs: int, horizon: int, repeats: int, precision: str = "highest",
            loop: str = "rsl-rl", capture_mode: str = "global") -> dict:
    import torch

    torch.set_float32_matmul_precision(precision)
    from apt_warp.rl.config import teacher_config
    from apt_warp.rl.fake_env import FakeAptEnv, FakeEnvConfig
    from apt_warp.rl.ppo import AptPPO

    cfg = teacher_config("paper", num_envs=num_envs, num_steps_per_env=horizon, sync_free_update=loop != "rsl-rl",
                         graphed_update=loop.startswith("graphed"), graphed_rollout=loop == "graphed-rollout",
                         graph_capture_mode=capture_mode)
    env = FakeAptEnv(FakeEnvConfig(num_envs=num_envs, device=device))
    torch.manual_seed(0)
    alg = AptPPO.construct_algorithm(env.get_observations(), env, {**cfg.train_cfg(), "multi_gpu": None}, device)
    best = {"rollout_s": float("inf"), "env_s": float("inf"), "update_s": float("inf")}
    first_losses = None  # of the first update: the same seed and rollout in every row, so rows compare
    for _ in range(repeats):
        obs = env.get_observations()
        _sync(device)
        t0 = time.perf_counter()
        env_s = 0.0
        with torch.inference_mode():
            for _ in range(horizon):
                actions = alg.act(obs)
                _sync(device)
                te = time.perf_counter()
                obs, rew, done, extras = env.step(actions)
                _sync(device)
                env_s += time.perf_counter() - te
                alg.process_env_step(obs, rew, done, extras)
            alg.compute_returns(obs)
        _sync(device)
        rollout = time.perf_counter() - t0
        t1 = time.perf_counter()
        losses = alg.update()
        _sync(device)
        if first_losses is None:
            first_losses = {k: losses[k] for k in ("value", "surrogate", "apt_objective", "estimator")}
        update = time.perf_counter() - t1
        best = {"rollout_s": min(best["rollout_s"], rollout - env_s), "env_s": min(best["env_s"], env_s),
                "update_s": min(best["update_s"], update)}
    samples = num_envs * horizon
    return {"num_envs": num_envs, "horizon": horizon, "samples": samples, "matmul_precision": precision,
            "update_loop": loop, "graph_capture_mode": capture_mode if loop.startswith("graphed") else None,
            "first_update_losses": first_losses,
            "policy_rollout_s": best["rollout_s"], "fake_env_s": best["env_s"], "update_s": best["update_s"],
            "update_samples_per_s": samples / best["update_s"],
            "policy_steps_per_s": samples / best["rollout_s"]}


def _row_in_own_process(args, loop: str, precision: str, num_envs: int) -> dict:
    """One row in a child process. A capture that fails leaves the CUDA generator in capture mode, so in
    one process every later row failed too ("Offset increment outside graph capture", H100, 2026-12-23)."""
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "row.json"
        cmd = [sys.executable, "-m", "bench.teacher_update", "--device", args.device, "--num-envs", str(num_envs),
               "--horizon", str(args.horizon), "--repeats", str(args.repeats), "--matmul-precision", precision,
               "--loops", loop, "--graph-capture-mode", args.graph_capture_mode, "--in-process", "--out", str(out)]
        rc = subprocess.run(cmd).returncode  # its table and any traceback go to this log
        if out.exists():
            return json.loads(out.read_text())["rows"][0]
        return {"num_envs": num_envs, "horizon": args.horizon, "matmul_precision": precision, "update_loop": loop,
                "error": f"the row's process ended with exit code {rc} and no result"}


def main() -> int:
    from apt_warp.rl.config import GRAPH_CAPTURE_MODES

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cpu")
    p.add_argument("--num-envs", type=int, nargs="+", default=[256])
    p.add_argument("--horizon", type=int, default=50)  # S4
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--matmul-precision", nargs="+", default=["highest"], choices=["highest", "high", "medium"])
    p.add_argument("--loops", nargs="+", default=["rsl-rl"],
                   choices=["rsl-rl", "sync-free", "graphed", "graphed-rollout"],
                   help="PPO update loops to time (AptPPO's sync_free_update, graphed_update, graphed_rollout)")
    p.add_argument("--graph-capture-mode", default="global", choices=GRAPH_CAPTURE_MODES,
                   help="the graphed rows' torch.cuda.graph capture_error_mode (teacher.graph_capture_mode)")
    p.add_argument("--in-process", action="store_true",
                   help="run the graphed rows in this process too (by default each has a process of its own on CUDA)")
    p.add_argument("--out", default=None)
    args = p.parse_args()
    import torch

    if args.device == "cpu":
        torch.set_num_threads(max(1, torch.get_num_threads()))
    rows = []
    for loop in args.loops:
        for prec in args.matmul_precision:
            for n in args.num_envs:
                if loop.startswith("graphed") and args.device.startswith("cuda") and not args.in_process:
                    rows.append(_row_in_own_process(args, loop, prec, n))
                    continue
                try:
                    rows.append(measure(args.device, n, args.horizon, args.repeats, prec, loop, args.graph_capture_mode))
                except (RuntimeError, ValueError) as e:  # e.g. a capture that fails: keep the other rows
                    traceback.print_exc()
                    print(f"{loop} / {prec} / {n} envs failed: {e}", file=sys.stderr)
                    rows.append({"num_envs": n, "horizon": args.horizon, "matmul_precision": prec,
                                 "update_loop": loop, "error": str(e)})
    print(f"teacher learning side on {device_name(args.device)} (paper networks, S4: 5 epochs x 5 mini-batches)")
    print_table(rows, [("update_loop", "update loop", "s"), ("matmul_precision", "fp32 matmul", "s"), ("num_envs", "envs", "d"), ("samples", "samples/it", "d"),
                       ("policy_rollout_s", "policy rollout [s]", ".3f"), ("update_s", "update [s]", ".3f"),
                       ("update_samples_per_s", "update samples/s", ".0f"),
                       ("policy_steps_per_s", "act steps/s", ".0f")])
    out = Path(args.out) if args.out else RESULTS_DIR / f"teacher_update_{card_tag(args.device)}.json"
    write_json(out, {"device": device_name(args.device), "rows": rows})
    return 1 if any("error" in r for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
