"""``train.py --task scorecard``: the case list is the issue's, the quick card derives from it, scoring
against hand numbers, and end to end on tiny cards: every case runs and the JSON has every field, a
standing policy scores ~0 speed, a forced gait is what the rollout used, and the errors of --task eval."""

import csv
import json
import re
from dataclasses import replace

import numpy as np
import pytest
import torch

from apt_warp.cli import main
from apt_warp.eval.rollout import CaseBatch, EvalCase
from apt_warp.eval.scorecard import CardCase, ScorecardConfig, distinct_runs, score_case, summarize

torch.set_num_threads(1)

SEED = 0
TINY = dict(flat_speeds_m_s=(0.0, 1.0), rough_speeds_m_s=(1.0,), obstacle_types=("gap",), obstacle_levels=(2,),
            gait_speeds_m_s=(1.0,), num_envs=2, duration_s=0.4)
CASE_FIELDS = {"name", "group", "speed_m_s", "vx_m_s", "gait", "terrain", "terrain_type", "level", "tau_dec_scale",
               "num_steps", "alive_share", "success", "commanded_distance_m", "speed_ratio", "mean_speed_m_s",
               "abs_speed_m_s", "tracking_score", "cot_mech", "inv_cot_mech", "bound_fraction", "bound_probability",
               "fall_reasons", "limit_joints", "mean_time_survived_s", "tau_dec_abs_mean_Nm", "agents"}
CARD_FIELDS = {"checkpoint", "policy_sha256", "iteration", "last_iteration", "device", "num_envs", "duration_s",
               "seed", "friction", "mass_kg", "policy_dt_s", "config", "wall_time_s", "date_utc", "decoders",
               "summary", "m1", "cases"}
M1 = {"flat_alive_1_5", "flat_speed_ratio_1_4", "rough_alive_1_2", "stand", "obstacle_success_L2_6",
      "bound_high_step_hurdle_gap_L6plus", "flat_cot_1_5"}


def test_the_full_card_is_the_issue_s_case_list_and_the_quick_card_derives_from_it():
    cfg = ScorecardConfig()
    cases = cfg.cases()
    by = {g: [c.case for c in cases if c.group == g] for g in ("flat", "rough", "obstacle", "gait")}
    assert [c.vx_m_s for c in by["flat"]] == [0, 0.5, 1, 2, 3, 4, 5] and {c.gait for c in by["flat"]} == {"auto"}
    assert [(c.terrain, c.level, c.vx_m_s) for c in by["rough"]] == [("rough", 10, 1.0), ("rough", 10, 2.0)]
    types = ["stairs", "stepping_stones", "hurdle", "discrete", "high_step", "gap", "rough"]
    assert [(c.terrain, c.level) for c in by["obstacle"]] == [(t, lv) for t in types for lv in (2, 4, 6, 8, 10)]
    assert {c.vx_m_s for c in by["obstacle"]} == {2.0}
    assert [(c.vx_m_s, c.gait) for c in by["gait"]] == [(v, g) for v in (1, 3, 5) for g in ("auto", "trot", "bound")]
    assert all(c.case.tau_dec_scale == 1.0 for c in cases) and cfg.friction == 0.85
    assert (cfg.num_envs, cfg.duration_s, len(cases)) == (300, 10.0, 53)
    # rough level 10 at 2 m/s is also an obstacle case; the auto gait cases are flat cases
    assert len(distinct_runs(cases)) == 53 - 1 - 3
    q = cfg.quick_card()
    assert (q.num_envs, q.duration_s, q.quick) == (8, 5.0, True) and q.obstacle_levels == (2, 6, 10)
    assert q.flat_speeds_m_s == (0, 1, 2, 3, 4, 5) and q.obstacle_types == cfg.obstacle_types
    assert q.gait_speeds_m_s == (1, 5) and q.gait_modes == cfg.gait_modes
    assert len(q.cases()) == 6 + 2 + 21 + 6 and len(distinct_runs(q.cases())) == 35 - 1 - 2


