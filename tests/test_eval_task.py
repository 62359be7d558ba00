"""``train.py --task eval``: registration, errors, held commands, tau_dec scaling, the rollout's
bookkeeping against a recorded trajectory, and an end-to-end run on a 1-iteration teacher checkpoint."""

import json
import math

import numpy as np
import pytest
import torch

from apt_warp.cli import main
from apt_warp.layouts import ACTION
from apt_warp.tasks.registry import get_task
from kernels.terminations import TERMINATION_REASONS

torch.set_num_threads(1)

SEED = 0


@pytest.fixture(scope="module")
def decoders():
    from apt_warp.tvae.frozen import FrozenDecoders

    return FrozenDecoders.random_init(device="cpu", seed=SEED)


def test_task_runs_after_the_teacher_in_task_all():
    from apt_warp.tasks.all import stages

    task = get_task("eval")
    assert task.order == 40 and set(task.presets) == {"default", "paper"}
    names = [t.name for t in stages()]
    assert names.index("eval") > names.index("teacher")


def test_missing_checkpoint_is_a_usage_error(tmp_path, capsys):
    rc = main(["--task", "eval", "--stub-decoders", "--checkpoint", str(tmp_path / "nope.pt"), "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and "nope.pt" in err and "--task teacher" in err


def test_no_checkpoint_in_the_default_directory_is_a_usage_error(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # no artifacts/teacher here
    rc = main(["--task", "eval", "--stub-decoders"])
    err = capsys.readouterr().err
    assert rc == 2 and "artifacts/teacher" in err and "--checkpoint" in err
    (tmp_path / "artifacts" / "teacher").mkdir(parents=True)
    rc = main(["--task", "eval", "--stub-decoders"])
    assert rc == 2 and "no model_<iteration>.pt" in capsys.readouterr().err


def test_corrupt_checkpoint_and_bad_flags_are_usage_errors(tmp_path, capsys):
    bad = tmp_path / "model_7.pt"
    bad.write_bytes(b"PK\x03\x04 truncated")
    rc = main(["--task", "eval", "--stub-decoders", "--num-envs", "1", "--duration", "0.05", "--speeds", "1",
               "--tau-dec-scales", "1", "--checkpoint", str(bad), "--out", str(tmp_path / "o"), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and "model_7.pt" in err and "corrupt or truncated" in err
    assert main(["--task", "eval", "--checkpoint", str(bad), "--speeds", "0"]) == 2
    assert "--speeds" in capsys.readouterr().err
    assert main(["--task", "eval", "--checkpoint", str(bad), "--tau-dec-scales", "-1"]) == 2
    assert main(["--task", "eval", "--checkpoint", str(bad), "--gaits", "auto", "gallop"]) == 2
    assert "--gaits" in capsys.readouterr().err
    assert main(["--task", "eval", "--checkpoint", str(bad), "--terrain", "lava"]) == 2
    assert "--terrain" in capsys.readouterr().err
    assert main(["--task", "eval", "--checkpoint", str(bad), "--terrain", "gap", "--levels", "11"]) == 2
    assert "--levels" in capsys.readouterr().err


def test_terrain_run_puts_every_robot_before_obstacles_of_its_type_and_level(decoders):
    """A terrain case: only lanes of its type at its level (paper level 4 = index 5), long enough for the
    commanded run; the ground along each robot's +x path rises by the level's high step, measured on the
    heightfield (paper range 0 .. 0.9 m over levels 1..10: level 4 is 0.30 m; the rough noise is on top)."""
    from apt_warp.eval.rollout import EvalCase, make_eval_env

    case = EvalCase(vx_m_s=2.0, tau_dec_scale=1.0, terrain="high_step", level=4)
    env = make_eval_env(case, decoders, num_envs=3, duration_s=2.0, device="cpu", seed=SEED)
    tc = env.terrain.config
    assert tc.types == ("high_step",) and tc.levels == (5,) and tc.replicas == 3
    assert env.curriculum.env_level.tolist() == [5, 5, 5]
    assert tc.lane_course_length_m - 0.5 * tc.spawn_length_m >= 1.2 * 2.0 * 2.0
    for x0, y0 in env.sim.base_pos_w[:, :2].tolist():
        xs = np.arange(x0, x0 + tc.section_length_m, tc.resolution_m)
        h = env.terrain.height_at(xs, np.full_like(xs, y0))
        assert h.max() - h[0] == pytest.approx(0.30, abs=0.05)
    with pytest.raises(ValueError, match="levels 1..10"):
        EvalCase(vx_m_s=1.0, tau_dec_scale=1.0, terrain="gap", level=0)
    with pytest.raises(ValueError, match="needs a terrain"):
        EvalCase(vx_m_s=1.0, tau_dec_scale=1.0, level=2)


def test_fixed_command_config_can_only_sample_the_run_command():
    from apt_warp.env import CommandConfig
    from apt_warp.env.commands import CommandSampler
    from apt_warp.eval.rollout import EvalCase, fixed_commands

    for vx in (1.0, 3.0):  # 3 m/s is above fast_vx (its own heading range)
        sampler = CommandSampler(fixed_commands(CommandConfig(), EvalCase(vx, 1.0)), 64, "cpu",
                                 torch.Generator().manual_seed(1))
        sampler.resample(torch.ones(64, dtype=torch.bool))
        assert torch.all(sampler.vel[:, 0] == vx) and torch.all(sampler.vel[:, 1] == 0.0)
        assert torch.all(sampler.heading == 0.0) and not sampler.standing.any()


def test_scaled_decoders_scale_the_env_decoder_torque(decoders):
    from apt_warp.eval.rollout import EvalCase, ScaledDecoders, make_eval_env

    latent = torch.randn(5, 16, generator=torch.Generator().manual_seed(3))
    gait = torch.tensor([0, 1, 1, 0, 1])
    assert torch.allclose(ScaledDecoders(decoders, 0.5)(latent, gait), 0.5 * decoders(latent, gait))
    actions = torch.zeros(2, 29)
    actions[:, :16] = latent[:2]
    tau = {}
    for s in (1.0, 0.5, 0.0):
        env = make_eval_env(EvalCase(2.0, s), decoders, num_envs=2, duration_s=0.1, device="cpu", seed=SEED)
        env.step(actions)
        tau[s] = env.sim.tau_dec.clone()
        # the command is the run's, in the sampler and in what the policy observes
        assert torch.all(env.commands.vel[:, 0] == 2.0) and torch.all(env.b.command[:, 0] == 2.0)
    assert tau[1.0].abs().sum() > 0
    assert torch.allclose(tau[0.5], 0.5 * tau[1.0], atol=1e-6) and torch.all(tau[0.0] == 0)


def test_eval_env_can_drop_the_motor_envelope(decoders):
    """--no-motor-envelope: the eval env's PD kernel gets infinite corner speeds (the peak torque at any
    speed); by default it gets the MJCF's corner speeds."""
    from apt_warp.eval.rollout import EvalCase, make_eval_env

    for envelope in (True, False):
        env = make_eval_env(EvalCase(1.0, 1.0), decoders, num_envs=2, duration_s=0.1, device="cpu", seed=SEED,
                            motor_speed_envelope=envelope)
        corner = env.sim._corner_speed.numpy()
        assert env.cfg.sim.motor_speed_envelope is envelope
        if envelope:
            np.testing.assert_allclose(corner, env.spec.speed_limit_rad_s)
        else:
            assert np.isinf(corner).all()


def test_rollout_matches_a_recorded_trajectory(checkpoint, decoders):
    """The online accumulation (alive mask, terminating step excluded, positions before the reset)
    equals the metrics recomputed from a step-by-step recording of an identical env."""
    from apt_warp.eval.metrics import mechanical_energy_J
    from apt_warp.eval.rollout import EvalCase, hold_commands, load_policy, make_eval_env, rollout
    from apt_warp.rl.checkpoint import read_checkpoint

    case, steps = EvalCase(1.0, 1.0), 150
    env = make_eval_env(case, decoders, num_envs=2, duration_s=steps * 0.01, device="cpu", seed=SEED)
    policy, info = load_policy(checkpoint, env, "cpu")
    saved = read_checkpoint(checkpoint)["actor_state_dict"]
    assert info["iteration"] == 1
    assert all(torch.equal(v, saved[k]) for k, v in policy.state_dict().items())
    obs = env.get_observations()
    with torch.no_grad():
        assert torch.equal(policy(obs), policy(obs))  # deterministic: the action mean
    got = rollout(env, policy, case, steps)

    env = make_eval_env(case, decoders, num_envs=2, duration_s=steps * 0.01, device="cpu", seed=SEED)
    obs = env.get_observations()
    rec = {"tau": [], "qd": [], "done": [], "xy": [], "psi": [], "p_bound": [], "reason": [], "joint": []}
    start = env.sim.base_pos_w[:, :2].clone()
    for _ in range(steps):
        with torch.no_grad():
            a = policy(obs)
            obs, _, done, _ = env.step(a)
        hold_commands(env, case)
        rec["p_bound"].append(1.0 / (1.0 + np.exp(-a[:, ACTION["gait_logit"]].reshape(-1).double().numpy())))
        for k, v in (("tau", env.sim.torque), ("qd", env.sim.qd), ("done", done), ("xy", env.sim.base_pos_w[:, :2]),
                     ("psi", env.b.psi), ("reason", env.termination_reason), ("joint", env.termination_joint)):
            rec[k].append(v.clone().numpy())
    done = np.array(rec["done"])  # [T, N]
    ever = np.cumsum(done, axis=0) > 0
    alive = ~ever
    n_alive = alive.sum(axis=0)
    assert done.any(), "the 1-iteration policy should fall within 1.5 s (exercises the termination path)"
    np.testing.assert_array_equal(got["survived"], ~ever[-1])
    np.testing.assert_array_equal(got["alive_steps"], n_alive)
    np.testing.assert_allclose(got["time_survived_s"], n_alive * 0.01)
    np.testing.assert_allclose(got["energy_J"], mechanical_energy_J(rec["tau"], rec["qd"], 0.01, alive), rtol=1e-5)
    np.testing.assert_allclose(got["bound_steps"], (np.array(rec["psi"]) * alive).sum(axis=0))
    np.testing.assert_allclose(got["bound_prob_steps"], (np.array(rec["p_bound"]) * alive).sum(axis=0), rtol=1e-5)
    xy = np.array(rec["xy"])
    last = np.array([xy[n_alive[i] - 1, i] if n_alive[i] > 0 else start[i].numpy() for i in range(2)])
    np.testing.assert_allclose(got["distance_m"], last[:, 0] - start[:, 0].numpy(), rtol=1e-5, atol=1e-6)
    # the rules that ended each fallen agent are those of its first done step (1.5 s: no time-out)
    first = done.argmax(axis=0)
    want = np.where(ever[-1], np.array(rec["reason"])[first, np.arange(2)], 0)
    np.testing.assert_array_equal(got["end_reason"], want)
    jl = 1 << TERMINATION_REASONS.index("joint_limit")
    joint = np.where(ever[-1] & (want & jl != 0), np.array(rec["joint"])[first, np.arange(2)], -1)
    np.testing.assert_array_equal(got["end_joint"], joint)
    assert (want[ever[-1]] != 0).all()


def test_gait_modes_force_the_decoder_at_the_switch_instants_only(checkpoint, decoders):
    """trot / bound: that decoder at every step; random: a coin per agent at the 2 Hz instants (both
    sides come up), psi constant in between; auto leaves the actions alone; rollout counts the forced
    gait in bound_steps but the policy's own probability in bound_prob_steps."""
    from apt_warp.eval.rollout import EvalCase, GaitOverride, load_policy, make_eval_env, rollout

    n, steps = 4, 160
    for mode in ("trot", "bound", "random"):
        case = EvalCase(1.0, 1.0, gait=mode)
        env = make_eval_env(case, decoders, num_envs=n, duration_s=steps * 0.01, device="cpu", seed=SEED)
        policy, _ = load_policy(checkpoint, env, "cpu")
        override = GaitOverride(mode, n, "cpu", torch.Generator().manual_seed(SEED))
        obs, psi, switch, reset = env.get_observations(), [], [], []
        for _ in range(steps):
            switch.append((env.episode_length_buf % 50 == 0).clone())
            with torch.no_grad():
                obs, _, done, _ = env.step(override(policy(obs), env))
            psi.append(env.b.psi.clone())
            reset.append(done)  # a reset sets psi back to the trot until the episode's first instant
        psi, switch, reset = torch.stack(psi), torch.stack(switch), torch.stack(reset)
        if mode != "random":
            assert torch.all((psi == (1.0 if mode == "bound" else 0.0)) | reset)
        else:
            changed = psi[1:] != psi[:-1]
            assert not torch.any(changed & ~switch[1:] & ~reset[1:] & ~reset[:-1])  # only at switch instants
            drawn = psi[switch]
            assert 0 < drawn.sum() < drawn.numel()  # both gaits drawn
    auto = GaitOverride("auto", n, "cpu")
    a = torch.randn(n, ACTION["gait_logit"].stop)
    assert auto(a, env) is a
    with pytest.raises(ValueError, match="gait"):
        EvalCase(1.0, 1.0, gait="gallop")

    env = make_eval_env(EvalCase(1.0, 1.0, gait="bound"), decoders, num_envs=2, duration_s=1.0, device="cpu", seed=SEED)
    policy, _ = load_policy(checkpoint, env, "cpu")
    got = rollout(env, policy, EvalCase(1.0, 1.0, gait="bound"), 60)
    np.testing.assert_array_equal(got["bound_steps"], got["alive_steps"])
    assert np.all(got["bound_prob_steps"] < got["alive_steps"])  # the policy's own, unforced probability


def test_end_to_end_writes_json_and_png(checkpoint, tmp_path, capsys):
    out = tmp_path / "eval"
    rc = main(["--task", "eval", "--checkpoint", str(checkpoint.parent), "--stub-decoders", "--seed", str(SEED),
               "--num-envs", "2", "--duration", "1", "--speeds", "1", "3", "--tau-dec-scales", "0", "1",
               "--gaits", "auto", "bound", "--out", str(out), "--no-progress"])
    text = capsys.readouterr().out
    assert rc == 0 and "wrote" in text
    res = json.loads((out / "eval.json").read_text())
    png = (out / "eval.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
    assert res["checkpoint"].endswith("model_0.pt") and res["iteration"] == 1
    assert res["friction"] == pytest.approx(0.85) and res["mass_kg"] > 0 and res["num_envs"] == 2
    combos = [(1.0, 0.0), (3.0, 0.0), (1.0, 1.0), (3.0, 1.0)]
    assert [(r["speed_m_s"], r["tau_dec_scale"], r["gait"]) for r in res["runs"]] == \
        [c + ("auto",) for c in combos] + [c + ("bound",) for c in combos]
    assert res["gaits"] == ["auto", "bound"]
    for r in res["runs"]:
        a = {k: np.array(v) for k, v in r["agents"].items()}
        assert r["num_steps"] == 100 and a["survived"].shape == (2,)
        assert r["success_rate"] == pytest.approx(a["survived"].mean())
        d_des = r["speed_m_s"] * a["time_survived_s"]
        ok = d_des > 0
        if ok.any():
            assert r["tracking_score"] == pytest.approx(np.mean(1 - np.abs(d_des - a["distance_m"])[ok] / d_des[ok]))
        e, d = a["energy_J"].sum(), a["distance_m"].sum()
        assert r["inv_cot_mech"] == pytest.approx(res["mass_kg"] * 9.81 * d / e)
        assert (r["cot_mech"] is None) == (d <= 0)
        assert 0.0 <= r["bound_fraction"] <= 1.0
        if r["gait"] == "bound" and a["alive_steps"].sum() > 0:
            assert r["bound_fraction"] == 1.0
        if a["alive_steps"].sum() > 0:
            assert r["bound_probability"] == pytest.approx(a["bound_prob_steps"].sum() / a["alive_steps"].sum())
            assert 0.0 < r["bound_probability"] < 1.0
        assert (r["tau_dec_abs_mean_Nm"] == 0.0) == (r["tau_dec_scale"] == 0.0)
        assert all(math.isfinite(x) for x in a["energy_J"])


def test_end_to_end_on_terrain_lanes_records_each_run_s_lane(checkpoint, tmp_path):
    out = tmp_path / "eval"
    assert main(["--task", "eval", "--checkpoint", str(checkpoint), "--stub-decoders", "--seed", str(SEED),
                 "--num-envs", "2", "--duration", "0.3", "--speeds", "1", "--tau-dec-scales", "1",
                 "--terrain", "gap", "stairs", "--levels", "2", "--out", str(out), "--no-progress"]) == 0
    res = json.loads((out / "eval.json").read_text())
    assert [(r["terrain_type"], r["level"], r["terrain"]) for r in res["runs"]] == \
        [("gap", 2, "gap level 2"), ("stairs", 2, "stairs level 2")]
    assert res["terrain"] == "gap level 2, stairs level 2" and (out / "eval.png").stat().st_size > 20_000
    import csv

    rows = list(csv.DictReader((out / "eval.csv").open()))
    assert [(r["terrain"], r["level"]) for r in rows] == [("gap level 2", "2"), ("stairs level 2", "2")]
    for row, run in zip(rows, res["runs"]):  # the CSV holds the JSON's numbers, not the per-agent arrays
        assert "agents" not in row
        for key in ("success_rate", "tracking_score", "mean_speed_m_s", "tau_dec_scale"):
            assert float(row[key]) == pytest.approx(run[key])


def test_csv_has_a_column_for_every_run_s_fall_entries(tmp_path):
    """limit_joints names only the joints of its own run: the CSV's columns are the union, blank where a
    run has none; per-agent arrays stay out."""
    import csv

    from apt_warp.tasks.eval import _write_csv

    runs = [{"speed_m_s": 1.0, "limit_joints": {}, "agents": {"survived": [1.0]}},
            {"speed_m_s": 2.0, "limit_joints": {"FR_KFE": 2}, "agents": {"survived": [0.0]}}]
    _write_csv(runs, tmp_path / "e.csv")
    rows = list(csv.DictReader((tmp_path / "e.csv").open()))
    assert list(rows[0]) == ["speed_m_s", "limit_joints.FR_KFE"]
    assert [r["limit_joints.FR_KFE"] for r in rows] == ["", "2"]


def _with_env_record(checkpoint, path, change):
    """A copy of ``checkpoint`` whose recorded env config ``change`` edits (or, change None, drops)."""
    from apt_warp.rl.checkpoint import read_checkpoint

    payload = read_checkpoint(checkpoint)
    if change is None:
        del payload["teacher_cfg"]["env_cfg"]
    else:
        change(payload["teacher_cfg"]["env_cfg"])
    torch.save(payload, path)
    return path


def _built_envs(monkeypatch):
    """The envs run_case builds, captured from make_eval_env."""
    import apt_warp.eval.rollout as rollout

    built, make = [], rollout.make_eval_env
    monkeypatch.setattr(rollout, "make_eval_env", lambda *a, **k: built.append(make(*a, **k)) or built[-1])
    return built


def test_checkpoint_and_policy_file_record_the_env_config_of_the_run(checkpoint, tmp_path):
    """The teacher writes its resolved EnvConfig (after the flags: the teacher's vx curriculum, reward
    composition and S3 schedule length) into every checkpoint, and the policy file keeps it."""
    from apt_warp.env.config import EnvConfig
    from apt_warp.rl.checkpoint import read_checkpoint, write_policy_file
    from apt_warp.rl.config import teacher_config

    teacher = teacher_config("default")  # the teacher's own env defaults: ENV_CHANGES and its S3 schedule length
    for f in (checkpoint, write_policy_file(checkpoint, tmp_path / "policy.pt")):
        rec = read_checkpoint(f)["teacher_cfg"]["env_cfg"]
        cfg = EnvConfig.from_dict(rec)
        assert cfg.num_envs == 2 and cfg.seed == SEED and cfg.terrain is None
        assert cfg.commands.vx_curriculum is True and cfg.rewards.composition == "exp"
        assert cfg.rewards.gait_schedule_iterations == teacher.schedule_iterations
        assert cfg.sim.kp_Nm_per_rad == 80.0 and cfg.sim.motor_speed_envelope is True
    assert "env_cfg" in json.loads((checkpoint.parent / "teacher_config.json").read_text())


def test_eval_env_is_the_recorded_one_and_an_overriding_flag_is_named(checkpoint, decoders, tmp_path, monkeypatch, capsys):
    """A checkpoint trained with kp 60, no motor envelope and a 0.9 rad roll limit is evaluated with
    them (the eval keeps its own friction, command, plane and episode length); --no-motor-envelope on
    an envelope-trained checkpoint says so, naming the field and both values."""
    from apt_warp.eval.rollout import EvalCase
    from apt_warp.tasks.eval import run_case

    def edit(rec):
        rec["sim"].update(kp_Nm_per_rad=60.0, motor_speed_envelope=False)
        rec["terminations"]["max_roll_rad"] = 0.9

    ckpt = _with_env_record(checkpoint, tmp_path / "kp60.pt", edit)
    built = _built_envs(monkeypatch)
    case = EvalCase(1.0, 1.0)
    _, loaded = run_case(case, decoders, ckpt, num_envs=2, duration_s=0.05, device="cpu", seed=SEED)
    cfg = built[-1].cfg
    assert cfg.sim.kp_Nm_per_rad == 60.0 and cfg.sim.motor_speed_envelope is False
    assert np.isinf(built[-1].sim._corner_speed.numpy()).all() and cfg.terminations.max_roll_rad == 0.9
    assert cfg.evaluation and cfg.randomization.eval_friction == 0.85 and cfg.terrain is None
    assert cfg.commands.vx_range_m_s == (1.0, 1.0) and cfg.num_envs == 2 and cfg.episode_length_s == 1.05
    assert loaded[2]["motor_speed_envelope"] is False and loaded[2]["env_cfg_from"] == "checkpoint"
    run_case(case, decoders, ckpt, num_envs=2, duration_s=0.05, device="cpu", seed=SEED, loaded=loaded)
    assert built[-1].cfg.sim.kp_Nm_per_rad == 60.0  # later runs reuse the record
    assert "warning" not in capsys.readouterr().out
    run_case(case, decoders, checkpoint, num_envs=2, duration_s=0.05, device="cpu", seed=SEED,
             motor_speed_envelope=False)
    out = capsys.readouterr().out
    assert "warning" in out and "sim.motor_speed_envelope=True" in out and "replaces it with False" in out
    assert built[-1].cfg.sim.motor_speed_envelope is False


def test_a_checkpoint_without_env_config_evaluates_with_todays_defaults_and_says_so(checkpoint, decoders, tmp_path,
                                                                                   monkeypatch, capsys):
    from apt_warp.env.config import EnvConfig
    from apt_warp.eval.rollout import EvalCase
    from apt_warp.tasks.eval import run_case

    old = _with_env_record(checkpoint, tmp_path / "old.pt", None)
    built = _built_envs(monkeypatch)
    run, loaded = run_case(EvalCase(1.0, 1.0), decoders, old, num_envs=2, duration_s=0.05, device="cpu", seed=SEED)
    assert f"{old} records no env config (older file): using today's defaults" in capsys.readouterr().out
    assert built[-1].cfg.sim == EnvConfig(num_envs=2).sim and run["num_steps"] == 5
    assert loaded[2]["env_cfg_from"].startswith("today's defaults")


def test_a_policy_trained_with_cuda_graphs_loads_on_the_cpu(checkpoint, decoders, tmp_path):
    """A GPU run's file records graphed_update / graphed_rollout (CUDA only); evaluating its actor on the
    CPU loads the same weights instead of refusing the training loop's graphs."""
    from apt_warp.eval.rollout import EvalCase, load_policy, make_eval_env
    from apt_warp.rl.checkpoint import read_checkpoint

    payload = read_checkpoint(checkpoint)
    payload["train_cfg"]["algorithm"].update(sync_free_update=True, graphed_update=True, graphed_rollout=True)
    torch.save(payload, tmp_path / "graphed.pt")
    env = make_eval_env(EvalCase(1.0, 1.0), decoders, num_envs=2, duration_s=0.1, device="cpu", seed=SEED)
    policy, _ = load_policy(tmp_path / "graphed.pt", env, "cpu")
    saved = payload["actor_state_dict"]
    assert all(torch.equal(v, saved[k]) for k, v in policy.state_dict().items())


def test_rollout_counts_the_switch_instants_and_the_gait_changes_at_them(checkpoint, decoders):
    """With the termination rules off (so the agents live through several 2 Hz instants), a forced gait
    changes at no instant after the first, and the random gait's coin changes it at some; both counts equal
    those recomputed from a step-by-step recording of an identical env (the episode's first instant, where
    psi leaves its reset value, is not a change)."""
    from apt_warp.eval.rollout import EvalCase, GaitOverride, load_policy, make_eval_env, rollout

    off = {"terminations.contact_force_N": 1e9, "terminations.body_clearance_m": -1e9,
           "terminations.max_roll_rad": 1e9, "terminations.max_pitch_rad": 1e9,
           "terminations.joint_limit_margin_rad": 1e9, "terminations.min_base_height_m": -1e9}
    n, steps = 3, 260  # instants at steps 0, 50, ..., 250: five after the first
    for mode in ("bound", "random"):
        case = EvalCase(1.0, 1.0, gait=mode)

        def env_():
            return make_eval_env(case, decoders, num_envs=n, duration_s=steps * 0.01, device="cpu", seed=SEED,
                                 env_changes=off)

        env = env_()
        policy, _ = load_policy(checkpoint, env, "cpu")
        got = rollout(env, policy, case, steps, seed=SEED)
        assert got["survived"].all()
        env = env_()
        override = GaitOverride(mode, n, "cpu", torch.Generator(device="cpu").manual_seed(SEED))
        obs, switches, changes = env.get_observations(), np.zeros(n), np.zeros(n)
        reads, p_read = np.zeros(n), np.zeros(n)
        for _ in range(steps):
            read = (env.episode_length_buf % env.cfg.gait_switch_period_steps == 0).numpy()
            at = read & (env.episode_length_buf > 0).numpy()
            before = env.b.psi.clone().numpy()
            with torch.no_grad():
                actions = policy(obs)
            p_bound = 1.0 / (1.0 + np.exp(-actions[:, ACTION["gait_logit"]].reshape(n).numpy()))
            obs, _, _, _ = env.step(override(actions, env))
            switches += at
            changes += at & (env.b.psi.numpy() != before)
            reads += read
            p_read += p_bound * read
        np.testing.assert_array_equal(got["gait_switches"], switches)
        np.testing.assert_array_equal(got["gait_changes"], changes)
        assert (switches == 5).all() and (reads == 6).all()  # the episode's first instant is read, not a change
        np.testing.assert_array_equal(got["gait_reads"], reads)
        np.testing.assert_allclose(got["bound_prob_read"], p_read, rtol=1e-5)  # the policy's own, before the override
        if mode == "bound":
            assert (changes == 0).all()
        else:
            assert 0 < changes.sum() < switches.sum()
