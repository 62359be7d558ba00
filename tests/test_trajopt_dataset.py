"""The dataset as the TVAE sees it: 69-d states, torques, coverage, the task and its file."""

from __future__ import annotations

import json

import numpy as np
import pytest

from apt_warp.layouts import GAIT_ID, MOTION_STATE
from apt_warp.trajopt.build import Robot, build_dataset, solve_batch
from apt_warp.trajopt.config import dataset_preset
from apt_warp.trajopt.legs import fk
from apt_warp.trajopt.motion import evaluate
from apt_warp.trajopt.srb import ForceShapes

CFG = dataset_preset("default", samples_per_bin=4)
S = MOTION_STATE


@pytest.fixture(scope="module")
def built():
    return build_dataset(CFG, workers=2, progress=False)


@pytest.fixture(scope="module")
def robot():
    return Robot.load()


def test_every_speed_bin_of_every_gait_is_covered_and_counts_add_up(built):
    arrays, summary = built
    assert summary["trajectories_kept"] + summary["trajectories_rejected"] == summary["trajectories_attempted"]
    assert sum(summary["rejected_by_reason"].values()) == summary["trajectories_rejected"]
    for gait in CFG.grid.gaits:
        sp = arrays["speed"][arrays["gait"] == GAIT_ID[gait]]
        bins = np.floor(sp - CFG.grid.speed_min_mps).astype(int)
        assert set(bins) == set(range(CFG.grid.num_bins)), f"{gait}: bins {sorted(set(bins))}"
    assert summary["steps"] == arrays["states"].shape[0] == arrays["length"].sum()
    assert (arrays["start"][1:] == np.cumsum(arrays["length"])[:-1]).all()
    # one gait cycle per trajectory at 100 Hz
    np.testing.assert_array_equal(arrays["length"], np.ceil((arrays["stance"].astype(np.float64) + arrays["swing"]) / 0.01 - 1e-6))
    assert (arrays["residual"] < CFG.solver.residual_tol).all()


def test_state_fields_are_consistent(built):
    arrays, _ = built
    x = arrays["states"].astype(np.float64)
    contact = x[:, S["foot_contact"]]
    assert set(np.unique(contact)) <= {0.0, 1.0}
    np.testing.assert_allclose(x[:, S["foot_height"]][contact == 1], 0.0, atol=1e-6)
    assert (x[:, S["foot_height"]][contact == 0] >= -1e-6).all()
    g = x[:, S["projected_gravity"]]
    np.testing.assert_allclose(np.linalg.norm(g, axis=1), 1.0, atol=1e-6)
    np.testing.assert_allclose(x[:, S["projected_gravity"]][:, 1], 0.0)
    rows = np.repeat(np.arange(arrays["length"].size), arrays["length"])
    np.testing.assert_allclose(x[:, S["command_vel"]][:, 0], arrays["speed"][rows], rtol=1e-6)
    np.testing.assert_allclose(x[:, S["command_vel"]][:, 1:], 0.0)
    haa = np.arange(0, 12, 3)
    for f in ("joint_pos", "joint_vel", "joint_pos_hist2", "joint_vel_hist2"):
        np.testing.assert_allclose(x[:, S[f]][:, haa], 0.0)
    np.testing.assert_allclose(arrays["torques"][:, haa], 0.0)
    h = x[:, S["base_height"]][:, 0]
    assert (h > 0.40).all() and (h < 0.56).all()
    # the mean forward velocity (world) over each cycle is the commanded speed, within sampling error
    th = np.arctan2(g[:, 0], -g[:, 2])
    v = x[:, S["base_lin_vel_b"]]
    vx_world = np.cos(th) * v[:, 0] + np.sin(th) * v[:, 2]
    mean_vx = np.bincount(rows, vx_world) / arrays["length"]
    assert (np.abs(mean_vx - arrays["speed"]) < 0.1 + 0.05 * np.abs(arrays["speed"])).all()


