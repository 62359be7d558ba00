"""File helpers shared by the stages that write checkpoints and artefacts."""

from __future__ import annotations

import os
from pathlib import Path


def save_atomic(payload: dict, path: str | Path) -> Path:
    """``torch.save`` to a temporary name, then rename: an interrupted save never leaves a broken file."""
    import torch

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)
    return path