def test_score_case_against_hand_numbers():
    """2 m/s for 100 steps of 0.01 s: 2 m commanded, success needs >= 1.6 m and alive."""
    run = {"speed_m_s": 2.0, "num_steps": 100, "success_rate": 0.75, "mean_speed_m_s": 1.5, "gait": "auto",
           "agents": {"survived": [1.0, 1.0, 0.0, 1.0], "distance_m": [1.7, 1.5, 1.9, 1.6],
                      "displacement_m": [1.8, 1.5, 2.0, 1.6], "time_survived_s": [1.0, 1.0, 0.5, 1.0]}}
    got = score_case(CardCase("obstacle", EvalCase(2.0, 1.0, terrain="gap", level=2)), run, 0.8, 0.01)
    assert got["success"] == pytest.approx(0.5)  # agents 0 and 3; 1 falls short, 2 died
    assert got["commanded_distance_m"] == pytest.approx(2.0) and got["speed_ratio"] == pytest.approx(0.75)
    assert got["abs_speed_m_s"] == pytest.approx(np.mean([1.8, 1.5, 4.0, 1.6]))
    assert got["alive_share"] == 0.75 and got["name"] == "obstacle gap L2 vx 2"
    stand = {**run, "speed_m_s": 0.0, "mean_speed_m_s": 0.01}
    got = score_case(CardCase("flat", EvalCase(0.0, 1.0)), stand, 0.8, 0.01)
    assert got["speed_ratio"] is None and got["success"] == pytest.approx(0.75)  # alive is success at 0 m/s


def test_summary_and_m1_against_hand_cases():
    def case(group, v, **kw):
        return {"group": group, "speed_m_s": v, "gait": "auto", "level": None, "terrain_type": None,
                "alive_share": 1.0, "speed_ratio": 0.9, "cot_mech": 0.2, "abs_speed_m_s": v, "success": 1.0,
                "bound_fraction": 0.0, **kw}

    cases = [case("flat", 0.0, abs_speed_m_s=0.04, speed_ratio=None), case("flat", 1.0, speed_ratio=0.85),
             case("flat", 4.0, speed_ratio=0.7), case("flat", 5.0, alive_share=0.5, speed_ratio=0.1),
             case("rough", 1.0, level=10, terrain_type="rough"),
             case("obstacle", 2.0, level=2, terrain_type="gap", success=0.9),
             case("obstacle", 2.0, level=6, terrain_type="gap", success=0.3, bound_fraction=0.5),
             case("obstacle", 2.0, level=6, terrain_type="stairs", success=0.6, bound_fraction=0.9),
             case("obstacle", 2.0, level=10, terrain_type="hurdle", success=0.0, bound_fraction=0.2)]
    s, m1 = summarize(cases, 42)
    assert s["flat_alive_min_1_5"] == 0.5 and s["flat_speed_ratio_min_1_4"] == 0.7
    assert s["stand_abs_speed_m_s"] == 0.04 and s["obstacle_success_L2_6"] == pytest.approx(0.6)
    assert s["obstacle_success_L8_10"] == 0.0
    assert s["bound_fraction_high_step_hurdle_gap_L6plus"] == pytest.approx(0.35)  # gap L6 and hurdle L10 only
    assert set(m1) == M1
    assert [m1[k]["pass"] for k in ("flat_alive_1_5", "flat_speed_ratio_1_4", "rough_alive_1_2", "stand",
                                    "obstacle_success_L2_6", "bound_high_step_hurdle_gap_L6plus", "flat_cot_1_5")] \
        == [False, False, True, True, False, True, True]
    assert s["m1_passed"] == 4 and s["line"].startswith("scorecard it=42: flat alive 0.50")
    assert summarize([], None)[1]["stand"]["pass"] is None  # no case, no verdict


