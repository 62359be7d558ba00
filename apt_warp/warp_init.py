"""One place that initialises Warp for the project: quiet module-load logs unless asked otherwise."""

from __future__ import annotations

import os


def init_warp(verbose: bool | None = None) -> None:
    """``wp.init()`` with Warp's per-module load messages hidden (``APT_WARP_VERBOSE=1`` shows them)."""
    import warp as wp

    if verbose is None:
        verbose = os.environ.get("APT_WARP_VERBOSE", "0") not in ("", "0")
    wp.config.log_level = wp.LOG_INFO if verbose else wp.LOG_WARNING
    wp.config.quiet = not verbose
    wp.init()
