"""The ``train.py`` argument parser (``--task NAME`` plus the common flags every stage understands) and
running a task from a command line. Here, not in :mod:`apt_warp.cli`, so that a task that runs another
task (``--task all``, ``--task sim2sim``'s export) does not import the CLI that imports it."""

from __future__ import annotations

import argparse
import re
import sys

from apt_warp.tasks.registry import Task, all_tasks, get_task
from apt_warp.usage import UsageError

_DEVICE_RE = re.compile(r"^(cpu|cuda(:\d+)?)$")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def _device(text: str) -> str:
    if not _DEVICE_RE.match(text):
        raise argparse.ArgumentTypeError(f"--device must be 'cpu', 'cuda' or 'cuda:N', got {text!r}")
    return text


def add_common_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("common")
    g.add_argument("--device", type=_device, default="cpu", help="cpu | cuda | cuda:N (default: cpu)")
    g.add_argument("--num-envs", type=_positive_int, default=None, help="number of parallel worlds")
    g.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    g.add_argument("--out", default=None, help="output file or directory (task specific default)")
    g.add_argument("--max-iterations", type=_positive_int, default=None, help="training iterations / steps")
    g.add_argument("--resume", default=None, help="checkpoint to resume from")
    g.add_argument("--preset", default="default", help="named configuration, e.g. 'default' or 'paper'")
    g.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                   help="change one config field, after the preset and the flags; repeatable, e.g. "
                        "--set env.rewards.weights.lin_vel_tracking=2.0 --set env.terminations.max_roll_rad=0.9 "
                        "(the sections a task takes are in its help; README.md, 'Changing a setting')")


def build_parser(task: Task | None = None) -> argparse.ArgumentParser:
    tasks = all_tasks()
    epilog = "tasks:\n" + "\n".join(f"  {t.name:16s} {t.help}" for t in tasks.values())
    parser = argparse.ArgumentParser(
        prog="train.py",
        description="APT-Warp pipeline: one task per stage.",
        epilog=epilog,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--task", required=True, help="stage to run (see the list below)")
    add_common_arguments(parser)
    if task is not None and task.add_arguments is not None:
        task.add_arguments(parser.add_argument_group(f"task {task.name}"))
    return parser


def parse_args(argv: list[str] | None = None) -> tuple[Task, argparse.Namespace]:
    argv = list(sys.argv[1:] if argv is None else argv)
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--task")
    known, _ = pre.parse_known_args(argv)
    if known.task is None:
        build_parser().parse_args(argv)  # prints usage and the task list, exits 2
        raise UsageError("--task is required")
    try:
        task = get_task(known.task)
    except KeyError as e:
        raise UsageError(e.args[0]) from None
    args = build_parser(task).parse_args(argv)
    if args.preset not in task.presets:
        raise UsageError(f"--preset {args.preset!r} is not known to task {task.name!r}; choose from {task.presets}")
    check_sets(task, args.set)
    return task, args


def check_sets(task: Task, sets: list[str]) -> None:
    """Every ``--set`` reads SECTION.FIELD=VALUE with a section the task takes (its fields are checked
    where the task builds its configs)."""
    from apt_warp.config_set import SetError, close_match, parse_assignment

    for text in sets:
        try:
            section, _, _ = parse_assignment(text)
        except SetError as e:
            raise UsageError(str(e)) from None
        if section not in task.settable:
            takes = f"it takes {', '.join(task.settable)}" if task.settable else "it takes no --set"
            raise UsageError(f"--set {text}: task {task.name!r} has no config section {section!r}"
                             f"{close_match(section, task.settable)}; {takes}")


def run_argv(argv: list[str]) -> int:
    """Parse ``argv`` as ``train.py`` would and run its task in this process (bad input: UsageError)."""
    task, args = parse_args(argv)
    return int(task.run(args) or 0)
