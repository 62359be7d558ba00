"""StepGraphs (apt_warp/graphs.py) off a CUDA device: plain calls, exactly one per call."""

import torch

from apt_warp.graphs import StepGraphs


def test_cpu_graphs_stay_off_and_run_each_call_once():
    g = StepGraphs(enabled=True, device=torch.device("cpu"), warmup_calls=1)
    assert not g.enabled
    g.enabled = True  # cannot be switched on without CUDA
    assert not g.enabled
    x = torch.zeros(3)
    for _ in range(5):
        g.run("add", lambda: x.add_(1.0))
    assert torch.equal(x, torch.full((3,), 5.0))
    assert g.captured == []


def test_a_failed_capture_falls_back_to_plain_calls():
    import pytest

    g = StepGraphs(enabled=False, device=torch.device("cpu"), warmup_calls=1)
    g._available = True  # pretend CUDA: on this CPU build the capture itself then fails
    g.enabled = True
    x = torch.zeros(2)
    with pytest.warns(RuntimeWarning, match="capture failed"):
        for _ in range(4):
            g.run("add", lambda: x.add_(1.0))
    assert torch.equal(x, torch.full((2,), 4.0))  # one run per call, also the one whose capture failed
    assert not g.enabled and g.failure is not None and "add" in g.failure and g.captured == []
