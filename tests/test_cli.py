"""train.py's command line: clear errors for bad input, a registry that lists the tasks."""

import pytest

from apt_warp.cli import main
from apt_warp.tasks import all_tasks


def test_registry_has_the_foundation_task():
    assert "sim-check" in all_tasks()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--task", "no-such-task"], "valid tasks: "),
        (["--task", "sim-check", "--device", "gpu"], "--device must be 'cpu', 'cuda' or 'cuda:N'"),
        (["--task", "sim-check", "--num-envs", "0"], "expected a positive integer"),
        (["--task", "sim-check", "--num-envs", "-3"], "expected a positive integer"),
        (["--task", "sim-check", "--preset", "nonsense"], "is not known to task"),
    ],
)
def test_bad_input_gives_a_clear_error(argv, message, capsys):
    try:
        rc = main(argv)
    except SystemExit as e:  # argparse exits itself for malformed flags
        rc = e.code
    assert rc == 2
    assert message in capsys.readouterr().err


def test_unknown_task_lists_valid_ones(capsys):
    assert main(["--task", "nope"]) == 2
    err = capsys.readouterr().err
    assert "sim-check" in err


def test_cuda_without_a_gpu_is_refused(capsys):
    import warp as wp

    from apt_warp.warp_init import init_warp

    init_warp()
    if wp.get_cuda_device_count() > 0:
        pytest.skip("a CUDA device is present")
    assert main(["--task", "sim-check", "--device", "cuda"]) == 2
    assert "no such CUDA device" in capsys.readouterr().err


def test_sim_check_runs_and_reports(tmp_path, capsys):
    out = tmp_path / "report.json"
    assert main(["--task", "sim-check", "--num-envs", "4", "--duration", "0.5", "--out", str(out)]) == 0
    import json

    report = json.loads(out.read_text())
    assert report["num_worlds"] == 4 and report["worlds_non_finite"] == 0
    assert "policy steps/s" in capsys.readouterr().out


def test_cuda_check_needs_no_warp(monkeypatch):
    """The torch-only stages (dataset, tvae) run on machines without Warp: the device check asks torch."""
    import sys

    import torch

    from apt_warp.cli import check_device
    from apt_warp.usage import UsageError

    monkeypatch.setitem(sys.modules, "warp", None)  # import warp -> ImportError
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    check_device("cuda")  # cuda:0 exists
    with pytest.raises(UsageError, match=r"--device cuda:1: no such CUDA device \(available: cuda:0\)"):
        check_device("cuda:1")
