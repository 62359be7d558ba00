"""StepGraphs (apt_warp/env/graphs.py) off a CUDA device: plain calls, exactly one per call."""

import torch

from apt_warp.env.graphs import StepGraphs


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
