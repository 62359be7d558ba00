"""CUDA-graph replay of the torch parts of the env step (``EnvConfig.cuda_graphs``).

On a GPU the step is bound by host time: each torch op and Warp launch costs a few microseconds of
Python and driver work whatever the world count, and a step has hundreds. A segment of the step
that reads and writes only persistent tensors, never synchronises with the host and launches its
Warp kernels on the current stream (torch runs on Warp's stream, see ``QuadrupedSim``) can be
captured once and then replayed with one launch.

Rules for a segment function:
- no host synchronisation (``.item()``, ``bool(tensor)``, ``nonzero``) and no RNG;
- inputs come from persistent tensors (copy a fresh input into a persistent buffer first);
- tensors it creates and the caller keeps must be stored on an object by the function (the
  captured ones are then rewritten at every replay);
- Python-side values (config numbers, Warp struct arguments) are frozen at capture: call
  :meth:`StepGraphs.reset` after changing them.
The sim's own Warp graph stays outside: a graph cannot be launched into a capture.
"""

from __future__ import annotations

import warnings
from typing import Callable

import torch


class StepGraphs:
    """Named segments, each run eagerly for its first ``warmup_calls`` calls (lazy initialisation,
    cuBLAS workspaces), captured at the next call and replayed from then on. Every call runs the
    segment exactly once, so the step's semantics do not depend on when capture happens.
    Off (plain calls) unless enabled on a CUDA device."""

    def __init__(self, enabled: bool, device: torch.device, warmup_calls: int = 2):
        self._available = torch.device(device).type == "cuda"
        self.enabled = enabled
        self.warmup_calls = int(warmup_calls)
        self._calls: dict[str, int] = {}
        self._graphs: dict[str, torch.cuda.CUDAGraph] = {}
        self._pool = None
        self.failure: str | None = None  # why capture failed, if it did (graphs are then off)

    @property
    def enabled(self) -> bool:
        return self._enabled

    @enabled.setter
    def enabled(self, on: bool) -> None:
        """Switch replay on or off (captured graphs are kept); stays off on a non-CUDA device."""
        self._enabled = bool(on) and self._available

    @property
    def captured(self) -> list[str]:
        return list(self._graphs)

    def run(self, name: str, fn: Callable[[], None]) -> None:
        if not self.enabled:
            fn()
            return
        graph = self._graphs.get(name)
        if graph is not None:
            self._replay(graph)
            return
        calls = self._calls.get(name, 0) + 1
        self._calls[name] = calls
        if calls <= self.warmup_calls:
            fn()
            return
        try:
            graph = self._capture(fn)
        except RuntimeError as exc:  # what CUDA, torch and Warp raise when a capture fails: say so once, go plain
            self.failure = f"segment {name!r}: {type(exc).__name__}: {exc}"
            warnings.warn(f"CUDA-graph capture failed ({self.failure}); running without graphs from now on",
                          RuntimeWarning, stacklevel=2)
            self.reset()
            self.enabled = False
            fn()  # a failed capture ran nothing on the device
            return
        self._graphs[name] = graph
        self._replay(graph)  # capture records without running

    def _capture(self, fn: Callable[[], None]) -> torch.cuda.CUDAGraph:
        """Record ``fn``'s device work (without running it) on the current stream."""
        graph = torch.cuda.CUDAGraph()
        if self._pool is None:  # one pool for all segments: they replay in the order they were captured
            self._pool = torch.cuda.graph_pool_handle()
        stream = torch.cuda.current_stream()  # Warp's stream: the segment's Warp launches go to it too
        with torch.cuda.graph(graph, pool=self._pool, stream=stream, capture_error_mode="thread_local"):
            fn()
        return graph

    @staticmethod
    def _replay(graph) -> None:
        graph.replay()

    def reset(self) -> None:
        """Drop every captured graph (after a change of frozen values); the next calls capture anew."""
        self._graphs.clear()
        self._calls.clear()
        self._pool = None
