"""Several eval runs in one env (apt_warp.eval.rollout.CaseBatch): each agent runs its own case, and its
numbers are the ones a run of that case alone gives (worlds do not interact). Reference: run_case, one env
per case, with the initial-state noise off so that both start every robot the same."""

import numpy as np
import pytest
import torch

from apt_warp.cli import main
from apt_warp.eval.rollout import CaseBatch, EvalCase, GaitOverride
from apt_warp.layouts import ACTION
from apt_warp.tasks.eval import run_batch, run_case
from apt_warp.tvae.frozen import FrozenDecoders

torch.set_num_threads(1)
SEED = 0
NOISE_OFF = {"randomization.init_joint_noise_rad": "0.0", "randomization.init_base_vel_noise_m_s": "0.0",
             "randomization.init_yaw_range_rad": "(0.0, 0.0)"}
KEYS = ("survived", "distance_m", "energy_J", "bound_steps", "alive_steps", "displacement_m")


def test_batch_validation_and_grouping():
    flat = [EvalCase(0.0, 1.0), EvalCase(1.0, 1.0, gait="bound")]
    lanes = [EvalCase(2.0, 1.0, terrain=t, level=lv) for t in ("stairs", "gap") for lv in (2, 6)]
    with pytest.raises(ValueError, match="flat plane or on terrain"):
        CaseBatch((flat[0], lanes[0]), 2)
    with pytest.raises(ValueError, match="every \\(type, level\\)"):
        CaseBatch(tuple(lanes[:3]), 2)
    with pytest.raises(ValueError, match="one command"):
        CaseBatch((lanes[0], EvalCase(1.0, 1.0, terrain="gap", level=2)), 2)
    with pytest.raises(ValueError, match="tau_dec"):
        CaseBatch((flat[0], EvalCase(1.0, 0.0)), 2)
    rough_slow = EvalCase(1.0, 1.0, terrain="rough", level=10)
    groups = CaseBatch.groups(flat + lanes + [rough_slow] + lanes[:0], 3)
    assert [g.cases for g in groups] == [tuple(flat), tuple(lanes), (rough_slow,)]
    assert groups[1].types == ("stairs", "gap") and groups[1].levels == (2, 6) and groups[1].num_envs == 12
    partial = CaseBatch.groups(lanes[:3], 3)  # not a full product: one env each
    assert [len(g.cases) for g in partial] == [1, 1, 1]


def test_gait_override_per_agent():
    override = GaitOverride(["auto", "trot", "bound", "auto"], 4, "cpu")
    assert override.mode == "mixed"
    actions = torch.zeros(4, ACTION.dim)
    actions[:, ACTION["gait_logit"]] = 0.3
    logit = override(actions, env=None)[:, ACTION["gait_logit"]].reshape(-1)
    assert torch.equal(logit, torch.tensor([0.3, -8.0, 8.0, 0.3]))
    assert GaitOverride("auto", 4, "cpu")(actions, env=None) is actions
    with pytest.raises(ValueError):
        GaitOverride(["auto", "walk"], 2, "cpu")


def test_flat_batch_matches_one_env_per_case(checkpoint):
    decoders = FrozenDecoders.random_init(device="cpu", seed=SEED)
    cases = (EvalCase(0.0, 1.0), EvalCase(1.0, 1.0, gait="trot"), EvalCase(1.5, 1.0, heading_rad=0.5, gait="bound"))
    kw = dict(duration_s=0.3, device="cpu", seed=SEED, env_changes=NOISE_OFF)
    batched, _ = run_batch(CaseBatch(cases, 2), decoders, checkpoint, **kw)
    for case, run in zip(cases, batched):
        alone, _ = run_case(case, decoders, checkpoint, num_envs=2, **kw)
        assert run["gait"] == case.gait and run["vx_m_s"] == case.vx_m_s
        for k in KEYS:
            np.testing.assert_allclose(run["agents"][k], alone["agents"][k], rtol=1e-4, atol=1e-5, err_msg=k)
        assert run["success_rate"] == alone["success_rate"]
    assert batched[2]["bound_fraction"] == 1.0 and batched[1]["bound_fraction"] == 0.0


def test_lane_batch_puts_each_agent_on_its_case_s_lane(checkpoint):
    from apt_warp.eval.rollout import make_eval_env

    decoders = FrozenDecoders.random_init(device="cpu", seed=SEED)
    cases = tuple(EvalCase(2.0, 1.0, terrain=t, level=lv) for t in ("stairs", "hurdle") for lv in (2, 6))
    batch = CaseBatch(cases, 3)
    env = make_eval_env(batch, decoders, num_envs=batch.num_envs, duration_s=0.2, device="cpu", seed=SEED)
    env_case = batch.env_case(env)
    assert np.bincount(env_case).tolist() == [3, 3, 3, 3]  # envs_per_case agents per case
    lanes = env.terrain.lanes
    lane = env.curriculum.env_lane.cpu().numpy()
    tc = env.cfg.terrain
    for i, k in enumerate(env_case):  # the lane an agent stands on is of its case's type and level
        assert tc.types[lanes.column[lane[i]]] == cases[k].terrain
        assert lanes.level[lane[i]] == tc.num_flat_levels + cases[k].level - 1
    spawn = env.sim.base_pos_w[:, :2].cpu().numpy()
    np.testing.assert_allclose(spawn, env.curriculum.origins().cpu().numpy()[:, :2], atol=0.05)
    runs, _ = run_batch(batch, decoders, checkpoint, duration_s=0.2, device="cpu", seed=SEED)
    assert [r["terrain"] for r in runs] == [c.terrain_label for c in cases]
    assert all(r["agents"]["survived"].shape == (3,) for r in runs)


def test_scorecard_cli_batched_builds_three_envs(checkpoint, tmp_path, monkeypatch):
    import json
    from dataclasses import replace

    from apt_warp.eval.scorecard import ScorecardConfig

    tiny = replace(ScorecardConfig(), flat_speeds_m_s=(0.0, 1.0), rough_speeds_m_s=(1.0,), obstacle_types=("gap",),
                   obstacle_levels=(2,), gait_speeds_m_s=(1.0,), num_envs=2, duration_s=0.2, quick=True, batched=False)
    monkeypatch.setattr(ScorecardConfig, "quick_card", lambda self: tiny)
    for flag, built in (("--batched", 3), ("--per-case", 6)):
        out = tmp_path / flag.strip("-")
        assert main(["--task", "scorecard", "--quick", flag, "--checkpoint", str(checkpoint), "--stub-decoders",
                     "--seed", str(SEED), "--out", str(out), "--no-progress"]) == 0
        card = json.loads((out / "scorecard.json").read_text())
        assert card["num_envs_built"] == built and card["config"]["batched"] == (flag == "--batched")
        assert [c["name"] for c in card["cases"]] == [c.name for c in tiny.cases()]
