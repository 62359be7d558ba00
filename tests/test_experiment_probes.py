"""Pure parts of experiments/ probes against hand-worked cases: promotion_vs_success.verdicts (2 m/s, 20 s, a 22 m
lane) and gait_sequence.describe."""
from __future__ import annotations

import numpy as np
import pytest

from experiments.promotion_vs_success import verdicts


def test_a_robot_that_falls_at_the_second_obstacle_is_demoted_only_over_the_full_episode():
    # robot 0 falls at 10.5 m after 5.2 s (tracked until then); robot 1 walks the lane to its end, alive
    p = np.array([10.5, 21.0])
    v = verdicts(p, p.copy(), survived=np.array([0.0, 1.0]), t=np.array([5.2, 20.0]), speed=2.0,
                 first_end_m=5.9, section_m=8.0, lane_m=22.0, episode_s=20.0)
    assert v["one obstacle: promoted"] == 1.0  # both past 5.9 m
    assert v["two obstacles: promoted"] == 0.5 and v["two obstacles: demoted"] == 0.0  # 10.5 >= 0.5 * 10.4
    # the command over the full episode is 40 m, capped at the 22 m lane: 10.5 < 11 demotes robot 0
    assert v["two obstacles, full-episode demotion: promoted"] == 0.5
    assert v["two obstacles, full-episode demotion: demoted"] == 0.5


def test_gait_sequence_describe_counts_shares_modal_sequences_and_changes():
    from experiments.gait_sequence import describe

    d = describe(["BTTB", "BTTB", "TTTT"])
    assert d["bound_share"] == 4 / 12
    assert d["modal_sequence"] == "BTTB" and d["modal_share"] == 2 / 3
    assert d["changes_per_switch"] == 4 / 9  # B-T and T-B in each of the first two, none in the third


def test_gait_reward_terms_ranks_the_terms_by_how_much_they_favour_one_gait():
    from experiments.gait_reward_terms import term_deltas

    trot = {"joint_acceleration": -5.0, "foot_clearance": -0.5, "lin_vel_tracking": 1.2}
    bound = {"joint_acceleration": -3.0, "foot_clearance": -0.6, "lin_vel_tracking": 1.1, "termination": -0.2}
    deltas = term_deltas(trot, bound, top=3)
    assert list(deltas) == ["joint_acceleration", "termination", "foot_clearance"]
    assert deltas["joint_acceleration"] == 2.0  # bound minus trot: the bound pays 2 /s less
    assert deltas["termination"] == -0.2 and abs(deltas["foot_clearance"] + 0.1) < 1e-12


def test_gait_reward_terms_scale_flags_name_reward_terms():
    import argparse

    from experiments.gait_reward_terms import parse_term_scales

    p = argparse.ArgumentParser()
    assert parse_term_scales(p, ["joint_acceleration=6", "foot_clearance=0.5"]) == {
        "joint_acceleration": 6.0, "foot_clearance": 0.5}
    for bad in (["joint_accel=6"], ["joint_acceleration"], ["joint_acceleration=x"]):
        with pytest.raises(SystemExit):
            parse_term_scales(p, bad)


def test_gait_joint_acceleration_differences_stay_inside_each_trajectory():
    from experiments.gait_joint_acceleration import trajectory_differences

    dt, w = 0.01, 2.0 * np.pi * 3.0  # a 1/3 s cycle at 100 Hz
    t = np.arange(34) * dt
    a = np.stack([np.sin(w * t), 2.0 * np.sin(w * t)], 1)  # two joints
    b = np.full((5, 2), 100.0)  # a second trajectory far away: a jump of ~100 at the boundary
    qd, start, length = np.concatenate([a, b]), np.array([0, 34]), np.array([34, 5])
    qdd, who = trajectory_differences(qd, start, length, dt)
    assert qdd.shape == (33 + 4, 2) and list(who) == [0] * 33 + [1] * 4
    # closed form: (sin(w (t + dt)) - sin(w t)) / dt = w cos(w (t + dt/2)) sin(w dt/2) / (w dt/2)
    mid = t[:-1] + 0.5 * dt
    exact = w * np.cos(w * mid) * np.sin(w * dt / 2) / (w * dt / 2)
    assert np.allclose(qdd[:33, 0], exact, atol=1e-9) and np.allclose(qdd[:33, 1], 2 * exact, atol=1e-9)
    assert np.abs(qdd[:33, 0] - w * np.cos(w * mid)).max() < 0.01 * w  # O(dt^2) from the derivative
    assert np.all(qdd[33:] == 0.0)  # the constant trajectory: nothing of the jump leaks in
    # the periodic wrap: one more row per trajectory, first, from the value one frame before the start
    prev = np.array([[np.sin(-w * dt), 2.0 * np.sin(-w * dt)], [100.0, 100.0]])
    qdd_w, who_w = trajectory_differences(qd, start, length, dt, prev)
    assert qdd_w.shape == (34 + 5, 2) and list(who_w) == [0] * 34 + [1] * 5
    assert np.isclose(qdd_w[0, 0], (0.0 - np.sin(-w * dt)) / dt) and np.all(qdd_w[34:] == 0.0)
    assert np.array_equal(qdd_w[1:34], qdd[:33])


