"""The stance aux action: with it and no feed-forward the paper's PD gains hold the robot at its
nominal height (reference: the closed-form static torque, and plain MuJoCo's sag without it)."""

import numpy as np
import pytest
import torch

from apt_warp.sim import QuadrupedSim, SimConfig
from apt_warp.sim.stance import stance_aux_action, static_stance_torque
from robots import load_robot_spec

N = 4


@pytest.fixture(scope="module")
def spec():
    return load_robot_spec()


def test_stance_aux_is_the_static_torque_through_the_pd_law(spec):
    cfg = SimConfig()
    aux = stance_aux_action(spec, cfg.kp_Nm_per_rad, cfg.a_scale_rad)
    # at the default pose and at rest the PD law gives kp * a_scale * aux
    np.testing.assert_allclose(cfg.kp_Nm_per_rad * cfg.a_scale_rad * aux, static_stance_torque(spec), rtol=1e-12)
    assert np.abs(aux).max() < 1.0, "within one initial std of the policy's aux action"


def test_robot_stands_on_the_stance_aux_alone(spec):
    sim = QuadrupedSim(SimConfig(num_worlds=N, device="cpu"))
    sim.reset_all()
    sim.tau_dec.zero_()
    sim.a_aux[:] = torch.as_tensor(stance_aux_action(spec, sim.cfg.kp_Nm_per_rad, sim.cfg.a_scale_rad),
                                   dtype=torch.float32)
    for _ in range(200):  # 2 s
        sim.step()
    h = sim.base_pos_w[:, 2]
    assert torch.isfinite(sim.joint_q).all()
    assert torch.all((h - spec.nominal_base_height_m).abs() < 0.02), h
    assert torch.all(sim.base_lin_vel_b.norm(dim=1) < 0.05), "at rest"
    sim.reset_all()  # and without it the same robot sags (tests/test_sim.py checks this against MuJoCo)
    sim.a_aux.zero_()
    for _ in range(50):
        sim.step()
    assert torch.all(sim.base_pos_w[:, 2] < spec.nominal_base_height_m - 0.01)
