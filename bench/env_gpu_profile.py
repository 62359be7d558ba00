#!/usr/bin/env python3
"""Device time of the graphed env step, per segment and per kernel (where ``bench/env_breakdown.py``
gives host wall time per phase of the plain step).

    python -m bench.env_gpu_profile --device cuda --worlds 8192     # paper course, CUDA graphs on
    python -m bench.env_gpu_profile --device cpu --worlds 4         # a dry run of the code path

With ``EnvConfig.cuda_graphs`` the step is five replays (pre_physics, the sim's physics+sensor graph,
post_physics, reset, observations) plus a little host glue. CUDA events recorded on the stream
around each replay give each segment's device time without synchronising inside the step; the
table reports their means over ``--steps`` steps beside the whole step's. Then ``torch.profiler``
records a few more steps and the table lists the kernels with the most device time (kernels
replayed from graphs appear under their own names where CUPTI traces graph nodes). On the CPU
there are no events: segments are timed with a device synchronisation around each.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict
from pathlib import Path

from bench.common import RESULTS_DIR, card_tag, device_name, init_bench, print_table, write_json


class SegmentClock:
    """Times the env's graphed segments and the sim step: CUDA events on the stream, or synchronised
    wall time on the CPU. ``means_ms()`` gives the means of what was timed while ``enabled``."""

    def __init__(self, env):
        import torch

        self.cuda = env.device.type == "cuda"
        self.env = env
        self.pairs: dict[str, list] = defaultdict(list)
        self.enabled = False
        self._torch = torch
        run, step = env.graphs.run, env.sim.step

        def timed_run(name, fn):
            self._timed(name, lambda: run(name, fn))

        env.graphs.run = timed_run
        env.sim.step = lambda: self._timed("physics + sensors (sim graph)", step)

    def _mark(self):
        if self.cuda:
            e = self._torch.cuda.Event(enable_timing=True)
            e.record()
            return e
        import warp as wp

        wp.synchronize()
        return time.perf_counter()

    def _timed(self, name, fn):
        if not self.enabled:
            return fn()
        a = self._mark()
        out = fn()
        self.pairs[name].append((a, self._mark()))
        return out

    def step(self, actions):
        a = self._mark()
        self.env.step(actions)
        self.pairs["whole step"].append((a, self._mark()))

    def means_ms(self) -> dict[str, float]:
        if self.cuda:
            self._torch.cuda.synchronize()
            el = lambda a, b: a.elapsed_time(b)  # noqa: E731  [ms]
        else:
            el = lambda a, b: 1e3 * (b - a)  # noqa: E731
        return {k: sum(el(a, b) for a, b in v) / len(v) for k, v in self.pairs.items()}


def top_kernels(env, actions, steps: int, limit: int) -> list[dict]:
    """Device time per kernel name over ``steps`` profiled steps, most first (CUDA only)."""
    import torch
    from torch.profiler import ProfilerActivity, profile

    torch.cuda.synchronize()
    with profile(activities=[ProfilerActivity.CUDA]) as prof:
        for _ in range(steps):
            env.step(actions)
        torch.cuda.synchronize()
    totals: dict[str, list[float]] = {}
    for ev in prof.key_averages():  # kernel entries are the CUDA-side events; CPU ops carry no self device time
        us = getattr(ev, "self_device_time_total", None) or getattr(ev, "self_cuda_time_total", 0.0)
        if getattr(ev.device_type, "name", "") == "CUDA" and us > 0:
            totals[ev.key] = [us, ev.count]
    total_us = sum(v[0] for v in totals.values())
    rows = [{"kernel": k[:90], "ms_per_step": v[0] / steps / 1e3, "launches_per_step": v[1] / steps,
             "share_of_kernel_time": v[0] / total_us if total_us else None}
            for k, v in sorted(totals.items(), key=lambda kv: -kv[1][0])[:limit]]
    return rows


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cuda")
    p.add_argument("--worlds", type=int, default=None, help="default: 8192 on CUDA, 4 on CPU")
    p.add_argument("--preset", default=None, help="env preset (default: paper on GPU, obstacles on CPU)")
    p.add_argument("--steps", type=int, default=None, help="timed steps (default 50 on CUDA, 5 on CPU)")
    p.add_argument("--warmup", type=int, default=20)
    p.add_argument("--profile-steps", type=int, default=5, help="steps under torch.profiler (CUDA only; 0: none)")
    p.add_argument("--top", type=int, default=30, help="kernels listed")
    p.add_argument("--out", default=None, help="JSON path (default bench/results/env_gpu_profile_<card>.json)")
    args = p.parse_args()
    gpu = init_bench(args.device)

    import torch

    from apt_warp.env import AptEnv, EnvConfig
    from apt_warp.tvae.frozen import FrozenDecoders

    n = args.worlds or (8192 if gpu else 4)
    steps = args.steps or (50 if gpu else 5)
    preset = args.preset or ("paper" if gpu else "obstacles")
    cfg = EnvConfig.preset(preset, num_envs=n, device=args.device)
    cfg.cuda_graphs = gpu
    t0 = time.perf_counter()
    # random decoders: the step costs the same whatever their weights
    env = AptEnv(cfg, decoders=FrozenDecoders.random_init(seed=0))
    build_s = time.perf_counter() - t0
    g = torch.Generator(device=env.device).manual_seed(0)
    actions = 0.3 * torch.randn(n, env.num_actions, device=env.device, generator=g)
    clock = SegmentClock(env)
    for _ in range(args.warmup):  # captures the graphs
        env.step(actions)
    clock.enabled = True
    t0 = time.perf_counter()
    for _ in range(steps):
        clock.step(actions)
    means = clock.means_ms()
    wall_ms = 1e3 * (time.perf_counter() - t0) / steps
    clock.enabled = False
    step_ms = means.pop("whole step")
    rows = [{"segment": k, "ms_per_step": v, "share_of_step": v / step_ms} for k, v in means.items()]
    rows.append({"segment": "host glue between segments", "ms_per_step": step_ms - sum(means.values()),
                 "share_of_step": 1.0 - sum(means.values()) / step_ms})
    name = device_name(args.device)
    print(f"device: {name}; {n} worlds, '{preset}' course, graphs {env.graphs.captured or 'off'}; "
          f"whole step {step_ms:.3f} ms on the device clock, {wall_ms:.3f} ms wall = {n / wall_ms * 1e3:,.0f} policy steps/s")
    print_table(rows, [("segment", "segment", "s"), ("ms_per_step", "ms/step", ".3f"), ("share_of_step", "of step", ".1%")])
    kernels = []
    if gpu and args.profile_steps > 0:
        try:
            kernels = top_kernels(env, actions, args.profile_steps, args.top)
        except Exception as exc:  # the profiler is a best effort: the segment table stands alone
            print(f"torch.profiler failed: {type(exc).__name__}: {exc}")
        if kernels:
            print_table(kernels, [("kernel", "kernel", "s"), ("ms_per_step", "ms/step", ".4f"),
                                  ("launches_per_step", "launches", ".1f"), ("share_of_kernel_time", "share", ".1%")])
    out = Path(args.out) if args.out else RESULTS_DIR / f"env_gpu_profile_{card_tag(args.device)}.json"
    write_json(out, {"device": name, "worlds": n, "preset": preset, "timed_steps": steps, "build_s": build_s,
                     "graphs": env.graphs.captured, "capture_failure": env.graphs.failure,
                     "step_ms_device_clock": step_ms, "step_ms_wall": wall_ms, "policy_steps_per_s": n / wall_ms * 1e3,
                     "segments": rows, "top_kernels": kernels})
    return 0


if __name__ == "__main__":
    sys.exit(main())