def test_gait_lever_grid_prices_saved_steps_and_scores_them_against_the_papers_choice(tmp_path):
    import json

    from experiments.gait_lever_grid import load_steps, price, score, standing_lanes, wanted_gait

    terms, dt = ["lin_vel_tracking", "joint_acceleration", "termination"], 0.02
    rows = [{"lane": lane, "terrain": ter, "level": lvl, "speed_m_s": v, "gait": g, "iteration": 1,
             "survived": 1.0, "forward_speed_m_s": v} for lane, ter, lvl, v in
            [("flat 1 m/s", None, None, 1.0), ("gap L6 2 m/s", "gap", 6, 2.0)] for g in ("trot", "bound")]
    # two robots, two steps each: tracking +0.04 a step; the trot's joint acceleration -0.004 a step on flat ground,
    # the bound's -0.012 (three times the trot's) on flat ground and -0.002 on the gap
    ja = {0: -0.004, 1: -0.012, 2: -0.008, 3: -0.002}
    arrays = {}
    for i in range(4):
        st = np.zeros((2, 2, 3), np.float32)
        st[:, :, 0], st[:, :, 1] = 0.04, ja[i]
        st[1, 1] = 0.0  # robot 1 fell after its first step: a frozen world's row is zero
        arrays[f"steps_{i}"], arrays[f"alive_s_{i}"] = st, np.array([2 * dt, dt], np.float32)
    meta = {"checkpoint": "p.pt", "terms": terms, "policy_dt_s": dt, "rows": rows}
    np.savez_compressed(tmp_path / "s.npz", composed=np.array([1, 1, 0], np.float32),
                        meta=np.array(json.dumps(meta)), **arrays)
    m, loaded = load_steps(str(tmp_path / "s.npz"))
    assert [r["lane"] for r in loaded] == [r["lane"] for r in rows] and loaded[0]["steps"].shape == (2, 2, 3)

    def per_s(i, k, t):  # numpy reference: 0.04 exp(k ja / dt / T) a living step, over the time alive
        r = 0.04 * np.exp(k * ja[i] / dt / t)
        return float(np.mean([2 * r / (2 * dt), r / dt]))

    for k, t in ((1.0, 25.0), (6.0, 10.0)):
        paid = price(loaded, m, {"joint_acceleration": k}, t)
        for i, r in enumerate(rows):
            assert abs(paid[f"{r['lane']}|{r['gait']}"] - per_s(i, k, t)) < 1e-5
    assert wanted_gait(rows[0]) == "trot" and wanted_gait(rows[2]) == "bound"
    assert wanted_gait({"terrain": None, "speed_m_s": 5.0}) == "bound"
    assert wanted_gait({"terrain": "stairs", "level": 6, "speed_m_s": 2.0}) is None
    assert wanted_gait({"terrain": "gap", "level": 4, "speed_m_s": 2.0}) is None
    s = score(loaded, price(loaded, m, {}, 25.0), None)
    # flat: the trot's smaller penalty wins; gap: the bound's: both as the paper chooses
    assert s["as_paper"] == 2 and s["scored"] == 2 and s["min_margin"] > 0
    assert s["lanes"]["flat 1 m/s"].startswith("trot") and s["lanes"]["gap L6 2 m/s"].startswith("bound")
    # a standing recording counts only where both its gaits stand
    stand_rows = [dict(r, forward_speed_m_s=0.02) for r in rows[:2]] + [dict(r, forward_speed_m_s=0.5) for r in rows[2:]]
    assert standing_lanes(stand_rows) == {"flat 1 m/s"}
    half = {k: v / 2 for k, v in price(loaded, m, {}, 25.0).items()}
    s = score(loaded, price(loaded, m, {}, 25.0), half, {"flat 1 m/s"})
    assert list(s["run_over_stand"]) == ["flat 1 m/s"] and abs(s["run_over_stand"]["flat 1 m/s"] - 2.0) < 1e-9