def test_history_is_two_steps_back_with_periodic_wrap(built, robot):
    arrays, _ = built
    x = arrays["states"]
    for i in range(0, arrays["length"].size, 37):
        a, n = arrays["start"][i], arrays["length"][i]
        seg = x[a:a + n]
        np.testing.assert_array_equal(seg[2:, S["joint_pos_hist2"]], seg[:-2, S["joint_pos"]])
        np.testing.assert_array_equal(seg[2:, S["joint_vel_hist2"]], seg[:-2, S["joint_vel"]])
    # the first two frames look back across the cycle boundary: q(T - 0.02) and q(T - 0.01)
    i = 0
    gait = [g for g, k in GAIT_ID.items() if k == arrays["gait"][i]][0]
    f64 = lambda k: arrays[k][i:i + 1].astype(np.float64)  # noqa: E731
    body, sol = solve_batch(gait, f64("speed"), f64("height"), f64("stance"), f64("swing"), CFG, robot,
                            ForceShapes(CFG.model.grf_bezier))
    t = body.period[:, None] - np.array([[0.02, 0.01]])
    m = CFG.model
    mo = evaluate(body, sol.u, t, robot.leg, m.swing_height_m, m.swing_profile_c, m.swing_lift_power)
    seg = x[arrays["start"][i]:arrays["start"][i] + 2]
    np.testing.assert_allclose(seg[:, S["joint_pos_hist2"]].reshape(2, 4, 3)[..., 1:], mo.q[0], atol=1e-6)


