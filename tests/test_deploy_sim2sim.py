"""The shipped teacher through the deploy kit in plain MuJoCo: at 1 m/s every robot stays up and
moves at least 0.7 m/s (the Newton eval of the same policy: 0.92 m/s, docs/deploy.md); the task writes
its JSON and PNG, on the plane and on a terrain lane beside the Newton eval."""

import numpy as np
import pytest

from apt_warp.cli import main

TEACHER = "pretrained/teacher_gpu/teacher_policy.pt"


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    import torch

    torch.set_num_threads(1)
    out = tmp_path_factory.mktemp("export")
    assert main(["--task", "export", "--what", "onnx", "--checkpoint", TEACHER, "--out", str(out)]) == 0
    return out / "policy.onnx"


def test_shipped_teacher_walks_at_one_metre_per_second_in_mujoco(graph):
    from apt_warp.sim2sim.rollout import Sim2SimCase, run_sim2sim

    agents = run_sim2sim(graph, Sim2SimCase(vx_m_s=1.0), num_robots=3, num_steps=300, seed=1)
    assert np.all(agents["survived"] == 1.0)
    speed = agents["distance_m"] / agents["time_survived_s"]
    assert np.all(speed >= 0.7), speed


def test_sim2sim_task_with_latency_noise_and_torque_delay_writes_json_and_png(graph, tmp_path):
    import json

    assert main(["--task", "sim2sim", "--onnx", str(graph), "--no-newton", "--duration", "0.5", "--num-envs", "1",
                 "--latency-steps", "1", "--noise", "1", "--torque-delay-ticks", "1", "--out", str(tmp_path)]) == 0
    result = json.loads((tmp_path / "sim2sim.json").read_text())
    assert [r["simulator"] for r in result["runs"]] == ["mujoco"] and result["latency_steps"] == 1
    assert (tmp_path / "sim2sim.png").stat().st_size > 0


def test_sim2sim_task_on_a_terrain_lane_reports_both_simulators(tmp_path):
    import json

    assert main(["--task", "sim2sim", "--checkpoint", TEACHER, "--terrain", "stairs", "--levels", "2",
                 "--duration", "0.5", "--num-envs", "1", "--out", str(tmp_path)]) == 0
    result = json.loads((tmp_path / "sim2sim.json").read_text())
    rows = {r["simulator"]: r for r in result["runs"]}
    assert set(rows) == {"mujoco", "newton"}
    for r in rows.values():
        assert (r["terrain"], r["terrain_type"], r["level"]) == ("stairs level 2", "stairs", 2)
        assert r["success_rate"] is not None and np.isfinite(r["mean_speed_m_s"])


def test_mujoco_run_as_usd_follows_the_robots(graph, tmp_path):
    """The stage has a frame per policy step plus the spawn, and each base's path in it ends as far from
    its start as the run measured."""
    from pxr import Usd, UsdGeom

    from apt_warp.sim2sim.rollout import Sim2SimCase, run_sim2sim

    path = tmp_path / "run.usda"
    agents = run_sim2sim(graph, Sim2SimCase(vx_m_s=1.0), num_robots=2, num_steps=30, usd_path=path)
    stage = Usd.Stage.Open(str(path))
    assert stage.GetEndTimeCode() == 30
    for i in range(2):
        base = UsdGeom.Xformable(stage.GetPrimAtPath(f"/World/robots/env_{i:03d}/base"))
        p0, p1 = (base.ComputeLocalToWorldTransform(k).ExtractTranslation() for k in (0, 30))
        assert abs(np.hypot(p1[0] - p0[0], p1[1] - p0[1]) - agents["displacement_m"][i]) < 1e-4
    assert agents["displacement_m"].min() > 0.1
