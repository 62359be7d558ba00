"""``train.py --task teacher``: registration, table S4 preset, decoder errors, a fake-env run and resume."""

import argparse
import json

import pytest
import torch

from apt_warp.cli import main
from apt_warp.rl.checkpoint import read_checkpoint
from apt_warp.tasks.registry import get_task
from apt_warp.tvae.frozen import FrozenDecoders

torch.set_num_threads(1)


def test_task_is_registered_as_the_third_stage():
    task = get_task("teacher")
    assert task.order == 30 and set(task.presets) == {"default", "paper", "paper-literal"}


def test_paper_preset_is_table_s4():
    from apt_warp.rl.config import teacher_config

    p = teacher_config("paper")
    assert p.num_envs * p.num_steps_per_env == 204_800  # S4 batch size
    assert p.num_envs * p.num_steps_per_env // p.num_mini_batches == 40_960  # S4 mini-batch size
    assert (p.num_steps_per_env, p.learning_rate, p.schedule, p.desired_kl, p.gamma, p.lam, p.clip_param,
            p.num_learning_epochs) == (50, 3e-4, "adaptive", 0.008, 0.99, 0.95, 0.2, 5)
    assert (p.entropy_coef_latent, p.entropy_coef_aux, p.entropy_coef_gait) == (1e-3, 1e-3, 0.0)
    assert (p.mean_reg_coef_aux, p.mean_reg_coef_gait, p.latent_kl_coef) == (1e-5, 5e-4, 2.5e-6)
    alg = p.train_cfg()["algorithm"]
    assert (alg["learning_rate"], alg["desired_kl"], alg["num_mini_batches"], alg["clip_param"]) == (3e-4, 0.008, 5, 0.2)
    d = teacher_config("default")
    assert (d.num_envs, d.num_steps_per_env) == (16, 24) and d.max_iterations <= 5


def test_flags_reach_the_config():
    from apt_warp.tasks.teacher import make_config

    args = argparse.Namespace(preset="paper", num_envs=64, max_iterations=7, curriculum="full", flat_iterations=3,
                              save_interval=9, matmul_precision="high", set=["teacher.learning_rate=1e-4"])
    cfg = make_config(args)
    assert cfg.matmul_precision == "high" and cfg.learning_rate == 1e-4
    assert (cfg.num_envs, cfg.max_iterations, cfg.curriculum, cfg.flat_iterations, cfg.save_interval) == (64, 7, "full", 3, 9)


def test_reward_flags_reach_the_env():
    from apt_warp.tasks.teacher import make_config, make_env

    args = argparse.Namespace(preset="default", num_envs=2, max_iterations=1, curriculum=None, flat_iterations=None,
                              save_interval=None, reward_composition="sum", exp_temperature=None, penalty_curriculum=0.5,
                              seed=0, env_preset=None, fake_env=False, vx_curriculum_start=0.8,
                              additive_reward_terms=["gait_diversity"])
    cfg = make_config(args)
    env = make_env(args, cfg, FrozenDecoders.random_init(seed=0), "cpu")
    r = env.cfg.rewards
    assert (r.composition, r.exp_temperature_per_s, r.penalty_curriculum_init) == ("sum", 25.0, 0.5)
    assert r.additive_terms == ("gait_diversity",)
    c = env.cfg.commands
    assert c.vx_curriculum and c.vx_curriculum_init_max_m_s == 0.8 and env.commands.vx_max == 0.8


def test_bad_reward_flags_are_usage_errors(capsys):
    assert main(["--task", "teacher", "--fake-env", "--stub-decoders", "--penalty-curriculum", "0"]) == 2
    assert main(["--task", "teacher", "--fake-env", "--stub-decoders", "--additive-reward-terms", "speed"]) == 2
    from apt_warp.rl.config import teacher_config

    with pytest.raises(ValueError, match="matmul_precision"):
        teacher_config("default", matmul_precision="low")
    assert "penalty_curriculum" in capsys.readouterr().err
    assert main(["--task", "teacher", "--fake-env", "--stub-decoders", "--vx-curriculum-start", "9"]) == 2
    assert "vx_curriculum_init_max_m_s" in capsys.readouterr().err


