"""The name of a compute device, as benchmarks and training summaries record it."""

from __future__ import annotations

import os
import platform


def device_name(device: str) -> str:
    """Human name of the device, e.g. 'NVIDIA H100 80GB HBM3' or 'CPU, 2 cores (x86_64)'."""
    if str(device).startswith("cuda"):
        import torch

        return torch.cuda.get_device_name(torch.device(device))
    return f"CPU, {os.cpu_count()} cores ({platform.machine()})"


def gpu_memory_mib(device: str) -> dict[str, float] | None:
    """Peak GPU memory of this process so far, in MiB: torch's allocator (allocated and reserved) and
    Warp's memory pool (Warp allocates its arrays apart from torch); None on the CPU."""
    if not str(device).startswith("cuda"):
        return None
    import torch

    mib = 1024.0 ** 2
    dev = torch.device(device)
    out = {"torch_max_allocated_mib": torch.cuda.max_memory_allocated(dev) / mib,
           "torch_max_reserved_mib": torch.cuda.max_memory_reserved(dev) / mib}
    try:
        import warp as wp

        out["warp_mempool_high_mib"] = wp.get_mempool_used_mem_high(str(dev)) / mib
    except Exception as err:  # Warp absent or without a memory pool on this device: torch's numbers stand
        out["warp_mempool_error"] = repr(err)
    free, total = torch.cuda.mem_get_info(dev)
    out["device_used_now_mib"] = (total - free) / mib
    out["device_total_mib"] = total / mib
    return out
