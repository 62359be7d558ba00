"""Helpers shared by the benchmark scripts: device naming, table printing, JSON output."""

from __future__ import annotations

import json
import time
from pathlib import Path

from apt_warp.device_info import device_name

RESULTS_DIR = Path(__file__).with_name("results")


def card_tag(device: str) -> str:
    """Short tag for file names: h100, h200, cpu."""
    return "cpu" if device == "cpu" else card_tag_of_name(device_name(device))


def card_tag_of_name(name: str) -> str:
    """The file-name tag of a recorded device name ('NVIDIA H100 80GB HBM3' -> 'h100'; 'gpu' if unknown)."""
    low = name.lower()
    for tag in ("h100", "h200", "a100", "l40", "4090"):
        if tag in low:
            return tag
    return "gpu"


def init_bench(device: str, cpu_threads: int = 1) -> bool:
    """Start Warp; on the CPU fix torch's thread count (timings on a shared machine are noisy
    otherwise). True for a CUDA device."""
    import torch

    from apt_warp.warp_init import init_warp

    init_warp()
    gpu = device.startswith("cuda")
    if not gpu:
        torch.set_num_threads(cpu_threads)
    return gpu


def device_sync(device: str):
    """A callable that waits for the work queued on ``device`` (nothing to wait for on the CPU)."""
    import torch

    return torch.cuda.synchronize if device.startswith("cuda") else (lambda: None)


def time_loop(step, sync, steps: int, warmup: int) -> float:
    """Wall time [s] of ``steps`` calls of ``step`` after ``warmup`` untimed ones, synchronised."""
    for _ in range(warmup):
        step()
    sync()
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
    sync()
    return time.perf_counter() - t0


def solver_iterations(step, solver, steps: int = 8) -> dict:
    """MuJoCo-Warp Newton iterations of the last substep over ``steps`` further (untimed) calls of
    ``step``: the mean over worlds and steps, and the mean over steps of the largest in any world.
    Inside a CUDA graph the solver loop runs until every world has converged (``wp.capture_while``),
    so each substep costs the largest count, not the mean."""
    import numpy as np

    counts = []
    for _ in range(steps):
        step()
        counts.append(solver.mjw_data.solver_niter.numpy().copy())
    c = np.stack(counts)
    return {"solver_iters_mean": float(c.mean()), "solver_iters_max": float(c.max(axis=1).mean())}


def time_stance_sim(sim, steps: int, warmup: int) -> float:
    """Wall time [s] of ``steps`` policy steps of a ``QuadrupedSim`` holding the static-stance torque
    (the bare-simulation reference of the env and perception benches)."""
    import torch
    import warp as wp

    from apt_warp.sim.stance import static_stance_torque

    sim.tau_dec[:] = torch.as_tensor(static_stance_torque(sim.spec), dtype=torch.float32)
    return time_loop(sim.step, lambda: wp.synchronize_device(sim.device), steps, warmup)


def require_positive(parser, **values) -> None:
    """``parser.error`` for the first of ``values`` (flag name with '_' for '-': value) that is not > 0."""
    for name, value in values.items():
        if not value > 0:
            parser.error(f"--{name.replace('_', '-')} must be > 0, got {value}")


def print_table(rows: list[dict], columns: list[tuple[str, str, str]], flush: bool = False) -> None:
    """columns: (key, header, format)."""
    headers = [h for _, h, _ in columns]
    cells = [[format(r[k], f) if r.get(k) is not None else "-" for k, _, f in columns] for r in rows]
    widths = [max(len(h), *(len(c[i]) for c in cells)) for i, h in enumerate(headers)]
    print(" | ".join(h.rjust(w) for h, w in zip(headers, widths)))
    print("-+-".join("-" * w for w in widths))
    for c in cells:
        print(" | ".join(v.rjust(w) for v, w in zip(c, widths)), flush=flush)


def write_json(path: Path, payload: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"date": time.strftime("%Y-%m-%d"), **payload}
    path.write_text(json.dumps(payload, indent=2))
    print(f"wrote {path}")
