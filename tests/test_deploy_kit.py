"""The deploy kit on its own: it imports without torch, Warp or Newton; the Controller reads its
constants from the graph's metadata, holds the gait on the 2 Hz grid, clamps the aux action as the
env does, applies the torque law to the held decoder torque, and carries and resets the student's GRU state."""

import subprocess
import sys

import numpy as np
import pytest

from apt_warp.deploy import Controller, Readings, pd_torque
from apt_warp.layouts import ACTION
from robots import load_robot_spec

BLOCKED = ("torch", "warp", "newton", "mujoco")


def test_kit_imports_with_numpy_and_onnxruntime_only():
    code = ("import sys\n"
            f"for m in {BLOCKED!r}: sys.modules[m] = None  # an import of any of them now fails\n"
            "import apt_warp.deploy, apt_warp.deploy.sensors\n"
            "print(sorted(m for m, v in sys.modules.items() if v is not None and m.split('.')[0] in ('torch', 'warp', 'newton', 'mujoco', 'tensordict')))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def _readings(n, rng, lidar=True):
    spec = load_robot_spec()
    return Readings(joint_pos_rad=spec.q_default_rad + rng.uniform(-0.1, 0.1, (n, 12)),
                    joint_vel_rad_s=rng.uniform(-1, 1, (n, 12)), joint_torque_Nm=rng.uniform(-5, 5, (n, 12)),
                    base_quat_wxyz=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)), base_ang_vel_b_rad_s=np.zeros((n, 3)),
                    command=np.tile([1.0, 0.0, 0.0], (n, 1)), terrain_z_m=np.zeros((n, 210)), base_z_m=np.full(n, 0.49),
                    lidar_ranges_m=np.full((n, 361), 1.0) if lidar else None)


@pytest.fixture(scope="module")
def teacher_graph(tmp_path_factory):
    import torch

    from apt_warp.export.onnx_policy import export_policy_onnx, make_deployable, policy_metadata
    from apt_warp.export.policy_io import stub_actor
    from apt_warp.tvae.frozen import FrozenDecoders

    torch.set_num_threads(1)
    path = tmp_path_factory.mktemp("graph") / "policy.onnx"
    return export_policy_onnx(make_deployable(stub_actor(2), FrozenDecoders.random_init(seed=2)), path,
                              policy_metadata("test"))


def test_controller_holds_the_gait_and_applies_the_torque_law_to_the_held_decoder(teacher_graph):
    rng, n = np.random.default_rng(0), 2
    ctl = Controller(teacher_graph, num_robots=n)
    spec = load_robot_spec()
    assert np.allclose(ctl.spec.q_default_rad, spec.q_default_rad) and ctl.spec.decimation == 4
    ctl.reset()
    held, seen = [], []
    for k in range(52):
        r = _readings(n, rng, lidar=(k % 3 == 0))
        ctl.act(r)
        out = ctl.last_outputs
        a_gait = out["a_gait"][:, 0]
        seen.append(a_gait >= 0.5)
        held.append(ctl.psi.copy())
        aux = np.clip(out["action_mean"][:, ACTION["aux"]], -10, 10)
        tau_dec = out["tau_dec_per_gait"][np.arange(n), ctl.psi.astype(int)]
        q, qd = r.joint_pos_rad, rng.uniform(-35, 35, (n, 12))
        assert np.allclose(ctl.torque(q, qd), pd_torque(tau_dec, aux, q, qd, ctl.spec), atol=1e-5)
    held, seen = np.array(held), np.array(seen)
    assert np.array_equal(held[:50], np.repeat(seen[:1], 50, axis=0))  # chosen at step 0, held 0.5 s
    assert np.array_equal(held[50:], np.repeat(seen[50:51], 2, axis=0))


def test_controller_clamps_the_aux_action_as_the_env(teacher_graph):
    ctl = Controller(teacher_graph, num_robots=1)
    ctl.reset()
    ctl.act(_readings(1, np.random.default_rng(1)))
    big = ctl.last_outputs["action_mean"].copy()
    big[:, ACTION["aux"]] = 25.0
    assert np.all(ctl.builder.record_action(big)[:, ACTION["aux"]] == 10.0)


def test_a_robot_without_a_scan_at_its_episode_start_is_refused(teacher_graph):
    ctl = Controller(teacher_graph, num_robots=1)
    ctl.reset()
    with pytest.raises(ValueError, match="LiDAR scan"):
        ctl.act(_readings(1, np.random.default_rng(1), lidar=False))


def test_student_controller_carries_the_gru_state_and_zeroes_it_at_a_reset(tmp_path):
    import torch

    from apt_warp.export.onnx_policy import export_policy_onnx, make_deployable_student, student_metadata
    from apt_warp.export.policy_io import stub_actor
    from apt_warp.rl.student import StudentEncoder, StudentEncoderConfig
    from apt_warp.tvae.frozen import FrozenDecoders
    from kernels.sensor_layout import DepthCameraConfig

    torch.manual_seed(0)
    cfg = StudentEncoderConfig(use_depth=False, gru_hidden_dim=16)
    student = StudentEncoder(cfg).eval()
    path = export_policy_onnx(make_deployable_student(stub_actor(2), student.as_onnx(), FrozenDecoders.random_init(seed=2)),
                              tmp_path / "student_policy.onnx", student_metadata(cfg, DepthCameraConfig(), "test"))
    ctl = Controller(path, num_robots=2)
    ctl.reset()
    rng = np.random.default_rng(3)
    r = _readings(2, rng)
    ctl.act(r)
    h1 = ctl.h.copy()
    assert ctl.h.shape == (1, 2, 16) and np.abs(h1).max() > 0
    ctl.act(_readings(2, rng))
    assert not np.allclose(ctl.h, h1)  # carried: the graph's h_next of the last call
    ctl.reset(np.array([True, False]))
    assert np.all(ctl.h[:, 0] == 0) and np.abs(ctl.h[:, 1]).max() > 0
