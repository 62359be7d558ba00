"""Evaluation metrics (apt_warp/eval/metrics.py) against hand-computed values on synthetic arrays."""

import math

import numpy as np
import pytest
import torch

from apt_warp.eval import metrics as m

torch.set_num_threads(1)


def test_positive_power_keeps_only_energy_consuming_joints():
    tau = np.array([2.0, -1.0, 3.0, 4.0])
    qd = np.array([1.0, 2.0, -1.0, 0.5])
    # products 2, -2, -3, 2 -> positive part 2 + 2
    assert m.positive_power_W(tau, qd) == pytest.approx(4.0)
    # the same formula on torch tensors (the rollout's per-step use), batched over envs
    t = torch.tensor([[2.0, -1.0, 3.0, 4.0], [-1.0, -1.0, 0.0, 0.0]])
    q = torch.tensor([[1.0, 2.0, -1.0, 0.5], [-3.0, 1.0, 5.0, 0.0]])
    assert torch.allclose(m.positive_power_W(t, q), torch.tensor([4.0, 3.0]))


def test_mechanical_energy_sums_positive_power_times_dt_over_alive_steps():
    # [T=2, N=2, J=2]
    tau = np.array([[[1.0, 2.0], [0.0, 5.0]], [[-1.0, 1.0], [4.0, 0.0]]])
    qd = np.array([[[3.0, -1.0], [1.0, 1.0]], [[-2.0, 2.0], [-1.0, 7.0]]])
    # agent 0: t0 [3, -2] -> 3, t1 [2, 2] -> 4; agent 1: t0 [0, 5] -> 5, t1 [-4, 0] -> 0
    assert m.mechanical_energy_J(tau, qd, 0.01) == pytest.approx([0.07, 0.05])
    alive = np.array([[1, 1], [0, 1]])  # agent 0 dead at t1
    assert m.mechanical_energy_J(tau, qd, 0.01, alive) == pytest.approx([0.03, 0.05])


def test_cot_pools_energy_and_distance_over_agents():
    # sum E / (m g sum d) = (30 + 90) / (2 * 10 * (1 + 2)) = 2
    assert m.cost_of_transport([30.0, 90.0], [1.0, 2.0], mass_kg=2.0, g_m_s2=10.0) == pytest.approx(2.0)
    assert m.inverse_cost_of_transport([30.0, 90.0], [1.0, 2.0], mass_kg=2.0, g_m_s2=10.0) == pytest.approx(0.5)
    # pooled, not the mean of per-agent ratios (that would be (1 + 0) / 2 = 0.5)
    assert m.cost_of_transport([10.0, 0.0], [1.0, 3.0], mass_kg=1.0, g_m_s2=10.0) == pytest.approx(0.25)
    # the paper's g by default
    assert m.cost_of_transport([9.81], [1.0], mass_kg=1.0) == pytest.approx(1.0)


def test_cot_is_nan_without_forward_distance_and_inverse_without_energy():
    assert math.isnan(m.cost_of_transport([5.0, 5.0], [1.0, -1.0], mass_kg=45.0))
    assert math.isnan(m.cost_of_transport([5.0], [-0.3], mass_kg=45.0))
    assert math.isnan(m.inverse_cost_of_transport([0.0, 0.0], [1.0, 2.0], mass_kg=45.0))
    assert m.inverse_cost_of_transport([10.0], [-1.0], mass_kg=1.0, g_m_s2=10.0) == pytest.approx(-1.0)


def test_tracking_score_hand_values():
    d_real = np.array([2.0, 0.0, 1.0, 3.0, 4.0, -1.0])
    expected = [1.0, 0.0, 0.5, 0.5, 0.0, -0.5]  # (2 - |2 - d|) / 2
    assert m.tracking_score(np.full(6, 2.0), d_real) == pytest.approx(expected)
    score = m.tracking_score([0.0, 4.0], [1.0, 3.0])
    assert math.isnan(score[0]) and score[1] == pytest.approx(0.75)


def test_desired_distance_is_speed_times_survived_time():
    assert m.desired_distance_m(2.0, [1.5, 0.0, 5.0]) == pytest.approx([3.0, 0.0, 10.0])
    assert m.desired_distance_m(-3.0, [2.0]) == pytest.approx([6.0])


