"""Errors in what a user asked for, and the ``--set SECTION.FIELD=VALUE`` assignments applied to a task's
configs: what the tasks need of the command line, apart from ``apt_warp.cli`` (which imports the
tasks), so that no task imports the CLI."""

from __future__ import annotations

import argparse


class UsageError(ValueError):
    """Bad command-line input; printed without a traceback."""


def set_changes(args: argparse.Namespace, section: str) -> dict[str, str]:
    """The ``--set`` assignments of ``section`` as {dotted field: value text}, in command-line order
    (a later one of the same field wins)."""
    from apt_warp.config_set import parse_assignment

    out = {}
    for text in getattr(args, "set", None) or []:
        sec, path, value = parse_assignment(text)
        if sec == section:
            out[path] = value
    return out


def apply_sets(cfg, args: argparse.Namespace, section: str, extra: dict | None = None, fixed: dict | None = None):
    """``cfg`` with ``extra`` (typed values, e.g. of flags that alias fields) and then the ``--set``
    assignments of ``section``; a bad path or value is a UsageError. ``fixed``: {dotted field: the flag
    that sets it}, fields ``--set`` may not touch."""
    from apt_warp.config_set import SetError, set_fields

    sets = set_changes(args, section)
    for path in sets:
        for name, flag in (fixed or {}).items():
            if path == name or path.startswith(name + "."):
                raise UsageError(f"--set {section}.{path}: {section}.{name} is set by {flag}")
    try:
        return set_fields(cfg, {**(extra or {}), **sets}, f"{section}.")
    except SetError as e:
        raise UsageError(str(e)) from None
