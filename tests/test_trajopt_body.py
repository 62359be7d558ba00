"""The sagittal body model and the Newton solve, checked against numerical integration and
finite differences (independent of the closed-form machinery under test)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from apt_warp.trajopt.bezier import bernstein_to_power, de_casteljau, polyval
from apt_warp.trajopt.build import Robot, solve_batch
from apt_warp.trajopt.config import dataset_preset
from apt_warp.trajopt.gaits import SCHEDULES, get_schedule
from apt_warp.trajopt.solver import PeriodicityProblem
from apt_warp.trajopt.srb import ForceShapes

CFG = dataset_preset("default")
CTRL = np.asarray(CFG.model.grf_bezier)
# speed [m/s], height [m], stance [s], swing [s]: slow, reverse, fast-ish, stance longer than swing
CASES = np.array([[1.0, 0.47, 0.16, 0.17], [-1.5, 0.49, 0.14, 0.20], [3.2, 0.46, 0.08, 0.18], [0.4, 0.45, 0.20, 0.15]])


@pytest.fixture(scope="module")
def robot():
    return Robot.load()


def _solve(gait, robot, cfg=CFG):
    return solve_batch(gait, *CASES.T.copy(), cfg, robot, ForceShapes(cfg.model.grf_bezier))


def test_power_basis_matches_de_casteljau():
    u = np.linspace(0.0, 1.0, 101)
    rng = np.random.default_rng(1)
    for ctrl in (CTRL, rng.uniform(0, 1, 7)):
        np.testing.assert_allclose(polyval(bernstein_to_power(ctrl), u), de_casteljau(ctrl, u), atol=1e-12)


def _grf_reference(body, i, t):
    """Per-leg (Fz, Fx) at time t from de Casteljau and the stated force law, periodic in T."""
    T, st, v, h = body.period[i], body.stance[i], body.speed[i], body.height[i]
    fz, fx = np.zeros(4), np.zeros(4)
    s = body.sz[i, 0]
    for leg, ph in enumerate(body.phase):
        tl = (t - ph * T) % T
        if tl <= st:
            fz[leg] = s * float(de_casteljau(CTRL, np.array(tl / st)))
            fx[leg] = fz[leg] * v * (tl - 0.5 * st) / h  # symmetric Bezier: centroid at mid-stance
    return fz, fx


@pytest.mark.parametrize("gait", ["trot", "bound", "gallop"])
def test_grf_impulses_balance_weight_and_cancel_horizontally(gait, robot):
    body, _ = _solve(gait, robot)
    m, g = robot.body.mass_kg, robot.body.gravity_mps2
    for i in range(len(CASES)):
        t = np.linspace(0.0, body.period[i], 4001)
        f = np.array([_grf_reference(body, i, tk) for tk in t])  # [K, 2, 4]
        jz = np.trapezoid(f[:, 0].sum(1), t)
        jx = np.trapezoid(f[:, 1].sum(1), t)
        assert jz == pytest.approx(m * g * body.period[i], rel=1e-5)
        assert abs(jx) < 1e-5 * jz


def _rk4_cycle(body, sol, i, robot, steps=3000):
    """Integrate the rigid body with the reference GRFs applied at the fixed contact points."""
    m, g, inertia = robot.body.mass_kg, robot.body.gravity_mps2, robot.body.pitch_inertia_kgm2
    T = body.period[i]
    feet = body.foot_x()[i]  # contact points of the stances that touch down in [0, T)
    stride = body.speed[i] * T

    def rhs(t, y):
        x, z, th, xd, zd, thd = y
        fz, fx = _grf_reference(body, i, t)
        # a stance that started before t = 0 belongs to the previous cycle: one stride back
        cx = np.array([feet[k] - (stride if t < body.phase[k] * T else 0.0) for k in range(4)])
        tau = np.sum(-z * fx - (cx - x) * fz)  # (p_contact - p_com) x F, contact at ground z = 0
        return np.array([xd, zd, thd, fx.sum() / m, fz.sum() / m - g, tau / inertia])

    zd0, th0, thd0 = sol.u[i]
    z0 = body.z_a(np.zeros((len(body.speed), 1)))[i, 0] - zd0 * 0.5 * T
    y = np.array([0.0, z0, th0, body.xd0[i], zd0, thd0])
    dt, t, out = T / steps, 0.0, [y.copy()]
    for _ in range(steps):
        k1 = rhs(t, y)
        k2 = rhs(t + dt / 2, y + dt / 2 * k1)
        k3 = rhs(t + dt / 2, y + dt / 2 * k2)
        k4 = rhs(t + dt, y + dt * k3)
        y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += dt
        out.append(y.copy())
    return np.linspace(0.0, T, steps + 1), np.array(out)


@pytest.mark.parametrize("gait", ["trot", "bound"])
def test_numerical_integration_reproduces_analytic_trajectory_and_is_periodic(gait, robot):
    from apt_warp.trajopt.motion import evaluate

    body, sol = _solve(gait, robot)
    m = CFG.model
    for i in (0, 2, 3):
        t_num, y = _rk4_cycle(body, sol, i, robot)
        sel = np.arange(0, len(t_num), 150)
        t = np.tile(t_num[sel], (len(CASES), 1))
        mo = evaluate(body, sol.u, np.minimum(t, body.period[:, None]), robot.leg, m.swing_height_m,
                      m.swing_profile_c, m.swing_lift_power)
        np.testing.assert_allclose(mo.com_pos[i], y[sel, :3], atol=2e-7)
        np.testing.assert_allclose(mo.com_vel[i], y[sel, 3:], atol=2e-6)
        # periodic: z, theta, thetadot, and the velocities return; x advances one stride
        end, start = y[-1], y[0]
        np.testing.assert_allclose(end[1:], start[1:], atol=2e-6)
        assert end[0] - start[0] == pytest.approx(body.speed[i] * body.period[i], abs=1e-6)
        # the mean COM height over the cycle is the grid (base) height plus the COM offset
        mean_z = np.trapezoid(y[:, 1], t_num) / t_num[-1]
        assert mean_z == pytest.approx(body.height[i] + robot.body.com_b_m[1], abs=1e-7)


@pytest.mark.parametrize("gait", ["trot", "bound", "pace", "pronk"])
def test_newton_converges_to_periodic_orbits(gait, robot):
    _, sol = _solve(gait, robot)
    assert sol.converged.all()
    assert (sol.residual < CFG.solver.residual_tol).all()
    assert sol.iterations.max() <= 10


def test_cost_gradient_and_hessian_match_finite_differences(robot):
    cfg = dataclasses.replace(CFG, solver=dataclasses.replace(CFG.solver, max_on_periodic_orbit=False))
    body, _ = _solve("bound", robot, cfg)
    prob = PeriodicityProblem(body, cfg.solver.lambda1, np.ones(len(CASES)), cfg.solver)
    u = np.array([[0.03, 0.05, 1.0]] * len(CASES)) + np.random.default_rng(0).normal(0, 0.05, (len(CASES), 3))
    f, g, h, *_ = prob.evaluate(u)
    eps = 1e-6
    for k in range(3):
        du = np.zeros_like(u)
        du[:, k] = eps
        fp, gp, *_ = prob.evaluate(u + du)
        fm, gm, *_ = prob.evaluate(u - du)
        np.testing.assert_allclose(g[:, k], (fp - fm) / (2 * eps), rtol=1e-5, atol=1e-8)
        np.testing.assert_allclose(h[:, :, k], (gp - gm) / (2 * eps), rtol=1e-4, atol=1e-6)


def test_literal_pitch_penalty_breaks_bound_periodicity(robot):
    """Documented in docs/dataset.md: with th_max on the trajectory itself the optimum trades pitch
    periodicity for a smaller th_max; on the periodic orbit the residual vanishes."""
    lit = dataclasses.replace(CFG, solver=dataclasses.replace(CFG.solver, max_on_periodic_orbit=False))
    body, sol_lit = _solve("bound", robot, lit)
    _, sol_per = _solve("bound", robot)
    assert sol_lit.converged.all()
    assert np.abs(sol_lit.errors[:, 1]).max() > 1e-3
    assert np.abs(sol_per.errors).max() < 1e-9
    # Newton found the minimum of the literal cost: lower than at the periodic-orbit solution
    prob = PeriodicityProblem(body, lit.solver.lambda1, np.ones(len(CASES)), lit.solver)
    assert (prob.evaluate(sol_lit.u)[0] <= prob.evaluate(sol_per.u)[0] + 1e-12).all()


def test_every_gait_id_has_a_schedule_with_one_stance_per_leg():
    from apt_warp.layouts import GAITS

    assert set(SCHEDULES) == set(GAITS)
    assert get_schedule("trot").touchdown_phase[0] == get_schedule("trot").touchdown_phase[3]  # FL with HR
    assert get_schedule("bound").touchdown_phase[0] == get_schedule("bound").touchdown_phase[1]  # FL with FR
    with pytest.raises(KeyError, match="known gaits"):
        get_schedule("canter")
    assert math.isclose(sum(get_schedule("pronk").touchdown_phase), 0.0)