def test_joint_and_base_rates_are_time_derivatives(robot):
    """qd, qdd (from the Jacobian) and the body rates against central differences of the angles."""
    body, sol = solve_batch("bound", np.array([1.5, 4.0]), np.array([0.46, 0.48]), np.array([0.12, 0.05]),
                            np.array([0.17, 0.2]), CFG, robot, ForceShapes(CFG.model.grf_bezier))
    t = body.period[:, None] * np.linspace(0.01, 0.99, 60)[None, :]
    m = CFG.model
    ev = lambda tt: evaluate(body, sol.u, tt, robot.leg, m.swing_height_m, m.swing_profile_c, m.swing_lift_power)  # noqa: E731
    mo, hi, lo = ev(t), ev(t + 1e-6), ev(t - 1e-6)
    np.testing.assert_allclose(mo.qd, (hi.q - lo.q) / 2e-6, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(mo.qdd, (hi.qd - lo.qd) / 2e-6, rtol=1e-4, atol=2e-2)
    np.testing.assert_allclose(mo.base_vel, (hi.base_pos - lo.base_pos) / 2e-6, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(mo.com_vel, (hi.com_pos - lo.com_pos) / 2e-6, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(mo.com_acc, (hi.com_vel - lo.com_vel) / 2e-6, rtol=1e-5, atol=1e-3)


def test_stance_feet_do_not_slide_and_torques_do_the_work_of_the_grf(robot):
    """Foot world position rebuilt from base pose + FK(q) is constant in stance; stance joint power
    tau . qd equals the power of the foot force on the ground (-GRF) moving with the foot relative
    to the base, computed by finite differences of the FK foot position."""
    speeds = np.array([0.8, 2.5, -1.2])
    for gait in ("trot", "bound"):
        body, sol = solve_batch(gait, speeds, np.full(3, 0.47), np.array([0.15, 0.08, 0.17]), np.full(3, 0.18),
                                CFG, robot, ForceShapes(CFG.model.grf_bezier))
        t = body.period[:, None] * np.linspace(0.0, 1.0, 400, endpoint=False)[None, :]
        m = CFG.model
        mo = evaluate(body, sol.u, t, robot.leg, m.swing_height_m, m.swing_profile_c, m.swing_lift_power)
        # from the base origin with the MJCF's HFE positions (independent of the COM bookkeeping)
        from robots import load_robot_spec

        hfe = load_robot_spec().hfe_pos_b_m
        px, pz = fk(mo.q[..., 0], mo.q[..., 1], robot.leg.thigh_m, robot.leg.shank_m)
        bx, pz = px + hfe[:, 0], pz + hfe[:, 2]
        th = mo.base_pos[..., 2:3]
        wx = mo.base_pos[..., 0:1] + np.cos(th) * bx + np.sin(th) * pz
        wz = mo.base_pos[..., 1:2] - np.sin(th) * bx + np.cos(th) * pz
        for n in range(3):
            for leg in range(4):
                c = mo.contact[n, :, leg]
                runs = np.split(np.flatnonzero(c), np.flatnonzero(np.diff(np.flatnonzero(c)) > 1) + 1)
                for r in runs:
                    if r.size > 1:
                        assert np.ptp(wx[n, r, leg]) < 1e-9 and np.ptp(wz[n, r, leg]) < 1e-9
                np.testing.assert_allclose(wz[n, c, leg], robot.leg.foot_radius_m, atol=1e-9)
        # power balance in stance: tau . qd = (-F_b) . d/dt(foot relative to hip), finite differences
        dt = 1e-6
        mo2 = evaluate(body, sol.u, t + dt, robot.leg, m.swing_height_m, m.swing_profile_c, m.swing_lift_power)
        l1, l2 = robot.leg.thigh_m, robot.leg.shank_m
        rel = np.stack(fk(mo.q[..., 0], mo.q[..., 1], l1, l2), -1)
        rel2 = np.stack(fk(mo2.q[..., 0], mo2.q[..., 1], l1, l2), -1)
        c, s = np.cos(th)[..., None], np.sin(th)[..., None]
        grf = mo.grf
        f_b = np.stack([c[..., 0] * grf[..., 0] - s[..., 0] * grf[..., 1], s[..., 0] * grf[..., 0] + c[..., 0] * grf[..., 1]], -1)
        p_motor = (mo.tau * mo.qd).sum(-1)
        p_foot = (-f_b * (rel2 - rel) / dt).sum(-1)
        both = mo.contact & mo2.contact
        np.testing.assert_allclose(p_motor[both], p_foot[both], atol=1e-3 * np.abs(p_motor).max())


def test_task_writes_a_loadable_versioned_file_with_plots_and_summary(tmp_path, capsys):
    from apt_warp.cli import main
    from apt_warp.trajopt.io import FORMAT_VERSION, load_motion_dataset

    out = tmp_path / "ds"
    rc = main(["--task", "dataset", "--out", str(out), "--samples-per-bin", "1", "--seed", "5", "--gaits", "trot,bound"])
    assert rc == 0
    ds = load_motion_dataset(out / "motion.npz")
    assert ds.meta["format_version"] == FORMAT_VERSION and ds.meta["seed"] == 5
    assert ds.meta["config"]["grid"]["samples_per_bin"] == 1
    assert ds.meta["robot"]["mass_kg"] == pytest.approx(45.0)
    assert ds.states.dtype == np.float32 and ds.states.shape[1] == 69
    assert {"trot", "bound"} <= {p.stem.split("_")[-1] for p in out.glob("motion_*.png")}
    summary = json.loads((out / "motion.summary.json").read_text())
    assert summary["steps"] == ds.num_steps
    text = capsys.readouterr().out
    assert "trajectories kept" in text and "h of motion" in text
    assert main(["--task", "dataset", "--out", str(out), "--gaits", "canter", "--no-plots"]) == 2


def test_infeasible_and_unconverged_trajectories_are_rejected_and_counted():
    import dataclasses

    base = dataset_preset("default", samples_per_bin=2)
    strict = dataclasses.replace(
        base, model=dataclasses.replace(base.model, friction_coef=0.05),
        solver=dataclasses.replace(base.solver, max_iterations=1),
    )
    arrays, s = build_dataset(strict, workers=1, progress=False)
    rej = s["rejected_by_reason"]
    # one Newton step solves the quadratic trot cost, not the bound's smooth-max term
    assert rej["not_converged"] > 0 and not (arrays["gait"] == GAIT_ID["bound"]).any()
    assert rej["friction"] > 0
    slip = np.abs(arrays["speed"]) * arrays["stance"] / (2.0 * arrays["height"])
    assert (slip <= 0.05 + 1e-6).all()
    assert s["trajectories_kept"] + sum(rej.values()) == s["trajectories_attempted"]


def test_stance_compression_keeps_the_foot_within_reach(robot):
    from apt_warp.trajopt.build import sample_grid
    from apt_warp.trajopt.legs import swing_overshoot

    grid = dataset_preset("paper", samples_per_bin=200).grid
    s = sample_grid(grid, robot, "trot", np.random.default_rng(0), CFG.model.swing_profile_c)
    excursion = np.abs(s["speed"]) * (0.5 * s["stance"] + swing_overshoot(s["stance"] + s["swing"], s["swing"]))
    limit = 0.5 * grid.max_stance_stroke_frac * robot.max_stroke_m(s["height"])
    fits = s["stance"] >= CFG.model.min_stance_s  # the others are rejected as stance_too_short
    assert fits.mean() > 0.8
    assert (excursion[fits] <= limit[fits] * (1 + 1e-6) + 1e-9).all()
    slow = np.abs(s["speed"]) < 1.0  # the paper's stance range is untouched at walking speeds
    assert s["stance"][slow].min() >= grid.stance_range_s[0] - 1e-12
    assert s["stance"][slow].max() <= grid.stance_range_s[1]
