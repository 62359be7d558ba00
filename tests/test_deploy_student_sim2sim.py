"""``--task sim2sim --student``: a one-iteration student's graph in plain MuJoCo (depth and LiDAR rendered
there, the GRU state carried by the controller) beside the Newton eval with the student in the loop.
A student this short does not walk: the test checks that both sides run and report finite numbers."""

import json

import numpy as np

from apt_warp.cli import main


def test_student_graph_runs_in_mujoco_beside_the_newton_eval(tmp_path):
    import torch

    torch.set_num_threads(1)
    student = tmp_path / "student"
    assert main(["--task", "student", "--checkpoint", "pretrained/teacher_gpu_bc/teacher_policy.pt", "--decoders",
                 "pretrained/tvae/apt_module.pt", "--num-envs", "2", "--gradient-length", "3", "--no-progress",
                 "--max-iterations", "1", "--out", str(student)]) == 0
    out = tmp_path / "sim2sim"
    assert main(["--task", "sim2sim", "--student", str(student / "student.pt"), "--num-envs", "1", "--duration", "0.3",
                 "--out", str(out)]) == 0
    result = json.loads((out / "sim2sim.json").read_text())
    assert result["onnx"].endswith("student_policy.onnx")
    rows = {r["simulator"]: r for r in result["runs"]}
    assert set(rows) == {"mujoco", "newton"}
    for r in rows.values():
        assert r["success_rate"] is not None and np.isfinite([r["mean_speed_m_s"], r["cot_mech"]]).all()
