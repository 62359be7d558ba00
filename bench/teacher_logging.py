#!/usr/bin/env python3
"""Cost of the teacher's per-iteration logging: rsl-rl's stock ``Logger.log`` against ``AptLogger.log``.

On the GPU about 0.09 s of each 0.62 s teacher iteration fell outside the collection and update timers
(docs/performance.md). rsl-rl's log concatenates every step's value of every ``extras`` key one step at a
time and reads each key's mean back to the host; ``AptLogger`` pools each key once
(:func:`apt_warp.rl.runner.pooled_extras`) and also records the training summary. This bench fills both
loggers with the teacher's shape of extras (``--keys`` 0-dim tensors per step, views of one vector as the
env's ``_log`` returns them, plus one Python float, over ``--steps`` steps) and times ``log()`` with
tensorboard writing and the console print (to a null stream) included. Prints a table, writes JSON.

    python -m bench.teacher_logging --device cpu
    python -m bench.teacher_logging --device cuda
"""

from __future__ import annotations

import argparse
import contextlib
import io
import statistics
import sys
import tempfile
import time
from pathlib import Path

from bench.common import RESULTS_DIR, card_tag, device_name, device_sync, print_table, require_positive, write_json

COLUMNS = [("logger", "logger", "s"), ("keys", "keys", "d"), ("steps", "steps", "d"),
           ("log_ms_median", "log() [ms] median", ".2f"), ("log_ms_min", "min", ".2f")]


def measure(kind: str, device: str, num_envs: int, keys: int, steps: int, repeats: int) -> dict:
    import torch
    from rsl_rl.utils.logger import Logger

    from apt_warp.rl.config import teacher_config
    from apt_warp.rl.runner import AptLogger

    cfg = teacher_config("paper", num_envs=num_envs).train_cfg()
    cls = {"rsl-rl": Logger, "apt": AptLogger}[kind]
    names = [f"Bench/key_{k:02d}" for k in range(keys)]
    times, sync = [], device_sync(device)
    with tempfile.TemporaryDirectory() as tmp:
        logger = cls(log_dir=tmp, cfg=cfg, env_cfg={}, num_envs=num_envs, is_distributed=False, gpu_world_size=1,
                     gpu_global_rank=0, device=device)
        with contextlib.redirect_stdout(io.StringIO()):
            logger.init_logging_writer()
        vec = torch.rand(keys, device=device)
        for it in range(repeats + 1):  # the first call warms the writer up
            for _ in range(steps):
                log = dict(zip(names, (vec + 0.0).unbind()))  # one fresh copy a step, viewed per key
                log["Bench/python_float"] = 0.5
                logger.ep_extras.append(log)
            sync()
            t0 = time.perf_counter()
            with contextlib.redirect_stdout(io.StringIO()):
                logger.log(it=it, start_it=0, total_it=repeats + 1, collect_time=0.3, learn_time=0.2,
                           loss_dict={"surrogate": 0.0}, learning_rate=3e-4,
                           action_std=torch.ones(4, device=device), rnd_weight=None)
            sync()
            if it:
                times.append(time.perf_counter() - t0)
        logger.stop_logging_writer()
        # rsl-rl's stop leaves a tensorboard SummaryWriter open (AptLogger's now closes it): its thread could
        # still write into tmp
        getattr(logger.writer, "close", lambda: None)()
    return {"logger": kind, "keys": keys + 1, "steps": steps, "repeats": repeats,
            "log_ms_median": 1e3 * statistics.median(times), "log_ms_min": 1e3 * min(times)}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cpu")
    p.add_argument("--num-envs", type=int, default=4096, help="sizes the logger's reward buffers only")
    p.add_argument("--keys", type=int, default=70, help="tensor keys per step (the teacher env logs about 70)")
    p.add_argument("--steps", type=int, default=50, help="steps per iteration (table S4: 50)")
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--out", default=None)
    args = p.parse_args()
    require_positive(p, num_envs=args.num_envs, keys=args.keys, steps=args.steps, repeats=args.repeats)

    from apt_warp.warp_init import init_warp

    init_warp()
    rows = [measure(kind, args.device, args.num_envs, args.keys, args.steps, args.repeats) for kind in ("rsl-rl", "apt")]
    print(f"device: {device_name(args.device)}")
    print_table(rows, COLUMNS)
    out = Path(args.out) if args.out else RESULTS_DIR / f"teacher_logging_{card_tag(args.device)}.json"
    write_json(out, {"device": device_name(args.device), "args": {k: v for k, v in vars(args).items() if k != "out"},
                     "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
