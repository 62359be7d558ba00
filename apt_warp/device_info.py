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