def test_command_direction_and_distance_along_it():
    assert m.command_direction_w(1.0, 0.0, 0.0) == pytest.approx([1.0, 0.0])
    assert m.command_direction_w(0.0, 2.0, 0.0) == pytest.approx([0.0, 1.0])
    assert m.command_direction_w(3.0, 0.0, math.pi / 2) == pytest.approx([0.0, 1.0], abs=1e-12)
    assert m.command_direction_w(3.0, 4.0, 0.0) == pytest.approx([0.6, 0.8])
    with pytest.raises(ValueError):
        m.command_direction_w(0.0, 0.0, 0.0)
    start = np.array([[0.0, 0.0], [1.0, 1.0], [0.0, 0.0]])
    end = np.array([[2.0, 1.0], [0.0, 1.0], [3.0, 4.0]])
    assert m.distance_along_m(start, end, [1.0, 0.0]) == pytest.approx([2.0, -1.0, 3.0])
    assert m.distance_along_m(start, end, [0.6, 0.8])[2] == pytest.approx(5.0)


def test_success_rate_and_bound_fraction():
    assert m.success_rate([1, 0, 1, 1]) == pytest.approx(0.75)
    assert m.success_rate(np.array([True, False])) == pytest.approx(0.5)
    # pooled over agents: (10 + 0) / (20 + 30)
    assert m.bound_fraction([10.0, 0.0], [20.0, 30.0]) == pytest.approx(0.2)
    assert math.isnan(m.bound_fraction([0.0], [0.0]))


def test_summarize_run_by_hand():
    # two agents, command 2 m/s: agent 0 survives 5 s, 9 m; agent 1 falls after 1 s having gone 1 m
    s = m.summarize_run(survived=[1.0, 0.0], time_survived_s=[5.0, 1.0], distance_m=[9.0, 1.0],
                        energy_J=[300.0, 100.0], bound_steps=[250.0, 0.0], alive_steps=[500.0, 100.0],
                        speed_cmd_m_s=2.0, mass_kg=4.0, g_m_s2=10.0)
    assert s["success_rate"] == pytest.approx(0.5)
    # agent 0: d_des 10 -> (10 - 1) / 10 = 0.9; agent 1: d_des 2 -> (2 - 1) / 2 = 0.5
    assert s["tracking_score"] == pytest.approx(0.7)
    assert s["cot_mech"] == pytest.approx(400.0 / (4.0 * 10.0 * 10.0))
    assert s["inv_cot_mech"] == pytest.approx(1.0)
    assert s["bound_fraction"] == pytest.approx(250.0 / 600.0)
    assert s["mean_speed_m_s"] == pytest.approx(10.0 / 6.0)
    assert s["mean_time_survived_s"] == pytest.approx(3.0)


def test_summarize_run_skips_agents_with_no_survived_time_in_tracking():
    s = m.summarize_run(survived=[0.0, 0.0], time_survived_s=[0.0, 1.0], distance_m=[0.0, 0.5],
                        energy_J=[0.0, 10.0], bound_steps=[0.0, 0.0], alive_steps=[0.0, 100.0],
                        speed_cmd_m_s=1.0, mass_kg=1.0)
    assert s["tracking_score"] == pytest.approx(0.5)
    s = m.summarize_run(survived=[0.0], time_survived_s=[0.0], distance_m=[0.0], energy_J=[0.0],
                        bound_steps=[0.0], alive_steps=[0.0], speed_cmd_m_s=1.0, mass_kg=1.0)
    assert all(math.isnan(s[k]) for k in ("tracking_score", "cot_mech", "inv_cot_mech", "bound_fraction",
                                          "mean_speed_m_s"))


def test_fall_reasons_count_each_rule_over_the_fallen_agents_only():
    from kernels.terminations import TERMINATION_REASONS

    bit = {name: 1 << k for k, name in enumerate(TERMINATION_REASONS)}
    survived = [False, False, True, False]
    reason = [bit["roll_pitch"] | bit["body_clearance"], bit["roll_pitch"], 0, bit["low_base"]]
    got = m.fall_reasons(survived, reason)
    assert list(got) == list(TERMINATION_REASONS)
    assert got == {**dict.fromkeys(TERMINATION_REASONS, 0), "roll_pitch": 2, "body_clearance": 1, "low_base": 1}
    assert m.fall_reasons([True, True], [bit["nonfinite"], 0])["nonfinite"] == 0  # survivors never count


def test_limit_joints_name_the_joints_of_the_fallen_agents():
    got = m.limit_joints([False, False, True, False, False], [4, 5, 5, -1, 5])
    assert got == {"FR_HFE": 1, "FR_KFE": 2}  # joint 4, 5 in FL, FR, HL, HR x HAA, HFE, KFE order


def test_clearance_parts_name_the_parts_of_the_fallen_agents():
    # columns: 0 trunk, 1-4 thighs, 5-8 shanks in FL, FR, HL, HR order; survivors and -1 never count
    got = m.clearance_parts([False, False, True, False, False, False], [6, 6, 0, -1, 0, 1])
    assert got == {"trunk": 1, "FL_thigh": 1, "FR_shank": 2}