def test_init_terrain_level_spreads_new_envs_over_the_course(capsys):
    from apt_warp.tasks.teacher import make_config, make_env

    args = argparse.Namespace(preset="default", num_envs=32, max_iterations=1, curriculum="full", seed=0,
                              env_preset="obstacles", fake_env=False, init_terrain_level=4)
    env = make_env(args, make_config(args), FrozenDecoders.random_init(seed=0), "cpu")
    assert set(env.curriculum.env_level.tolist()) == set(range(5))
    # the staged schedule would hold them on the flat levels first: say so
    args.curriculum, args.num_envs = "staged", 2
    make_env(args, make_config(args), FrozenDecoders.random_init(seed=0), "cpu")
    assert "no effect until then" in capsys.readouterr().out


def test_a_warm_start_goes_on_from_the_curricula_of_its_policy_file(tmp_path, capsys):
    """The policy file keeps the checkpoint's envs per (type, level) (counted here with numpy) and the vx
    top; a warm start on the same course deals each type's envs onto those levels and starts the vx range
    at that top. With --init-terrain-level / --vx-curriculum-start, or on another course, the run starts
    them as a new one does."""
    import numpy as np

    from apt_warp.rl.checkpoint import FORMAT, write_policy_file
    from apt_warp.tasks.teacher import checkpoint_curricula, make_config, make_env, make_env_config

    types = ("flat", "stairs", "stepping_stones", "rough", "hurdle", "discrete", "high_step", "gap")
    n = 32
    rng = np.random.default_rng(0)
    env_type, env_level = np.arange(n) % len(types), rng.integers(0, 12, n)
    ck = {"format": FORMAT, "iteration": 7, "actor_state_dict": {},
          "teacher_cfg": {"env_cfg": {"terrain": {"types": types}}},
          "env_state": {"curriculum": {"env_type": torch.as_tensor(env_type), "env_level": torch.as_tensor(env_level),
                                       "env_replica": torch.zeros(n, dtype=torch.long), "num_types": len(types),
                                       "num_levels": 12, "replicas": 1},
                        "commands": {"vx_max": torch.tensor(5.5)}}}
    torch.save(ck, tmp_path / "model_7.pt")
    policy = write_policy_file(tmp_path / "model_7.pt", tmp_path / "policy.pt")
    want = [np.bincount(env_level[env_type == t], minlength=12).tolist() for t in range(len(types))]
    record = checkpoint_curricula(policy)
    assert record == {"terrain_levels": {"types": list(types), "counts": want}, "vx_max_m_s": 5.5}
    assert "env_state" not in read_checkpoint(policy)

    args = argparse.Namespace(preset="default", num_envs=n, max_iterations=1, curriculum="full", seed=0,
                              env_preset="obstacles", fake_env=False, vx_curriculum=True)
    cfg = make_config(args)
    env_cfg = make_env_config(args, cfg, "cpu", warm_curricula=record)
    out = capsys.readouterr().out
    assert "terrain levels go on from the policy file" in out and "top goes on from the policy file (5.5 m/s)" in out
    assert env_cfg.commands.vx_curriculum_init_max_m_s == 5.5
    env = make_env(args, cfg, FrozenDecoders.random_init(seed=0), "cpu", env_cfg=env_cfg)
    got_type, got_level = env.curriculum.env_type.numpy(), env.curriculum.env_level.numpy()
    assert [np.bincount(got_level[got_type == t], minlength=12).tolist() for t in range(len(types))] == want
    assert float(env.commands.vx_max) == 5.5
    # a --set of the promotion rule keeps the warm start's levels; one that places envs does not
    args.set = ["env.curriculum.promote_distance_m=13.9"]
    ruled = make_env_config(args, cfg, "cpu", warm_curricula=record)
    assert ruled.curriculum.promote_distance_m == 13.9 and ruled.curriculum.init_level_shares is not None
    args.set = ["env.curriculum.init_max_level=3"]
    placed = make_env_config(args, cfg, "cpu", warm_curricula=record)
    assert placed.curriculum.init_max_level == 3 and placed.curriculum.init_level_shares is None
    args.set = []
    capsys.readouterr()
    args.init_terrain_level, args.vx_curriculum_start = 2, 1.0
    given = make_env_config(args, cfg, "cpu", warm_curricula=record)
    assert given.curriculum.init_level_shares is None and given.commands.vx_curriculum_init_max_m_s == 1.0
    out = capsys.readouterr().out
    assert "terrain levels are not used" in out and "vx top (5.5 m/s) is not used" in out
    args.init_terrain_level = args.vx_curriculum_start = None
    other = {"terrain_levels": {"types": ["flat", "gap"], "counts": [[1] * 12, [1] * 12]}}
    assert make_env_config(args, cfg, "cpu", warm_curricula=other).curriculum is None  # the preset's default
    assert "for another course" in capsys.readouterr().out


