"""``--task all``: every pipeline stage in order, each reusing the previous stage's artefacts."""

from __future__ import annotations

import argparse
import sys

from apt_warp.tasks.registry import all_tasks, register_task

COMMON = ("--device", "--num-envs", "--seed", "--max-iterations", "--preset")


def _common_argv(args: argparse.Namespace) -> list[str]:
    argv = ["--device", args.device, "--seed", str(args.seed), "--preset", args.preset]
    if args.num_envs is not None:
        argv += ["--num-envs", str(args.num_envs)]
    if args.max_iterations is not None:
        argv += ["--max-iterations", str(args.max_iterations)]
    return argv


def stages() -> list:
    return sorted((t for t in all_tasks().values() if t.order < 100 and t.name != "all"), key=lambda t: t.order)


@register_task("all", "every stage in order (dataset, tvae, teacher, ...) on the chosen preset", order=1000,
               presets=("default", "paper"))
def run(args: argparse.Namespace) -> int:
    from apt_warp.cli import build_parser

    for task in stages():
        if args.preset not in task.presets:
            print(f"== skipping {task.name}: it has no preset {args.preset!r}")
            continue
        argv = ["--task", task.name, *_common_argv(args)]
        sub = build_parser(task).parse_args(argv)
        print(f"== {task.name}: python train.py {' '.join(argv)}", flush=True)
        rc = int(task.run(sub) or 0)
        if rc != 0:
            print(f"== {task.name} failed with exit code {rc}; stopping", file=sys.stderr)
            return rc
    return 0
