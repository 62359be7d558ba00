"""``train.py --task student``: a short run on the shipped GPU teacher, its checkpoint and summary,
an exact resume of the student, and clear errors."""

import json

import torch

from apt_warp.cli import main

torch.set_num_threads(1)
TEACHER = ["--checkpoint", "pretrained/teacher_gpu_bc/teacher_policy.pt", "--decoders", "pretrained/tvae/apt_module.pt"]
SHORT = ["--num-envs", "2", "--gradient-length", "3", "--no-progress"]


def test_runs_writes_a_checkpoint_and_resumes(tmp_path):
    out = tmp_path / "s"
    assert main(["--task", "student", *TEACHER, *SHORT, "--max-iterations", "2", "--out", str(out)]) == 0
    state = torch.load(out / "student.pt", weights_only=False)
    assert state["iteration"] == 2 and len(state["losses"]) == 2 and all(v > 0 for v in state["losses"])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["env_steps_this_run"] == 2 * 3 * 2 and summary["variant"] == "depth_lidar"
    assert any((out / "tb").iterdir())
    more = tmp_path / "t"
    assert main(["--task", "student", *TEACHER, *SHORT, "--max-iterations", "1", "--resume", str(out / "student.pt"),
                 "--out", str(more)]) == 0
    resumed = torch.load(more / "student.pt", weights_only=False)
    assert resumed["iteration"] == 3 and resumed["losses"][:2] == state["losses"]


def test_bad_input_is_a_usage_error(tmp_path, capsys):
    assert main(["--task", "student", *TEACHER, *SHORT, "--gradient-length", "0", "--out", str(tmp_path)]) == 2
    assert "gradient_length" in capsys.readouterr().err
    assert main(["--task", "student", "--checkpoint", str(tmp_path / "none.pt"), "--stub-decoders", *SHORT,
                 "--out", str(tmp_path)]) == 2
    out = tmp_path / "lidar"
    assert main(["--task", "student", *TEACHER, *SHORT, "--variant", "lidar", "--max-iterations", "1",
                 "--out", str(out)]) == 0
    assert main(["--task", "student", *TEACHER, *SHORT, "--resume", str(out / "student.pt"), "--max-iterations", "1",
                 "--out", str(tmp_path / "x")]) == 2  # a LiDAR-only student cannot continue as depth + LiDAR
    assert "--resume" in capsys.readouterr().err


def test_time_budget_stops_after_the_window_that_passes_it(tmp_path):
    out = tmp_path / "b"
    assert main(["--task", "student", *TEACHER, *SHORT, "--max-iterations", "50", "--time-budget-min", "1e-6",
                 "--out", str(out)]) == 0
    assert torch.load(out / "student.pt", weights_only=False)["iteration"] == 1


def test_runs_after_the_teacher_in_task_all():
    from apt_warp.tasks.all import stages

    names = [t.name for t in stages()]
    assert names.index("teacher") < names.index("student") < names.index("export")