def test_a_warm_start_goes_on_under_the_curriculum_rule_of_its_run_unless_the_command_sets_it(capsys):
    """The rule's fields (promote distance, demotion) of the policy file's run (its recorded
    env_cfg["curriculum"]) carry over with a note; a --set of one keeps the command's value for that one; a file
    without the record, or whose rule is today's, changes nothing."""
    from apt_warp.tasks.teacher import make_config, make_env_config
    from terrains.curriculum import CurriculumConfig

    args = argparse.Namespace(preset="default", num_envs=8, max_iterations=1, curriculum="full", seed=0,
                              env_preset="obstacles", fake_env=False, set=[])
    cfg = make_config(args)
    base = make_env_config(args, cfg, "cpu").curriculum  # None: the defaults
    assert base is None or base == CurriculumConfig()
    base = CurriculumConfig()
    rule = {"promote_distance_m": 13.9, "demote_ratio": 0.5, "demote_over_full_episode": True, "init_max_level": 5}
    got = make_env_config(args, cfg, "cpu", warm_rule=rule).curriculum
    assert (got.promote_distance_m, got.demote_over_full_episode, got.demote_ratio) == (13.9, True, 0.5)
    assert got.init_max_level == base.init_max_level  # placement is not the rule's
    assert "curriculum rule goes on from the policy file (promote_distance_m=13.9, demote_over_full_episode=True" in \
        capsys.readouterr().out
    args.set = ["env.curriculum.demote_over_full_episode=false"]
    got = make_env_config(args, cfg, "cpu", warm_rule=rule).curriculum
    assert (got.promote_distance_m, got.demote_over_full_episode) == (13.9, False)
    assert "(promote_distance_m=13.9;" in capsys.readouterr().out
    args.set = []
    for same in (None, {}, {"promote_distance_m": None}):
        assert make_env_config(args, cfg, "cpu", warm_rule=same).curriculum in (None, base)
    assert "curriculum rule" not in capsys.readouterr().out


def test_bad_init_terrain_level_is_a_usage_error(capsys):
    base = ["--task", "teacher", "--stub-decoders", "--num-envs", "2", "--curriculum", "full"]
    assert main([*base, "--init-terrain-level", "3"]) == 2  # the default env preset is a flat plane
    assert "no terrain" in capsys.readouterr().err
    assert main([*base, "--env-preset", "obstacles", "--init-terrain-level", "12"]) == 2
    assert "0..11" in capsys.readouterr().err


