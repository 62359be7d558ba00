"""Fixtures shared by several test modules."""

import pytest

from apt_warp.cli import main


@pytest.fixture(scope="session")
def checkpoint(tmp_path_factory):
    """model_0.pt of the teacher task's CPU default (real env, 2 envs, random decoders, seed 0), 1 iteration;
    a module that needs another checkpoint defines its own ``checkpoint`` fixture."""
    out = tmp_path_factory.mktemp("teacher")
    assert main(["--task", "teacher", "--stub-decoders", "--num-envs", "2", "--max-iterations", "1",
                 "--seed", "0", "--out", str(out)]) == 0
    return out / "model_0.pt"
