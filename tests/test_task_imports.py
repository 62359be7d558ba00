"""No task module imports the CLI (``apt_warp.cli`` imports the tasks; a task that runs another task goes
through ``apt_warp.tasks.command``), checked on the source with ``ast`` rather than by importing."""

import ast
from pathlib import Path

import pytest

from apt_warp.tasks.command import run_argv
from apt_warp.usage import UsageError

TASKS = Path(__file__).resolve().parents[1] / "apt_warp" / "tasks"


def _imported_modules(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def test_no_task_imports_the_cli():
    modules = sorted(TASKS.glob("*.py"))
    assert len(modules) > 10  # the glob found the task modules
    offenders = {p.name: m for p in modules for m in _imported_modules(p)
                 if m == "apt_warp.cli" or m.startswith("apt_warp.cli.")}
    assert not offenders, f"task modules importing apt_warp.cli: {offenders}"


def test_run_argv_reports_bad_input():
    with pytest.raises(UsageError, match="unknown task"):
        run_argv(["--task", "no-such-task"])
    with pytest.raises(UsageError, match="--preset"):
        run_argv(["--task", "eval", "--preset", "no-such-preset"])
