"""Task registry: every pipeline stage registers itself under a name used by ``train.py --task``.

A task is a function ``run(args) -> int | None`` plus an optional ``add_arguments(parser)`` for
its own flags. Task modules live in :mod:`apt_warp.tasks` and are discovered automatically; they
must import heavy dependencies (warp, newton, torch) inside ``run`` so that ``--help`` stays fast.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass, field

TaskFn = Callable[[argparse.Namespace], "int | None"]
AddArgsFn = Callable[[argparse.ArgumentParser], None]


@dataclass(frozen=True)
class Task:
    name: str
    help: str
    run: TaskFn
    add_arguments: AddArgsFn | None = None
    presets: tuple[str, ...] = ("default",)
    order: int = 100
    """Position in ``--task all`` (lower first); tasks with order >= 100 are not part of ``all``."""
    settable: tuple[str, ...] = ()
    """The config sections ``--set SECTION.FIELD=VALUE`` may change (apt_warp/config_set.py), e.g. ("env",)."""
    extra: dict = field(default_factory=dict)


_TASKS: dict[str, Task] = {}


def register_task(
    name: str,
    help: str,
    *,
    add_arguments: AddArgsFn | None = None,
    presets: tuple[str, ...] = ("default",),
    order: int = 100,
    settable: tuple[str, ...] = (),
) -> Callable[[TaskFn], TaskFn]:
    """Decorator: register ``fn`` as the task ``name``."""

    def deco(fn: TaskFn) -> TaskFn:
        if name in _TASKS and _TASKS[name].run is not fn:
            raise ValueError(f"task {name!r} is registered twice")
        _TASKS[name] = Task(name, help, fn, add_arguments, tuple(presets), order, tuple(settable))
        return fn

    return deco


def all_tasks() -> dict[str, Task]:
    _discover()
    return dict(sorted(_TASKS.items()))


def get_task(name: str) -> Task:
    tasks = all_tasks()
    if name not in tasks:
        valid = ", ".join(tasks)
        raise KeyError(f"unknown task {name!r}; valid tasks: {valid}")
    return tasks[name]


_DISCOVERED = False


def _discover() -> None:
    global _DISCOVERED
    if _DISCOVERED:
        return
    import importlib
    import pkgutil

    import apt_warp.tasks as pkg

    for info in pkgutil.iter_modules(pkg.__path__):
        if info.name != "registry" and not info.name.startswith("_"):
            importlib.import_module(f"{pkg.__name__}.{info.name}")
    _DISCOVERED = True
