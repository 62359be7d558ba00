"""Leg kinematics and torques against finite differences and MuJoCo's inverse dynamics."""

from __future__ import annotations

import numpy as np
import pytest

from apt_warp.trajopt.legs import clearance, fk, ik, jacobian, stance_torque, swing_profile, swing_torque

from robots import load_robot_spec

L1, L2 = load_robot_spec().thigh_length_m, load_robot_spec().shank_length_m


@pytest.fixture(scope="module")
def robot():
    from apt_warp.trajopt.build import Robot

    return Robot.load()


def _reachable_points(n=500, seed=0):
    rng = np.random.default_rng(seed)
    q1 = rng.uniform(-1.0, 2.4, n)
    q2 = rng.uniform(-2.6, -0.4, n)
    return q1, q2


def test_fk_of_ik_is_identity_with_knee_backwards():
    q1, q2 = _reachable_points()
    px, pz = fk(q1, q2, L1, L2)
    a1, a2 = ik(px, pz, L1, L2)
    bx, bz = fk(a1, a2, L1, L2)
    np.testing.assert_allclose(np.c_[bx, bz], np.c_[px, pz], atol=1e-12)
    np.testing.assert_allclose(np.c_[a1, a2], np.c_[q1, q2], atol=1e-9)  # unique with q2 < 0
    assert (a2 < 0).all()
    # symmetric knee bend (HFE = -KFE/2) puts the foot straight under the hip
    assert fk(0.55, -1.1, L1, L2) == pytest.approx((0.0, -(L1 + L2) * np.cos(0.55)), abs=1e-12)
    assert np.isnan(ik(np.array([0.0]), np.array([-1.01 * (L1 + L2)]), L1, L2)[1]).all()  # out of reach


def test_jacobian_matches_finite_differences():
    q1, q2 = _reachable_points(50)
    J = jacobian(q1, q2, L1, L2)
    eps = 1e-7
    for k, (d1, d2) in enumerate(((eps, 0.0), (0.0, eps))):
        p = np.stack(fk(q1 + d1, q2 + d2, L1, L2), -1)
        m = np.stack(fk(q1 - d1, q2 - d2, L1, L2), -1)
        np.testing.assert_allclose(J[..., k], (p - m) / (2 * eps), atol=1e-7)


def test_stance_torque_does_virtual_work_of_the_foot_force():
    """tau . dq = F . dp, with F the force the foot applies to the ground (-GRF) and dp from FK."""
    q1, q2 = _reachable_points(200, seed=3)
    rng = np.random.default_rng(4)
    grf = rng.normal(0, 300, (q1.size, 2))
    tau = stance_torque(jacobian(q1, q2, L1, L2), grf)
    dq = rng.normal(0, 1e-6, (q1.size, 2))
    p0 = np.stack(fk(q1, q2, L1, L2), -1)
    dp = np.stack(fk(q1 + dq[:, 0], q2 + dq[:, 1], L1, L2), -1) - p0
    np.testing.assert_allclose((tau * dq).sum(1), (-grf * dp).sum(1), rtol=1e-4, atol=1e-9)
    # standing: the knee motor must extend (tau > 0 on KFE) to push the body up
    assert stance_torque(jacobian(np.array(0.55), np.array(-1.1), L1, L2), np.array([0.0, 110.0]))[1] > 0


@pytest.mark.parametrize("fn,args", [(swing_profile, (30.0,)), (swing_profile, (0.0,)), (clearance, (3,)), (clearance, (2,))])
def test_swing_profiles_derivatives_and_ends(fn, args):
    s = np.linspace(0.0, 1.0, 20001)
    f, fd, fdd = fn(s, *args)
    np.testing.assert_allclose(fd[1:-1], np.gradient(f, s)[1:-1], atol=1e-6)
    np.testing.assert_allclose(fdd[2:-2], np.gradient(fd, s)[2:-2], atol=2e-4)
    assert fd[0] == pytest.approx(0.0, abs=1e-12) and fd[-1] == pytest.approx(0.0, abs=1e-12)
    if fn is swing_profile:
        assert (f[0], f[-1]) == pytest.approx((0.0, 1.0)) and (fd >= -1e-12).all()
    else:
        assert f.max() == pytest.approx(1.0) and (f[0], f[-1]) == pytest.approx((0.0, 0.0))


