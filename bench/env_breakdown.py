#!/usr/bin/env python3
"""Where one ``AptEnv.step`` spends its time: wall time per phase, with random actions.

    python bench/env_breakdown.py --device cuda --worlds 4096     # paper course
    python bench/env_breakdown.py --device cpu --worlds 16        # obstacles course

Each phase of the step (decoders, the captured physics+sensor graph, terminations, rewards,
logging, resets, observations, ...) is wrapped so that the device is synchronised before and
after it, and its wall time is summed; "rest of step" is what no wrapper covers (action split,
gait bookkeeping, torch glue). The synchronisation removes the overlap between host and device
that the plain step enjoys, so the sum exceeds the unwrapped step time, which is also reported:
the table says where the time goes, `bench/env_throughput.py` how fast the step is.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.common import (RESULTS_DIR, card_tag, device_name, device_sync, init_bench, print_table, time_loop,  # noqa: E402
                          write_json)

# (label, owner attribute path, method name): the phases of AptEnv.step, in call order
PHASES = (
    ("decoders (tau_dec)", "", "decoders"),
    ("physics + sensors graph", "sim", "step"),
    ("sensor readout", "", "_read_sensors"),
    ("histories", "", "_advance_histories"),
    ("terminations", "", "_terminations"),
    ("rewards", "", "_rewards"),
    ("logging", "", "_log"),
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

    def wrap(self, label: str, fn):
        self.totals[label] = 0.0

        def timed(*args, **kwargs):
            if not self.enabled or self.depth:
                return fn(*args, **kwargs)
            self.sync()
            t0 = time.perf_counter()
            self.depth += 1
            try:
                out = fn(*args, **kwargs)
            finally:
                self.depth -= 1
            self.sync()
            self.totals[label] += time.perf_counter() - t0
            return out

        return timed


def instrument(env, timer: PhaseTimer) -> None:
    for label, owner_path, name in PHASES:
        owner = env if not owner_path else getattr(env, owner_path)
        setattr(owner, name, timer.wrap(label, getattr(owner, name)))


def run(n: int, device: str, preset: str, steps: int, warmup: int) -> dict:
    import torch

    from apt_warp.env import AptEnv, EnvConfig

    sync = device_sync(device)
    env = AptEnv(EnvConfig.preset(preset, num_envs=n, device=device))
    g = torch.Generator(device=env.device).manual_seed(0)
    actions = 0.3 * torch.randn(n, env.num_actions, device=env.device, generator=g)
    plain_s = time_loop(lambda: env.step(actions), sync, steps, warmup) / steps
    timer = PhaseTimer(sync)
    instrument(env, timer)
    timer.enabled = True
    sync()
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step(actions)
    sync()
    wrapped_s = (time.perf_counter() - t0) / steps
    rows = [{"phase": k, "ms_per_step": 1e3 * v / steps} for k, v in timer.totals.items()]
    rows.append({"phase": "rest of step", "ms_per_step": 1e3 * wrapped_s - sum(r["ms_per_step"] for r in rows)})
    for r in rows:
        r["share"] = r["ms_per_step"] / (1e3 * wrapped_s)
    return {"worlds": n, "preset": preset, "timed_steps": steps, "plain_step_ms": 1e3 * plain_s,
            "synchronised_step_ms": 1e3 * wrapped_s, "phases": rows}


COLUMNS = [("phase", "phase", "s"), ("ms_per_step", "ms/step", ".3f"), ("share", "share", ".1%")]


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
          f"each phase; wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
