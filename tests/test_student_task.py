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
    _exports_the_student_graph(more / "student.pt", tmp_path)
    _evaluates_with_the_student_in_the_loop(more / "student.pt", tmp_path)


def _evaluates_with_the_student_in_the_loop(student_pt, tmp_path):
    """``--task eval --student``: the env renders depth, the run records the student, and two runs of one
    case agree (the GRU state does not leak from the first run into the second)."""
    out = tmp_path / "eval"
    assert main(["--task", "eval", "--student", str(student_pt), "--num-envs", "2", "--duration", "0.3",
                 "--speeds", "1", "1", "--tau-dec-scales", "1", "--no-progress", "--out", str(out)]) == 0
    result = json.loads((out / "eval.json").read_text())
    assert result["checkpoint"] == TEACHER[1] and result["student"]["iteration"] == 3
    assert result["extero"].startswith("student")
    a, b = result["runs"]
    assert a["agents"]["distance_m"] == b["agents"]["distance_m"] and a["tracking_score"] == b["tracking_score"]


def _exports_the_student_graph(student_pt, tmp_path):
    """``--task export --student``: the teacher and decoders come from what the student recorded; both
    graphs and both rollouts (teacher, student driving) are written."""
    import numpy as np

    from apt_warp.export.onnx_policy import onnx_session

    from pxr import Usd

    out = tmp_path / "export"
    assert main(["--task", "export", "--what", "all", "--student", str(student_pt), "--num-envs", "2",
                 "--seconds", "0.2", "--usd-format", "usda", "--out", str(out)]) == 0
    summary = json.loads((out / "export_summary.json").read_text())
    assert summary["usd"]["frames"] == summary["usd_student"]["frames"] == 21  # the teacher's and the student's
    stage = Usd.Stage.Open(str(out / "rollout_student.usda"))
    assert stage.GetEndTimeCode() == 20 and stage.GetPrimAtPath("/World/robots/env_001").IsValid()
    assert summary["policy"]["checkpoint"] == TEACHER[1] and summary["student"]["iteration"] == 3
    assert max(summary["student_onnx"]["max_abs_error_vs_torch"].values()) < 1e-3  # [N m], on decoder torques up to ~90 N m
    session = onnx_session(out / "student_policy.onnx")
    feed = {i.name: np.zeros([1 if isinstance(d, str) else d for d in i.shape], np.float32) for i in session.get_inputs()}
    assert set(feed) == {"depth", "lidar", "policy", "h"} and (out / "policy.onnx").is_file()
    assert np.isfinite(session.run(["tau_dec"], feed)[0]).all()


def test_export_refuses_a_bad_student_clearly(tmp_path, capsys):
    bad = tmp_path / "student.pt"
    bad.write_bytes(b"\x00junk" * 50)
    for argv, words in ((["--student", str(tmp_path / "none.pt")], ["none.pt", "--task student"]),
                        (["--student", str(bad), *TEACHER[:2]], ["student.pt", "corrupt"]),
                        (["--student", str(bad), "--stub-policy"], ["--stub-policy"])):
        assert main(["--task", "export", *argv, "--out", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err
        assert all(w in err for w in words), (argv, err)
    torch.save({"iteration": 1}, bad)
    assert main(["--task", "export", "--student", str(bad), *TEACHER[:2], "--out", str(tmp_path / "o")]) == 2
    assert "not a student checkpoint" in capsys.readouterr().err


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