def test_cli_runs_every_case_and_writes_every_field(checkpoint, tmp_path, monkeypatch, capsys):
    tiny = replace(ScorecardConfig(), **TINY, quick=True)
    monkeypatch.setattr(ScorecardConfig, "quick_card", lambda self: tiny)
    out = tmp_path / "card"
    assert main(["--task", "scorecard", "--quick", "--checkpoint", str(checkpoint), "--stub-decoders",
                 "--seed", str(SEED), "--out", str(out), "--no-progress"]) == 0
    text = capsys.readouterr().out
    card = json.loads((out / "scorecard.json").read_text())
    assert text.strip().splitlines()[-1] == card["summary"]["line"] and "scorecard it=0:" in text
    # after each run but the last, a partial card went to disk (a deadline's kill keeps it); the final one is whole
    partial = [ln for ln in text.splitlines() if ln.startswith("[scorecard] partial card (")]
    assert tiny.batched and len(partial) == len(CaseBatch.groups(distinct_runs(tiny.cases()), 2)) - 1 == 2
    counts = [int(re.match(r"\[scorecard\] partial card \((\d+) of 7 cases", ln).group(1)) for ln in partial]
    assert counts == sorted(counts) and counts[-1] < 7 and all("not measured" in ln for ln in partial)
    assert card["partial"] is False and card["num_cases"] == len(tiny.cases())
    assert CARD_FIELDS <= set(card) and set(card["m1"]) == M1
    assert card["iteration"] == 1 and card["last_iteration"] == 0 and card["num_envs"] == 2
    assert card["friction"] == pytest.approx(0.85) and len(card["policy_sha256"]) == 64
    names = [c.name for c in tiny.cases()]
    assert [c["name"] for c in card["cases"]] == names and len(names) == 2 + 1 + 1 + 3
    for c in card["cases"]:
        assert CASE_FIELDS <= set(c), CASE_FIELDS - set(c)
        a = {k: np.array(v) for k, v in c["agents"].items()}
        assert c["num_steps"] == 40 and a["survived"].shape == (2,)
        assert c["alive_share"] == pytest.approx(a["survived"].mean())
        reached = a["distance_m"] >= 0.8 * c["speed_m_s"] * 0.4 if c["speed_m_s"] > 0 else True
        assert c["success"] == pytest.approx(np.mean((a["survived"] > 0) & reached))
        if c["gait"] in ("trot", "bound") and a["alive_steps"].sum() > 0:  # the forced gait is what ran
            assert c["bound_fraction"] == (1.0 if c["gait"] == "bound" else 0.0)
            assert np.array_equal(a["bound_steps"], a["alive_steps"] * (c["gait"] == "bound"))
    rows = list(csv.DictReader((out / "scorecard.csv").open()))
    assert [r["name"] for r in rows] == names and "agents" not in rows[0]
    png = (out / "scorecard.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 30_000


def test_a_standing_policy_scores_zero_speed(checkpoint, tmp_path):
    """A policy whose action is constant: no latent, the stance aux action (PD targets that hold the
    robot up, tests/test_stance_aux.py), forced-trot logit; no decoder torque. At 0 m/s and at 1 m/s the
    robots stay where they were put (only the reset's base velocity noise moves them a few cm)."""
    from apt_warp.eval.rollout import load_policy, make_eval_env
    from apt_warp.layouts import ACTION
    from apt_warp.sim import SimConfig
    from apt_warp.sim.stance import stance_aux_action
    from apt_warp.tasks.scorecard import run_scorecard
    from apt_warp.tvae.frozen import FrozenDecoders
    from robots import load_robot_spec

    sim = SimConfig()
    aux = torch.as_tensor(stance_aux_action(load_robot_spec(), sim.kp_Nm_per_rad, sim.a_scale_rad), dtype=torch.float32)
    want = torch.zeros(ACTION.dim)
    want[ACTION["aux"]], want[ACTION["gait_logit"]] = aux, -8.0
    payload = torch.load(checkpoint, weights_only=True)
    payload["actor_state_dict"]["mlp.6.weight"].zero_()
    payload["actor_state_dict"]["mlp.6.bias"].copy_(want)
    still = tmp_path / "model_0.pt"
    torch.save(payload, still)
    decoders = FrozenDecoders.random_init(device="cpu", seed=SEED)
    cfg = replace(ScorecardConfig(), flat_speeds_m_s=(0.0, 1.0), rough_speeds_m_s=(), obstacle_types=(),
                  gait_speeds_m_s=(), tau_dec_scale=0.0, num_envs=2, duration_s=2.0)
    env = make_eval_env(cfg.cases()[1].case, decoders, num_envs=2, duration_s=0.1, device="cpu", seed=SEED)
    policy, _ = load_policy(still, env, "cpu")
    with torch.no_grad():
        assert torch.allclose(policy(env.get_observations()), want.expand(2, -1), atol=1e-6)  # the stub acts so
    card = run_scorecard(cfg, still, decoders, device="cpu", seed=SEED)
    stand, walk = card["cases"]
    assert stand["alive_share"] == 1.0 and walk["alive_share"] == 1.0
    assert stand["abs_speed_m_s"] < 0.06 and card["m1"]["stand"]["pass"] is True
    assert abs(walk["mean_speed_m_s"]) < 0.06 and walk["speed_ratio"] < 0.06 and walk["success"] == 0.0
    assert stand["tau_dec_abs_mean_Nm"] == 0.0 and stand["bound_fraction"] == 0.0


def test_missing_or_corrupt_checkpoint_is_a_usage_error(tmp_path, capsys):
    rc = main(["--task", "scorecard", "--quick", "--stub-decoders", "--checkpoint", str(tmp_path / "nope.pt"),
               "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and "nope.pt" in err and "--task teacher" in err
    bad = tmp_path / "model_7.pt"
    bad.write_bytes(b"PK\x03\x04 truncated")
    assert main(["--task", "scorecard", "--quick", "--stub-decoders", "--checkpoint", str(bad),
                 "--out", str(tmp_path / "o")]) == 2
    assert "corrupt or truncated" in capsys.readouterr().err
