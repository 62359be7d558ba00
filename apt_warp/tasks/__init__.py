"""Pipeline stages, one module each; see :mod:`apt_warp.tasks.registry`."""

from apt_warp.tasks.registry import Task, all_tasks, get_task, register_task

__all__ = ["Task", "all_tasks", "get_task", "register_task"]
