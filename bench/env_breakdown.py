#!/usr/bin/env python3
"""Where one ``AptEnv.step`` spends its time: wall time per phase, with random actions.

    python -m bench.env_breakdown --device cuda --worlds 4096     # paper course
    python -m bench.env_breakdown --device cpu --worlds 16        # obstacles course

Each phase of the step (decoders, the captured physics+sensor graph, terminations, rewards,
logging, resets, observations, ...) is wrapped so that the device is synchronised before and
after it, and its wall time is summed; "rest of step" is what no wrapper covers (action split,
gait bookkeeping, torch glue). An untimed pass first counts each phase's torch ops (those that
launch a kernel) and Warp launches: on a GPU each costs host time whatever the world count, so
their sum bounds how fast a step can be at small world counts. The synchronisation removes the
overlap between host and device that the plain step enjoys, so the sum exceeds the unwrapped step
time, which is also reported:
the table says where the time goes, `bench/env_throughput.py` how fast the step is.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from bench.common import (RESULTS_DIR, card_tag, device_name, device_sync, init_bench, print_table, time_loop,
                          write_json)

# (label, owner attribute path, method name): the phases of AptEnv.step, in call order
PHASES = (
    ("decoders (tau_dec)", "", "decoders"),
    ("physics + sensors graph", "sim", "step"),
    ("sensor readout", "", "_read_sensors"),
    ("histories", "", "_advance_histories"),
    ("terminations", "", "_terminations"),
    ("rewards", "", "_rewards"),
    ("logging", "", "_log_values"),
    ("resets", "", "_reset"),
    ("observations", "", "_compute_observations"),
)


class PhaseTimer:
    """Wraps callables so each call is synchronised and timed; ``totals[label]`` in seconds. A
    phase called from inside another (a reset reads the sensors) counts towards the outer one."""

    def __init__(self, sync):
        self.sync = sync
        self.totals: dict[str, float] = {}
        self.enabled = False
        self.depth = 0
        self.current = REST  # the outermost phase running now (read by OpCounter)

    def wrap(self, label: str, fn):
        self.totals[label] = 0.0

        def timed(*args, **kwargs):
            if not self.enabled or self.depth:
                return fn(*args, **kwargs)
            self.sync()
            t0 = time.perf_counter()
            self.depth += 1
            self.current = label
            try:
                out = fn(*args, **kwargs)
            finally:
                self.depth -= 1
                self.current = REST
            self.sync()
            self.totals[label] += time.perf_counter() - t0
            return out

        return timed


REST = "rest of step"
# torch ops that only make views or allocate: no kernel launch on a GPU
NO_KERNEL_OPS = frozenset({"view", "_unsafe_view", "as_strided", "select", "slice", "expand", "unsqueeze", "squeeze",
                           "reshape", "_reshape_alias", "alias", "t", "transpose", "permute", "detach", "unbind",
                           "split", "chunk", "lift_fresh", "empty", "empty_strided", "empty_like"})


class OpCounter:
    """Counts, per phase of ``timer``, the torch ops that launch a kernel (every op the dispatcher
    runs, views and bare allocations excepted) and the Warp launches and graph replays. On a GPU
    each is a kernel launch with a few microseconds of host time, whatever the world count."""

    def __init__(self, timer: PhaseTimer):
        self.timer = timer
        self.torch_ops: dict[str, int] = {}
        self.warp_launches: dict[str, int] = {}

    def count(self, fn, steps: int) -> None:
        import torch.utils._python_dispatch as dispatch
        import warp as wp

        counter = self

        class Mode(dispatch.TorchDispatchMode):
            def __torch_dispatch__(self, func, types, args=(), kwargs=None):
                if func.__name__.split(".")[0] not in NO_KERNEL_OPS:
                    label = counter.timer.current
                    counter.torch_ops[label] = counter.torch_ops.get(label, 0) + 1
                return func(*args, **(kwargs or {}))

        def counted(orig):
            def launch(*args, **kwargs):
                label = counter.timer.current
                counter.warp_launches[label] = counter.warp_launches.get(label, 0) + 1
                return orig(*args, **kwargs)
            return launch

        saved = wp.launch, wp.capture_launch
        wp.launch, wp.capture_launch = counted(wp.launch), counted(wp.capture_launch)
        try:
            with Mode():
                for _ in range(steps):
                    fn()
        finally:
            wp.launch, wp.capture_launch = saved
        for d in (self.torch_ops, self.warp_launches):
            for k in d:
                d[k] /= steps


def instrument(env, timer: PhaseTimer) -> None:
    for label, owner_path, name in PHASES:
        owner = env if not owner_path else getattr(env, owner_path)
        setattr(owner, name, timer.wrap(label, getattr(owner, name)))


def run(n: int, device: str, preset: str, steps: int, warmup: int) -> dict:
    import torch

    from apt_warp.env import AptEnv, EnvConfig
    from apt_warp.tvae.frozen import FrozenDecoders

    sync = device_sync(device)
    # random decoders: the step costs the same whatever their weights
    env = AptEnv(EnvConfig.preset(preset, num_envs=n, device=device), decoders=FrozenDecoders.random_init(seed=0))
    g = torch.Generator(device=env.device).manual_seed(0)
    actions = 0.3 * torch.randn(n, env.num_actions, device=env.device, generator=g)
    plain_s = time_loop(lambda: env.step(actions), sync, steps, warmup) / steps
    timer = PhaseTimer(sync)
    instrument(env, timer)
    timer.enabled = True
    ops = OpCounter(timer)  # an untimed pass first: counting slows the host down
    ops.count(lambda: env.step(actions), steps=5)
    timer.totals = dict.fromkeys(timer.totals, 0.0)
    sync()
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step(actions)
    sync()
    wrapped_s = (time.perf_counter() - t0) / steps
    rows = [{"phase": k, "ms_per_step": 1e3 * v / steps} for k, v in timer.totals.items()]
    rows.append({"phase": REST, "ms_per_step": 1e3 * wrapped_s - sum(r["ms_per_step"] for r in rows)})
    for r in rows:
        r["share"] = r["ms_per_step"] / (1e3 * wrapped_s)
        r["torch_ops_per_step"] = ops.torch_ops.get(r["phase"], 0.0)
        r["warp_launches_per_step"] = ops.warp_launches.get(r["phase"], 0.0)
    return {"worlds": n, "preset": preset, "timed_steps": steps, "plain_step_ms": 1e3 * plain_s,
            "synchronised_step_ms": 1e3 * wrapped_s, "phases": rows,
            "torch_ops_per_step": sum(r["torch_ops_per_step"] for r in rows),
            "warp_launches_per_step": sum(r["warp_launches_per_step"] for r in rows)}


COLUMNS = [("phase", "phase", "s"), ("ms_per_step", "ms/step", ".3f"), ("share", "share", ".1%"),
           ("torch_ops_per_step", "torch ops", ".0f"), ("warp_launches_per_step", "warp launches", ".0f")]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cpu")
    p.add_argument("--worlds", type=int, default=None, help="default 4096 on GPU, 16 on CPU")
    p.add_argument("--preset", default=None, help="env preset (default: paper on GPU, obstacles on CPU)")
    p.add_argument("--steps", type=int, default=None, help="timed steps (default 100 on GPU, 30 on CPU)")
    p.add_argument("--warmup", type=int, default=10)
    p.add_argument("--out", default=None)
    args = p.parse_args()
    gpu = init_bench(args.device)
    n = args.worlds or (4096 if gpu else 16)
    if n <= 0:
        p.error(f"--worlds must be positive, got {n}")
    res = run(n, args.device, args.preset or ("paper" if gpu else "obstacles"), args.steps or (100 if gpu else 30),
              args.warmup)
    name = device_name(args.device)
    res["device"] = name
    out = Path(args.out) if args.out else RESULTS_DIR / f"env_breakdown_{card_tag(args.device)}.json"
    write_json(out, res)
    print(f"device: {name}; {n} worlds, {res['preset']} course, {res['timed_steps']} steps, random actions")
    print_table(res["phases"], COLUMNS)
    print(f"step: {res['plain_step_ms']:.3f} ms plain, {res['synchronised_step_ms']:.3f} ms with a sync around "
          f"each phase; {res['torch_ops_per_step']:.0f} torch ops and {res['warp_launches_per_step']:.0f} Warp launches "
          f"or graph replays per step; wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