def test_missing_decoders_name_the_task_that_makes_them(tmp_path, capsys):
    rc = main(["--task", "teacher", "--fake-env", "--decoders", str(tmp_path / "nope.pt"), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and "--task tvae" in err and "nope.pt" in err and "--stub-decoders" in err


def test_fake_env_run_writes_checkpoints_and_resumes(tmp_path, capsys):
    out = tmp_path / "teacher"
    common = ["--task", "teacher", "--fake-env", "--stub-decoders", "--num-envs", "4", "--out", str(out)]
    assert main([*common, "--max-iterations", "1"]) == 0
    assert (out / "model_0.pt").is_file() and (out / "teacher_config.json").is_file()
    assert (out / "training_curves.png").is_file()
    assert read_checkpoint(out / "model_0.pt")["iteration"] == 1
    capsys.readouterr()
    assert main([*common, "--max-iterations", "2", "--resume", str(out)]) == 0
    text = capsys.readouterr().out
    assert "resumed" in text and "1 of 2 iterations to go" in text
    ck = read_checkpoint(out / "model_1.pt")
    assert ck["iteration"] == 2 and ck["env_state"]["training_iteration"] == 2
    summary = json.loads((out / "training_summary.json").read_text())  # of the resumed process: iteration 1 only
    assert summary["iterations_this_run"] == 1 and summary["first_iteration"] == 1
    assert summary["samples_this_run"] == 4 * summary["num_steps_per_env"]
    assert summary["completed_iterations"] == 2 and summary["per_iteration"][0]["collect_s"] > 0


def test_the_summary_times_the_whole_loop_and_its_logging_and_checkpoints(tmp_path):
    out = tmp_path / "teacher"
    assert main(["--task", "teacher", "--fake-env", "--stub-decoders", "--num-envs", "4", "--out", str(out),
                 "--max-iterations", "3", "--save-interval", "1", "--no-plots"]) == 0
    summary = json.loads((out / "training_summary.json").read_text())
    rows = summary["per_iteration"]
    assert [r["iteration"] for r in rows] == [0, 1, 2]
    assert all("log_s" in r and "save_s" in r for r in rows)  # every iteration logged and, at interval 1, saved
    assert summary["saves"] == 2  # the checkpoints between the first and the last clock reading
    wall = rows[-1]["at_s"] - rows[0]["at_s"]
    timed = sum(r["collect_s"] + r["learn_s"] for r in rows[1:])
    assert wall >= timed + sum(r["log_s"] + r["save_s"] for r in rows[:-1])
    assert summary["samples_per_s_wall"] <= summary["samples_per_s_end_to_end_after_first"]


def test_corrupt_resume_is_a_usage_error(tmp_path, capsys):
    bad = tmp_path / "model_3.pt"
    bad.write_bytes(b"PK\x03\x04 truncated")
    rc = main(["--task", "teacher", "--fake-env", "--stub-decoders", "--num-envs", "4", "--out", str(tmp_path / "o"),
               "--resume", str(bad)])
    err = capsys.readouterr().err
    assert rc == 2 and "model_3.pt" in err and "corrupt or truncated" in err


@pytest.mark.parametrize("preset", ["nope"])
def test_unknown_preset_is_refused(preset, capsys):
    assert main(["--task", "teacher", "--fake-env", "--preset", preset]) == 2
    assert "not known to task 'teacher'" in capsys.readouterr().err


def test_time_budget_stops_after_one_iteration_with_a_checkpoint(tmp_path, capsys):
    out = tmp_path / "teacher"
    assert main(["--task", "teacher", "--fake-env", "--stub-decoders", "--num-envs", "4", "--out", str(out),
                 "--max-iterations", "5", "--save-interval", "100", "--time-budget-min", "1e-6"]) == 0
    assert "time budget reached after iteration 0" in capsys.readouterr().out
    assert sorted(p.name for p in out.glob("model_*.pt")) == ["model_0.pt"]
    assert read_checkpoint(out / "model_0.pt")["iteration"] == 1
    assert json.loads((out / "training_summary.json").read_text())["iterations_this_run"] == 1
    assert main(["--task", "teacher", "--fake-env", "--stub-decoders", "--time-budget-min", "0"]) == 2


def test_stop_by_is_a_wall_clock_deadline_counted_after_the_set_up(tmp_path, capsys):
    import argparse

    from apt_warp.tasks.teacher import time_budget_s

    ns = argparse.Namespace
    assert time_budget_s(ns(time_budget_min=None, stop_by=None)) is None
    assert time_budget_s(ns(time_budget_min=2.0, stop_by=1000.0), now_s=900.0) == 100.0  # the smaller
    assert time_budget_s(ns(time_budget_min=1.0, stop_by=1000.0), now_s=900.0) == 60.0
    assert time_budget_s(ns(time_budget_min=None, stop_by=1000.0), now_s=1010.0) == 0.0  # past: one iteration
    assert "passed 10 s ago" in capsys.readouterr().out
    out = tmp_path / "teacher"
    assert main(["--task", "teacher", "--fake-env", "--stub-decoders", "--num-envs", "4", "--out", str(out),
                 "--max-iterations", "5", "--save-interval", "100", "--stop-by", "1"]) == 0  # 1970: long past
    assert "time budget reached after iteration 0" in capsys.readouterr().out
    assert sorted(p.name for p in out.glob("model_*.pt")) == ["model_0.pt"]


def test_policy_file_exports_the_same_actor_and_cannot_resume(tmp_path, capsys):
    from apt_warp.export.policy_io import load_actor
    from apt_warp.rl.checkpoint import write_policy_file

    out = tmp_path / "teacher"
    common = ["--task", "teacher", "--fake-env", "--stub-decoders", "--num-envs", "4", "--out", str(out)]
    assert main([*common, "--max-iterations", "1"]) == 0
    policy = write_policy_file(out, tmp_path / "policy.pt")
    assert policy.stat().st_size < (out / "model_0.pt").stat().st_size / 2
    full, _ = load_actor(out / "model_0.pt")
    slim, info = load_actor(policy)
    x = torch.randn(3, 171), torch.randn(3, 255)
    assert info["iteration"] == 1 and torch.equal(full(*x), slim(*x))
    capsys.readouterr()
    assert main([*common, "--max-iterations", "2", "--resume", str(policy)]) == 2
    assert "optimizer_state_dict missing" in capsys.readouterr().err


def test_checkpoint_decoders_are_used_and_another_file_is_refused(tmp_path):
    import hashlib

    from apt_warp.usage import UsageError
    from apt_warp.tvae.source import match_checkpoint_decoders

    trained, other = tmp_path / "trained.pt", tmp_path / "other.pt"
    trained.write_bytes(b"decoders the teacher saw")
    other.write_bytes(b"retrained decoders")
    cfg = {"decoders": str(trained), "decoders_sha256": hashlib.sha256(trained.read_bytes()).hexdigest()}

    args = argparse.Namespace(decoders=None, stub_decoders=False)
    match_checkpoint_decoders(args, cfg, "ckpt.pt")
    assert args.decoders == str(trained)  # no --decoders: the teacher's own

    args = argparse.Namespace(decoders=str(other), stub_decoders=False)
    with pytest.raises(UsageError, match="trained with the decoders"):
        match_checkpoint_decoders(args, cfg, "ckpt.pt")

    moved = tmp_path / "moved.pt"  # same bytes elsewhere (another checkout): accepted
    moved.write_bytes(trained.read_bytes())
    args = argparse.Namespace(decoders=str(moved), stub_decoders=False)
    match_checkpoint_decoders(args, cfg, "ckpt.pt")

    args = argparse.Namespace(decoders=None, stub_decoders=False)
    with pytest.raises(UsageError, match="--stub-decoders --seed 3"):
        match_checkpoint_decoders(args, {"decoders": "stub:3", "decoders_sha256": None}, "ckpt.pt")
    args = argparse.Namespace(decoders=None, stub_decoders=True)
    match_checkpoint_decoders(args, {"decoders": "stub:3"}, "ckpt.pt")  # as asked
    args = argparse.Namespace(decoders=str(other), stub_decoders=False)
    match_checkpoint_decoders(args, {"decoders": "/gone/apt_module.pt"}, "ckpt.pt")  # no record: as before
    assert args.decoders == str(other)


def test_init_policy_copies_the_actor_weights_but_keeps_the_configured_std(tmp_path):
    from apt_warp.usage import UsageError
    from apt_warp.export.policy_io import build_actor
    from apt_warp.rl.config import teacher_config
    from apt_warp.tasks.teacher import load_init_policy

    out = tmp_path / "teacher"
    assert main(["--task", "teacher", "--fake-env", "--stub-decoders", "--num-envs", "4", "--out", str(out),
                 "--max-iterations", "1"]) == 0
    saved = read_checkpoint(out / "model_0.pt")["actor_state_dict"]
    torch.manual_seed(7)
    actor = build_actor(teacher_config("default", init_var_latent=0.04, init_var_aux=0.09).train_cfg())
    log_std_before = actor.state_dict()["distribution.log_std_param"].clone()
    load_init_policy(actor, str(out / "model_0.pt"))
    state = actor.state_dict()
    for k, v in saved.items():
        if not k.startswith("distribution."):
            assert torch.equal(state[k], v), k
    assert torch.equal(state["distribution.log_std_param"], log_std_before)
    # the configured variances, not the file's (1 and 1)
    assert torch.allclose(torch.exp(2 * log_std_before[:16]), torch.full((16,), 0.04))
    assert torch.allclose(torch.exp(2 * log_std_before[16:28]), torch.full((12,), 0.09))
    other = build_actor(teacher_config("default", actor_hidden_dims=(64, 32)).train_cfg())
    with pytest.raises(UsageError, match="does not fit this actor"):
        load_init_policy(other, str(out / "model_0.pt"))
    with pytest.raises(UsageError, match="--init-policy"):
        load_init_policy(actor, str(tmp_path / "missing.pt"))
    with pytest.raises(ValueError, match="init_var"):
        teacher_config("default", init_var_aux=0.0)


def test_reset_gait_std_restores_the_initial_gait_std_on_a_warm_start(tmp_path, capsys):
    import math

    from apt_warp.layouts import ACTION

    a, b = tmp_path / "a", tmp_path / "b"
    common = ["--task", "teacher", "--fake-env", "--stub-decoders", "--num-envs", "4"]
    assert main([*common, "--out", str(a), "--max-iterations", "1"]) == 0
    ck = read_checkpoint(a / "model_0.pt")
    log_std = ck["actor_state_dict"]["distribution.log_std_param"]
    log_std[ACTION["gait_logit"]] = math.log(0.2)  # a collapsed gait std
    torch.save(ck, tmp_path / "collapsed.pt")
    capsys.readouterr()
    assert main([*common, "--out", str(b), "--max-iterations", "2", "--warm-start", str(tmp_path / "collapsed.pt"),
                 "--reset-gait-std"]) == 0
    assert "gait-logit std 0.200 -> 1.414" in capsys.readouterr().out
    out = read_checkpoint(b / "model_1.pt")["actor_state_dict"]["distribution.log_std_param"]
    # one PPO update later: near the paper's initial log-std 0.5 log 2, the other components near their own
    assert out[ACTION["gait_logit"]].item() == pytest.approx(0.5 * math.log(2.0), abs=0.05)
    others = torch.ones(ACTION.dim, dtype=torch.bool)
    others[ACTION["gait_logit"]] = False
    assert torch.allclose(out[others], log_std[others], atol=0.05)
    # without a warm start the flag is a usage error
    assert main([*common, "--out", str(tmp_path / "c"), "--max-iterations", "1", "--reset-gait-std"]) == 2
    assert "reset_gait_std applies to a warm start" in capsys.readouterr().err


def test_warm_start_brings_models_lr_and_iteration_into_a_fresh_run(tmp_path, capsys):
    from apt_warp.rl.checkpoint import write_policy_file
    from apt_warp.rl.config import teacher_config
    from apt_warp.rl.fake_env import FakeAptEnv, FakeEnvConfig
    from apt_warp.rl.runner import AptRunner

    a, b = tmp_path / "a", tmp_path / "b"
    common = ["--task", "teacher", "--fake-env", "--stub-decoders"]
    assert main([*common, "--num-envs", "4", "--out", str(a), "--max-iterations", "2"]) == 0
    policy = write_policy_file(a, tmp_path / "policy.pt")  # no optimiser, env state or RNG: no --resume
    src = read_checkpoint(policy)
    # another number of envs, as on another machine: the models and the schedules carry over
    env = FakeAptEnv(FakeEnvConfig(num_envs=6, seed=1), decoders=FrozenDecoders.random_init(device="cpu", seed=0))
    runner = AptRunner(env, teacher_config("default", num_envs=6).train_cfg(), log_dir=None, device="cpu")
    assert runner.warm_start(str(policy)) == 2 and runner.completed_iterations == 2
    for name, model in (("actor", runner.alg._raw_actor), ("critic", runner.alg._raw_critic)):
        state = model.state_dict()
        assert set(state) == set(src[f"{name}_state_dict"])
        for k, v in src[f"{name}_state_dict"].items():  # the learned std included
            assert torch.equal(state[k], v), (name, k)
    assert runner.alg.learning_rate == src["learning_rate"]
    assert all(g["lr"] == src["learning_rate"] for g in runner.alg.optimizer.param_groups)

    capsys.readouterr()
    assert main([*common, "--num-envs", "6", "--out", str(b), "--max-iterations", "3", "--warm-start", str(policy)]) == 0
    text = capsys.readouterr().out
    assert "warm start" in text and "at iteration 2" in text and "1 of 3 iterations to go" in text
    ck = read_checkpoint(b / "model_2.pt")
    assert ck["iteration"] == 3 and ck["env_state"]["training_iteration"] == 3
    # --max-iterations is the run's total: a warm start already past it trains nothing and says so
    c = tmp_path / "c"
    assert main([*common, "--out", str(c), "--max-iterations", "1", "--warm-start", str(policy)]) == 0
    text = capsys.readouterr().out
    assert "0 of 1 iterations to go" in text and "is at iteration 2" in text and "more than 2" in text
    assert not list(c.glob("model_*.pt"))

    assert main([*common, "--out", str(b), "--warm-start", str(policy), "--resume", str(b)]) == 2
    assert "--resume continues a run exactly" in capsys.readouterr().err
    assert main([*common, "--out", str(b), "--warm-start", str(policy), "--init-policy", str(policy)]) == 2
    assert "exclude each other" in capsys.readouterr().err
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"PK\x03\x04 truncated")
    assert main([*common, "--out", str(b), "--warm-start", str(bad)]) == 2
    assert "bad.pt" in capsys.readouterr().err


def test_schedule_iterations_sets_the_s3_gait_coefficients_in_the_env():
    """S3: c_gd = 1 - it/N, c_gc = (1 - it/N) + it/(3N), held at (0, 1/3) past N; the env's per-term
    scale is weight x coefficient x policy dt (S3 weights -15 and -0.15, dt 0.01 s)."""
    from apt_warp.rl.config import PAPER_SCHEDULE_ITERATIONS, teacher_config
    from apt_warp.tasks.teacher import make_config, make_env
    from kernels.rewards import TERM_INDEX

    assert teacher_config("paper").schedule_iterations == 5000 and PAPER_SCHEDULE_ITERATIONS == 50_000
    n = 400
    args = argparse.Namespace(preset="paper", num_envs=1, schedule_iterations=n, seed=0, env_preset="default",
                              fake_env=False)
    env = make_env(args, make_config(args), FrozenDecoders.random_init(seed=0), "cpu")
    assert env.cfg.rewards.gait_schedule_iterations == n
    for it, c_gd, c_gc in [(0, 1.0, 1.0), (n // 2, 0.5, 0.5 + 1 / 6), (n, 0.0, 1 / 3), (2 * n, 0.0, 1 / 3)]:
        env.set_training_iteration(it)
        assert env.gait_coefficients() == pytest.approx((c_gd, c_gc), abs=1e-12), it
        scale = env._term_scale
        assert float(scale[TERM_INDEX["gait_diversity"]]) == pytest.approx(-15.0 * c_gd * 0.01, rel=1e-6, abs=1e-9), it
        assert float(scale[TERM_INDEX["gait_change"]]) == pytest.approx(-0.15 * c_gc * 0.01, rel=1e-6, abs=1e-9), it
    with pytest.raises(ValueError, match="schedule_iterations"):
        teacher_config("default", schedule_iterations=0)


def test_resume_and_warm_start_keep_the_checkpoints_schedule_unless_the_flag_overrides_it(tmp_path, capsys):
    a, b, c, d = (tmp_path / x for x in "abcd")
    common = ["--task", "teacher", "--fake-env", "--stub-decoders", "--num-envs", "4"]
    recorded = lambda run, it: read_checkpoint(run / f"model_{it}.pt")["teacher_cfg"]["schedule_iterations"]  # noqa: E731
    assert main([*common, "--out", str(a), "--max-iterations", "1", "--schedule-iterations", "300"]) == 0
    assert recorded(a, 0) == 300
    assert main([*common, "--out", str(a), "--max-iterations", "2", "--resume", str(a)]) == 0
    assert recorded(a, 1) == 300 and json.loads((a / "teacher_config.json").read_text())["schedule_iterations"] == 300
    capsys.readouterr()
    assert main([*common, "--out", str(b), "--max-iterations", "3", "--warm-start", str(a)]) == 0
    assert recorded(b, 2) == 300 and "keeping its S3 schedule length of 300" in capsys.readouterr().out
    assert main([*common, "--out", str(c), "--max-iterations", "3", "--warm-start", str(a),
                 "--schedule-iterations", "700"]) == 0
    assert recorded(c, 2) == 700 and "--schedule-iterations 700 replaces the 300" in capsys.readouterr().out
    # a checkpoint from before the setting ran S3's 50,000, and keeps it
    old = read_checkpoint(a / "model_1.pt")
    del old["teacher_cfg"]["schedule_iterations"]
    torch.save(old, tmp_path / "old.pt")
    assert main([*common, "--out", str(d), "--max-iterations", "3", "--warm-start", str(tmp_path / "old.pt")]) == 0
    assert recorded(d, 2) == 50_000 and "predates the setting" in capsys.readouterr().out


def test_paper_literal_preset_has_the_tables_values_and_paper_lists_its_departures(tmp_path, capsys):
    from apt_warp.rl.config import paper_departures, teacher_config

    # the paper as written (S3 weights summed, vx in -1..7 m/s from the start, no flat-first stage,
    # S3's epoch / 50000 gait schedules), set down here by hand as the reference
    from apt_warp.tasks.teacher import make_env_config

    def env_of(preset, *sets):
        args = argparse.Namespace(preset=preset, seed=0, set=list(sets))
        return make_env_config(args, teacher_config(preset), "cpu")

    lit, lit_env = teacher_config("paper-literal"), env_of("paper-literal")
    assert (lit_env.rewards.composition, lit_env.commands.vx_curriculum, lit.curriculum, lit.schedule_iterations) \
        == ("sum", False, "full", 50_000)
    assert lit_env.rewards.gait_schedule_iterations == 50_000
    assert paper_departures(lit, lit_env) == []
    assert (lit.num_envs, lit.num_steps_per_env) == (4096, 50)  # otherwise the paper preset (S4)
    names = [d["setting"] for d in paper_departures(teacher_config("paper"), env_of("paper"))]
    assert sorted(names) == ["curriculum", "env.commands.vx_curriculum", "env.rewards.composition", "schedule_iterations"]
    # a --set that sets the paper's value removes its row
    names = [d["setting"] for d in paper_departures(teacher_config("paper"), env_of("paper", "env.rewards.composition=sum"))]
    assert "env.rewards.composition" not in names
    # an S3 weight other than the table's is a departure too
    rows = paper_departures(teacher_config("paper"), env_of("paper", "env.rewards.weights.gait_diversity=-75"))
    assert {"setting": "env.rewards.weights.gait_diversity", "ours": -75.0, "paper": -15.0,
            "why": "set by this command (--set)"} in rows

    # every run prints them at its start
    assert main(["--task", "teacher", "--fake-env", "--stub-decoders", "--max-iterations", "1", "--num-envs", "4",
                 "--out", str(tmp_path / "t")]) == 0
    out = capsys.readouterr().out
    assert "settings depart from the paper's tables" in out and "env.rewards.composition = 'exp' (paper: 'sum')" in out


def test_resume_continues_in_the_recorded_env_and_names_what_a_flag_replaces(tmp_path, capsys):
    """--resume rebuilds the env from the checkpoint's record (a run trained with kp 60 and without the
    motor envelope keeps them, and says so, though today's defaults differ); a teacher flag given on
    the command line replaces its recorded field, with a warning naming it and both values."""
    from apt_warp.env.config import EnvConfig

    out = tmp_path / "teacher"
    common = ["--task", "teacher", "--stub-decoders", "--num-envs", "2", "--seed", "0", "--out", str(out), "--no-plots"]
    assert main([*common, "--max-iterations", "1"]) == 0
    ck = read_checkpoint(out / "model_0.pt")
    ck["teacher_cfg"]["env_cfg"]["sim"].update(kp_Nm_per_rad=60.0, motor_speed_envelope=False)
    ck["teacher_cfg"]["env_cfg"]["rewards"]["additive_terms"] = ["gait_diversity"]  # as --additive-reward-terms
    torch.save(ck, out / "model_0.pt")
    capsys.readouterr()
    assert main([*common, "--max-iterations", "2", "--resume", str(out), "--reward-composition", "clip"]) == 0
    text = capsys.readouterr().out
    assert "keeping its recorded env settings" in text and "sim.kp_Nm_per_rad (recorded 60.0, now 80.0)" in text
    assert "sim.motor_speed_envelope (recorded False, now True)" in text
    assert "warning" in text and "rewards.composition (recorded 'exp', now 'clip')" in text
    assert "reference_init_share" not in text and "nconmax" not in text  # no spurious differences
    teacher = read_checkpoint(out / "model_1.pt")["teacher_cfg"]
    cfg = EnvConfig.from_dict(teacher["env_cfg"])
    assert cfg.sim.kp_Nm_per_rad == 60.0 and cfg.sim.motor_speed_envelope is False
    assert cfg.rewards.composition == "clip"
    assert tuple(cfg.rewards.additive_terms) == ("gait_diversity",)
    # the run directory's resolved config is the env it resumed in
    resolved = json.loads((out / "resolved_config.json").read_text())
    assert EnvConfig.from_dict(resolved["env"]) == cfg