def test_swing_torque_matches_mujoco_inverse_dynamics(robot):
    """Leg in the air on a pitching, accelerating base: our Newton-Euler vs mj_inverse of the MJCF."""
    import mujoco

    from robots import JOINT_NAMES

    m = mujoco.MjModel.from_xml_path(str(robot_spec_path()))
    m.dof_damping[:] = 0.0  # the dataset leg model has no joint damping
    d = mujoco.MjData(m)
    rng = np.random.default_rng(7)
    leg = robot.leg
    for _ in range(5):
        th, thd, thdd = rng.uniform(-0.3, 0.3), rng.normal(0, 3), rng.normal(0, 40)
        acc = rng.normal(0, 5, 2)  # base (x, z) acceleration [m/s^2]
        q = np.c_[rng.uniform(0.0, 1.2, 4), rng.uniform(-2.0, -0.6, 4)]
        qd = rng.normal(0, 8, (4, 2))
        qdd = rng.normal(0, 300, (4, 2))
        d.qpos[:] = 0.0
        d.qpos[2] = 0.5
        d.qpos[3:7] = [np.cos(th / 2), 0.0, np.sin(th / 2), 0.0]
        d.qvel[:] = 0.0
        d.qvel[4] = thd  # free joint: angular velocity in the body frame (pitch only: same as world)
        d.qacc[:] = 0.0
        d.qacc[0], d.qacc[2], d.qacc[4] = acc[0], acc[1], thdd
        for leg_i in range(4):
            for kind in (1, 2):
                j = m.joint(JOINT_NAMES[3 * leg_i + kind])
                d.qpos[m.jnt_qposadr[j.id]] = q[leg_i, kind - 1]
                d.qvel[m.jnt_dofadr[j.id]] = qd[leg_i, kind - 1]
                d.qacc[m.jnt_dofadr[j.id]] = qdd[leg_i, kind - 1]
        mujoco.mj_inverse(m, d)
        ref = np.array([[d.qfrc_inverse[m.jnt_dofadr[m.joint(JOINT_NAMES[3 * i + k]).id]] for k in (1, 2)] for i in range(4)])
        # world acceleration of each HFE axis of a base accelerating at acc and pitching about its origin
        L = leg.hip_x_b_m
        c, s = np.cos(th), np.sin(th)
        hip_acc = np.stack([acc[0] + L * (-s * thdd - c * thd**2), acc[1] + L * (-c * thdd + s * thd**2)], -1)
        ours = swing_torque(leg, np.full(4, th), np.full(4, thd), np.full(4, thdd), hip_acc, q, qd, qdd)
        # MuJoCo's free joint linear acceleration is that of the base origin: the same point
        np.testing.assert_allclose(ours, ref, rtol=1e-6, atol=1e-6)


def robot_spec_path():
    from robots import MJCF_PATH

    return MJCF_PATH


def test_swing_overshoot_is_the_largest_lag_behind_a_constant_speed_hip():
    from apt_warp.trajopt.legs import swing_overshoot

    rng = np.random.default_rng(2)
    period = rng.uniform(0.16, 0.41, 200)
    swing = np.minimum(rng.uniform(0.15, 0.21, 200), period - 1e-3)
    s = np.linspace(0.0, 1.0, 100001)
    f = swing_profile(s)[0]
    lag = np.max(swing[:, None] * s[None, :] - period[:, None] * f[None, :], axis=1)  # dense search
    np.testing.assert_allclose(swing_overshoot(period, swing), lag, atol=1e-9)
