"""The APT env on CPU: observation layout, gait schedule, terminations, time-outs, resets, NaN guard."""

import math

import numpy as np
import pytest
import torch
import warp as wp

from apt_warp.env import AptEnv, EnvConfig
from apt_warp.layouts import ACTION, CRITIC, ESTIMATED_FIELDS, ESTIMATOR_TARGET, EXTERO, POLICY
from apt_warp.tvae.frozen import FrozenDecoders
from kernels.body_clearance import BodyClearance
from kernels.height_samples import HeightSampler
from kernels.lidar import Lidar2D
from kernels.terminations import TERMINATION_REASONS

N = 4


def make_env(cfg, **kw):
    """The env with random decoders seeded by the config's seed: these tests check the env, not a policy."""
    return AptEnv(cfg, decoders=FrozenDecoders.random_init(seed=cfg.seed), **kw)


def test_env_without_decoders_says_what_to_pass():
    with pytest.raises(ValueError, match=r"FrozenDecoders\.from_artifact.*FrozenDecoders\.random_init"):
        AptEnv(EnvConfig.preset("default", num_envs=1))


def _actions(n=N, gait_logit=0.0, seed=0):
    g = torch.Generator().manual_seed(seed)
    a = 0.3 * torch.randn(n, ACTION.dim, generator=g)
    a[:, ACTION["gait_logit"]] = gait_logit
    return a


@pytest.fixture(scope="module")
def env():
    torch.set_num_threads(1)
    return make_env(EnvConfig.preset("default", num_envs=N, seed=1))


def test_observation_groups_and_layout(env):
    obs = env.get_observations()
    assert obs["policy"].shape == (N, POLICY.dim) == (N, 171)
    assert obs["extero"].shape == (N, EXTERO.dim) == (N, 255)
    assert obs["critic"].shape == (N, CRITIC.dim)
    assert obs["estimator_target"].shape == (N, ESTIMATOR_TARGET.dim)
    obs, *_ = env.step(_actions())
    for f in ESTIMATED_FIELDS:  # the policy never sees the truths; the critic does
        assert torch.all(obs["policy"][:, POLICY[f]] == 0)
        assert torch.equal(obs["critic"][:, CRITIC[f]], obs["estimator_target"][:, ESTIMATOR_TARGET[f]])
    # standing on flat ground: every height sample reads about minus the base height
    hs = obs["extero"][:, EXTERO["height_samples"]]
    assert torch.allclose(hs, -env.sim.base_pos_w[:, 2:3].expand_as(hs), atol=1e-4)
    assert torch.allclose(obs["policy"][:, POLICY["projected_gravity"]][:, 2], torch.tensor(-1.0), atol=0.05)
    assert torch.equal(obs["policy"][:, POLICY["command_vel"]], env.commands.vel)


def test_gait_switches_only_on_the_2hz_grid_and_holds(env):
    env._reset(torch.ones(N, dtype=torch.bool))
    period = env.cfg.gait_switch_period_steps
    psi, lengths = [], []
    for k in range(2 * period + 5):
        logit = 5.0 if k % 2 else -5.0  # the gait output flips every single step
        lengths.append(env.episode_length_buf.clone())
        env.step(_actions(gait_logit=logit, seed=k))
        psi.append(env.b.psi.clone())
    psi = torch.stack(psi)
    lengths = torch.stack(lengths)
    for k in range(1, psi.shape[0]):
        changed = psi[k] != psi[k - 1]
        assert torch.all(~changed | (lengths[k] % period == 0)), "the decoder may change only at switch instants"
    # k = 0 is a switch with logit -5 (trot); the next switch is at k = period (even: trot again),
    # the one after at 2 * period (even): every switch here happens on an even k -> trot all along.
    assert torch.all(psi[: period] == 0)


def _sigmoid(x: float) -> float:
    return 1.0 / (1.0 + math.exp(-x))


def test_policy_sees_the_gait_flags_on_the_step_whose_logit_is_read():
    """The observation that is the input of step k (k = 0: the reset's) shows is_gait_selected = 1 iff
    the env reads that step's gait logit: k = 0, 50, 100 (2 Hz at 100 Hz); gait_output is the previous
    action's sigmoid(logit), 0 at an episode's start; the gait histories hold the choices at the switch
    instants, oldest first, the first choice filling all 10 slots. A world reset mid-run starts over:
    flag 1, gait output 0, histories 0. The expectations are hand sequences, not the env's buffers."""
    n, steps, flip_at = 3, 110, 60
    env = make_env(EnvConfig.preset("default", num_envs=n, seed=7))
    p = POLICY
    logit = lambda k: 2.0 * math.sin(0.7 * k)  # noqa: E731  a_gait on both sides of 0.5 within a period
    obs = env.get_observations()["policy"]
    choices = []  # psi picked at the switch instants of env 0 (it is never reset)
    for k in range(steps + 1):
        flag = obs[:, p["is_gait_selected"]].squeeze(1)
        assert torch.equal(flag[0], torch.tensor(1.0 if k % 50 == 0 else 0.0)), k
        out = 0.0 if k == 0 else _sigmoid(logit(k - 1))
        assert obs[0, p["gait_output"]].item() == pytest.approx(out, abs=1e-6), k
        hist = [0.0] * 10 if not choices else ([choices[0]] * 10 + choices[1:])[-10:]
        assert obs[0, p["selected_gait_history"]].tolist() == hist, k
        if k == steps:
            break
        if k % 50 == 0:
            choices.append(1.0 if _sigmoid(logit(k)) >= 0.5 else 0.0)
        if k == flip_at:  # world 1 upside down: the next step terminates and resets it
            q = env.sim.joint_q.clone()
            q[1, 3:7] = torch.tensor([1.0, 0.0, 0.0, 0.0])
            env.sim.reset_worlds(torch.tensor([False, True, False]), q, env.sim.joint_qd.clone())
        a = torch.zeros(n, ACTION.dim)
        a[:, ACTION["gait_logit"]] = logit(k)
        td, _, done, _ = env.step(a)
        obs = td["policy"]
        assert not done[0], "env 0 must run the whole sequence"
        if k == flip_at:
            assert done[1]
            assert obs[1, p["is_gait_selected"]].item() == 1.0  # its new episode's first step reads the logit
            assert obs[1, p["gait_output"]].item() == 0.0
            assert torch.all(obs[1, p["selected_gait_history"]] == 0) and torch.all(obs[1, p["gait_output_history"]] == 0)
            assert obs[0, p["is_gait_selected"]].item() == 0.0  # step 61 of env 0's episode
    assert choices == [1.0 if _sigmoid(logit(k)) >= 0.5 else 0.0 for k in (0, 50, 100)] == [1.0, 0.0, 1.0]


def test_lidar_scans_at_40_hz_and_holds_its_profile_in_between(env):
    from kernels.sensor_layout import LidarConfig

    assert env.lidar.cfg.scan_rate_hz == 40.0 and env.cfg.policy_dt_s == 0.01
    no_return = LidarConfig().no_return_m
    scans = torch.zeros(N, dtype=torch.long)
    prev = env.b.lidar.clone()
    for k in range(25):
        _, _, done, _ = env.step(_actions(seed=100 + k))
        due = env._scan_due.clone()
        now = env.b.lidar
        held = ~due & ~done
        assert torch.equal(now[held], prev[held])
        # a fresh scan of the flat plane reads the ground (z = 0) minus the base height in every bin it reaches
        fresh = due & ~done
        ref = -env.sim.base_pos_w[:, 2:3].expand_as(now)
        hit = now != no_return
        assert hit[fresh].float().mean() > 0.9
        assert torch.allclose(now[fresh][hit[fresh]], ref[fresh][hit[fresh]], atol=1e-4)
        scans += due.long()
        prev = now.clone()
    assert torch.all(scans == 10)  # 40 Hz x 0.25 s, staggered clocks


def test_assigning_the_episode_lengths_keeps_the_buffer_the_step_reads(env):
    # rsl-rl's init_at_random_ep_len assigns a new tensor; CUDA graphs captured on the old one must see it
    env._reset(torch.ones(N, dtype=torch.bool))
    buf = env.episode_length_buf
    env.episode_length_buf = torch.tensor([env.max_episode_length - 1, 5, 0, 7])
    assert env.episode_length_buf is buf and buf.tolist() == [env.max_episode_length - 1, 5, 0, 7]
    _, _, done, extras = env.step(_actions())
    assert done[0] and extras["time_outs"][0]
    assert env.episode_length_buf.tolist()[1:] == [6, 1, 8]


def test_time_out_bootstraps_and_termination_does_not(env):
    env._reset(torch.ones(N, dtype=torch.bool))
    env.episode_length_buf[0] = env.max_episode_length - 1
    q = env.sim.joint_q.clone()
    q[1, 3:7] = torch.tensor([1.0, 0.0, 0.0, 0.0])  # world 1 upside down (180 deg roll)
    mask = torch.tensor([False, True, False, False])
    env.sim.reset_worlds(mask, q, torch.zeros_like(env.sim.joint_qd))
    _, rew, done, extras = env.step(_actions())
    assert done[0] and extras["time_outs"][0], "time-out: done and bootstrapped"
    assert done[1] and not extras["time_outs"][1], "termination: done, not bootstrapped"
    assert not done[2] and not done[3]
    # why they ended: world 0 by time-out (no rule), world 1 at least by its roll; each 1 of the 2 ended
    tilt = 1 << TERMINATION_REASONS.index("roll_pitch")
    assert int(env.termination_reason[0]) == 0 and int(env.termination_reason[1]) & tilt
    log = extras["log"]
    assert float(log["Termination/time_out"]) == pytest.approx(0.5)
    assert float(log["Termination/roll_pitch"]) == pytest.approx(0.5)
    assert float(log["Termination/nonfinite"]) == 0.0
    assert env.episode_length_buf[0] == 0 and env.episode_length_buf[1] == 0
    assert env.episode_length_buf[2] > 0
    _, _, done, extras = env.step(_actions())  # nothing ends: the shares are kept
    assert not done.any() and float(extras["log"]["Termination/time_out"]) == pytest.approx(0.5)


def test_nan_guard_resets_and_keeps_nans_from_the_learner(env):
    env._reset(torch.ones(N, dtype=torch.bool))
    env.step(_actions())
    before = int(env.b.nonfinite_count)
    env.sim.joint_qd[2, 0] = float("nan")
    obs, rew, done, extras = env.step(_actions())
    assert done[2] and int(env.b.nonfinite_count) == before + 1
    assert float(extras["log"]["Termination/nonfinite"]) == pytest.approx(1.0 / float(done.sum()))
    assert torch.isfinite(rew).all()
    assert all(torch.isfinite(v).all() for v in obs.values())
    assert torch.isfinite(env.sim.joint_q).all(), "the guard must have reset world 2"


def test_spawn_lifts_every_foot_out_of_the_ground():
    """With 0.4 rad of joint noise some feet start below the standing pose; a reset world is raised
    until its lowest foot clears the surface by spawn_foot_clearance_m, and does not get thrown."""
    cfg = EnvConfig.preset("default", num_envs=8, seed=4)
    cfg.randomization.init_joint_noise_rad = 0.4
    env = make_env(cfg)
    clear = cfg.randomization.spawn_foot_clearance_m
    feet = env.b.foot_height.amin(dim=1)
    assert (feet >= clear - 1e-4).all()
    lifted = env.sim.base_pos_w[:, 2] > env.spec.nominal_base_height_m + 0.01
    assert lifted.any()  # the premise: the noise did push feet down
    assert torch.allclose(feet[lifted], torch.full_like(feet[lifted], clear), atol=1e-4)  # no higher than needed
    for _ in range(20):
        env.step(torch.zeros(8, ACTION.dim))
    assert env.sim.qd.abs().max() < 50.0


def test_blown_up_but_finite_world_is_guarded_like_a_nan(env):
    env._reset(torch.ones(N, dtype=torch.bool))
    env.step(_actions())
    before = int(env.b.nonfinite_count)
    env.sim.joint_qd[1, 0] = 2.0 * env.cfg.terminations.max_base_speed_m_s  # flung forward: still that fast next step
    _, rew, done, extras = env.step(_actions())
    assert done[1] and not extras["time_outs"][1] and rew[1] == 0.0
    assert int(env.b.nonfinite_count) == before + 1
    assert not done[[0, 2, 3]].any()


def test_reset_of_a_subset_leaves_the_others_untouched():
    a = make_env(EnvConfig.preset("default", num_envs=N, seed=2))
    b = make_env(EnvConfig.preset("default", num_envs=N, seed=2))
    for k in range(5):
        a.step(_actions(seed=k))
        b.step(_actions(seed=k))
    sensors = ("lidar", "height", "body_clearance")
    before = {k: b._wp[k].numpy().copy() for k in sensors}
    b._reset(torch.tensor([True, False, False, False]))
    # the reset re-measures world 0's sensors at its new pose and leaves the other worlds' rows alone
    fresh = Lidar2D(N, device="cpu")
    out = {"lidar": wp.zeros((N, fresh.cfg.num_bins), dtype=wp.float32, device="cpu"),
           "height": wp.zeros_like(b._wp["height"]), "body_clearance": wp.zeros_like(b._wp["body_clearance"])}
    fresh.launch(b.grid, b.sim.base_pos_wp, b.sim.base_quat_wp, out["lidar"])
    HeightSampler(device="cpu").launch(b.grid, b.sim.base_pos_wp, b.sim.base_quat_wp, out["height"])
    BodyClearance(b.spec, b.sim.part_bodies, device="cpu").launch(b.grid, b.sim.state_0.body_q,
                                                                   b.sim.bodies_per_world, out["body_clearance"])
    for k in sensors:
        after = b._wp[k].numpy()
        assert np.array_equal(out[k].numpy()[0], after[0]), k
        assert np.array_equal(before[k][1:], after[1:]), k
        assert not np.array_equal(after[0], a._wp[k].numpy()[0]), k  # world 0 did move
    for k in range(5, 10):
        a.step(_actions(seed=k))
        b.step(_actions(seed=k))
    assert torch.equal(a.sim.joint_q[1:], b.sim.joint_q[1:])
    assert not torch.equal(a.sim.joint_q[0], b.sim.joint_q[0])


def test_commands_follow_the_paper_rules():
    from apt_warp.env.commands import CommandSampler
    from apt_warp.env.config import CommandConfig

    n = 4000
    g = torch.Generator().manual_seed(0)
    s = CommandSampler(CommandConfig(), n, "cpu", g)
    stairs = torch.zeros(n, dtype=torch.bool)
    stairs[: n // 4] = True
    s.resample(torch.ones(n, dtype=torch.bool), high_stairs=stairs)
    vx, vy = s.vel[:, 0], s.vel[:, 1]
    assert vx.min() >= -1.0 and vx.max() <= 7.0 and vx.max() > 6.5
    assert torch.all(vx[stairs] <= 1.5)
    fast = vx > 2.0
    assert torch.all(vy[fast] == 0) and torch.all(s.heading[fast].abs() <= 0.05)
    assert s.heading.abs().max() <= 1.4 and vy.abs().max() <= 1.0
    assert 0.05 < s.standing.float().mean() < 0.15
    s.update_yaw_rate(torch.zeros(n))
    assert torch.all(s.vel[s.standing, 2] == 0)
    heading_err = s.heading[~s.standing]
    assert torch.all(torch.sign(s.vel[~s.standing, 2]) == torch.sign(heading_err))


def test_vx_curriculum_raises_the_range_only_after_good_tracking():
    from dataclasses import replace

    from apt_warp.env.commands import CommandSampler
    from apt_warp.env.config import CommandConfig

    n = 2000
    cfg = replace(CommandConfig(), vx_curriculum=True)
    s = CommandSampler(cfg, n, "cpu", torch.Generator().manual_seed(1))
    everyone = torch.ones(n, dtype=torch.bool)
    s.resample(everyone)
    assert s.vel[:, 0].max() <= 1.5 and s.vel[:, 0].max() > 1.4 and s.vel[:, 0].min() >= -1.0
    done = torch.zeros(n, dtype=torch.bool)
    done[:10] = True
    dur = torch.full((n,), 20.0)
    # 10 episodes of 20 s: tracked 15 s each (0.75 < 0.8), plus garbage in envs not done
    track = torch.where(done, torch.tensor(15.0), torch.tensor(1e6))
    s.record_episodes(done, track, dur)
    s.update_vx_curriculum()
    assert float(s.vx_max) == 1.5 and float(s.episode_s) == 0.0
    s.record_episodes(done, torch.where(done, torch.tensor(17.0), torch.tensor(0.0)), dur)  # 0.85
    s.update_vx_curriculum()
    assert float(s.vx_max) == 2.0
    s.update_vx_curriculum()  # no episodes since: no change
    assert float(s.vx_max) == 2.0
    for _ in range(20):
        s.record_episodes(done, torch.full((n,), 19.0), dur)
        s.update_vx_curriculum()
    assert float(s.vx_max) == 7.0  # clamped at the paper's top
    s.resample(everyone)
    assert s.vel[:, 0].max() > 6.5
    state = s.state_dict()
    t = CommandSampler(cfg, n, "cpu", torch.Generator().manual_seed(2))
    t.load_state_dict(state)
    assert float(t.vx_max) == 7.0 and torch.equal(t.vel, s.vel)
    off = CommandSampler(CommandConfig(), n, "cpu", torch.Generator().manual_seed(1))
    off.record_episodes(done, torch.full((n,), 19.0), dur)
    off.update_vx_curriculum()
    assert float(off.vx_max) == 7.0 and float(off.episode_s) == 0.0
    with pytest.raises(ValueError, match="vx_curriculum_init_max_m_s"):
        replace(CommandConfig(), vx_curriculum=True, vx_curriculum_init_max_m_s=9.0)


def test_random_rollout_on_every_terrain_type_stays_finite():
    from terrains.config import TERRAIN_TYPES, TerrainConfig

    n = 2 * len(TERRAIN_TYPES)
    cfg = EnvConfig.preset("obstacles", num_envs=n, seed=3,
                           terrain=TerrainConfig(num_sections=1, section_length_m=6.0))
    env = make_env(cfg)
    assert set(env.curriculum.env_type.tolist()) == set(range(len(TERRAIN_TYPES)))
    for k in range(60):
        obs, rew, done, extras = env.step(_actions(n=n, seed=k))
        assert torch.isfinite(rew).all() and all(torch.isfinite(v).all() for v in obs.values())
    assert int(env.b.nonfinite_count) == 0
    assert "Curriculum/terrain_mean_level" in extras["log"]
    assert float(extras["log"]["Curriculum/command_vx_max_m_s"]) == 7.0  # off by default (paper range)


def test_state_dict_round_trip_continues_the_same_episodes():
    a = make_env(EnvConfig.preset("default", num_envs=N, seed=4))
    for k in range(3):
        a.step(_actions(seed=k))
    state = a.state_dict()
    b = make_env(EnvConfig.preset("default", num_envs=N, seed=4))  # same model (friction, mass draws)
    for k in range(7):
        b.step(_actions(seed=50 + k))  # ... but elsewhere in its episodes
    b.load_state_dict(state)
    assert torch.equal(a.episode_length_buf, b.episode_length_buf)
    assert torch.equal(a.get_observations()["policy"], b.get_observations()["policy"])
    oa, ra, *_ = a.step(_actions(seed=10))
    ob, rb, *_ = b.step(_actions(seed=10))
    assert torch.equal(a.sim.joint_q, b.sim.joint_q) and torch.equal(ra, rb)  # warm start included: bit for bit
    for k in range(3):
        oa, ra, *_ = a.step(_actions(seed=20 + k))
        ob, rb, *_ = b.step(_actions(seed=20 + k))
    assert torch.equal(oa["policy"], ob["policy"]) and torch.equal(ra, rb)
    # the LiDAR scan clocks and the command-curriculum tally came along: same scans, same extero
    assert torch.equal(a._scan_clock, b._scan_clock) and torch.equal(oa["extero"], ob["extero"])
    assert torch.equal(a.commands.vx_max, b.commands.vx_max) and a._policy_steps == b._policy_steps
    # a state of older code, whose buffer had fewer columns, is refused with what to do instead
    name = next(k for k, v in state["buffers"].items() if v.dim() == 2)
    state["buffers"][name] = state["buffers"][name][:, :-1]
    with pytest.raises(ValueError, match=f"env buffer {name}.*--warm-start"):
        b.load_state_dict(state)


def test_curriculum_cap_holds_envs_on_the_flat_levels():
    from terrains.config import TerrainConfig

    env = make_env(EnvConfig.preset("obstacles", num_envs=8, seed=5,
                                  terrain=TerrainConfig(num_sections=1, section_length_m=6.0)))
    env.curriculum.env_level.fill_(5)
    env.set_curriculum_max_level(1)
    assert int(env.curriculum.env_level.max()) == 1
    env.b.commanded_distance.fill_(100.0)  # everyone 'should have' gone far: demotions, never promotions
    env._reset(torch.ones(8, dtype=torch.bool))
    assert int(env.curriculum.env_level.max()) <= 1


def test_reset_promotes_by_progress_along_the_lane_and_logs_the_shares():
    """The env hands the curriculum the displacement from the spawn point: +x past the first obstacle
    promotes; as far sideways or backwards does not; standing under a long command demotes."""
    from terrains.config import TerrainConfig

    env = make_env(EnvConfig.preset("obstacles", num_envs=4, seed=6,
                                  terrain=TerrainConfig(num_sections=1, section_length_m=6.0)))
    env.set_curriculum_max_level(None)
    env.curriculum.env_level.fill_(3)
    far = env.curriculum.promote_distance_m + 0.5
    disp = torch.tensor([[far, 0.0], [0.0, far], [-far, 0.0], [0.0, 0.0]])
    env.b.spawn_xy.copy_(env.sim.base_pos_w[:, :2] - disp)
    env.b.commanded_distance.copy_(torch.tensor([0.0, 0.0, 0.0, 100.0]))
    env._reset(torch.ones(4, dtype=torch.bool))
    assert env.curriculum.env_level.tolist() == [4, 3, 3, 2]
    _, _, _, extras = env.step(_actions(n=4, seed=0))
    assert float(extras["log"]["Curriculum/promoted_share"]) == pytest.approx(0.25)
    assert float(extras["log"]["Curriculum/demoted_share"]) == pytest.approx(0.25)
    # where the envs are: per type and over the levels, from the levels just set [4, 3, 3, 2]
    log, cur = extras["log"], env.curriculum
    shares = [float(log[f"Curriculum/level_share/{k}"]) for k in range(cur.num_levels)]
    assert shares[2:5] == [0.25, 0.5, 0.25] and sum(shares) == pytest.approx(1.0)
    for t, name in enumerate(cur.type_names):
        levels = [lv for lv, ty in zip([4, 3, 3, 2], cur.env_type.tolist()) if ty == t]
        if levels:
            assert float(log[f"Curriculum/level/{name}"]) == pytest.approx(sum(levels) / len(levels))


def test_the_full_episode_demotion_demotes_a_robot_that_fell_early():
    """Two robots fell after 2 s of a 20 s episode, one having tracked its 1.5 m/s command (3 m), one having
    stood still: the default rule (the command so far, 3 m) demotes only the one that stood, legged_gym's
    (the command over the full episode, 3 + 1.5 * 18 = 30 m) both."""
    from dataclasses import replace as dc_replace

    from terrains.config import TerrainConfig
    from terrains.curriculum import CurriculumConfig

    levels = {}
    for full in (False, True):
        cfg = EnvConfig.preset("obstacles", num_envs=2, seed=6, terrain=TerrainConfig(num_sections=1, section_length_m=6.0))
        cfg.curriculum = dc_replace(cfg.curriculum or CurriculumConfig(), demote_over_full_episode=full)
        env = make_env(cfg)
        env.set_curriculum_max_level(None)
        env.curriculum.env_level.fill_(3)
        env.b.spawn_xy.copy_(env.sim.base_pos_w[:, :2] - torch.tensor([[3.0, 0.0], [0.0, 0.0]]))
        env.b.commanded_distance.fill_(3.0)
        env.episode_length_buf.fill_(int(round(2.0 / cfg.policy_dt_s)))
        env.commands.vel[:, :2] = torch.tensor([1.5, 0.0])
        assert cfg.episode_length_s == 20.0 and 3.0 < env.curriculum.promote_distance_m
        env._reset(torch.ones(2, dtype=torch.bool))
        levels[full] = env.curriculum.env_level.tolist()
    assert levels == {False: [3, 2], True: [2, 2]}


@pytest.mark.parametrize("composition, k0, iteration",
                         [("clip", 1.0, 0), ("sum", 1.0, 0), ("exp", 1.0, 0), ("sum", 0.03, 300)])
def test_step_reward_composes_the_weighted_terms_before_the_termination_penalty(composition, k0, iteration):
    from kernels.rewards import TERM_INDEX

    cfg = EnvConfig.preset("default", num_envs=N, seed=1)
    cfg.rewards.composition = composition
    cfg.rewards.penalty_curriculum_init = k0
    e = make_env(cfg)
    e.set_training_iteration(iteration)
    # the penalty curriculum scales these S3 rows (Lee et al. 2020: k = k0 ** (0.997 ** it)), not
    # the tracking/airtime rewards, the termination penalty or the gait terms with their own schedules
    curriculum_rows = ("latent_action_smoothness", "aux_action_smoothness", "aux_action_scale", "joint_torque",
                       "joint_acceleration", "foot_clearance", "foot_brushing", "nominal_configuration",
                       "foot_collision", "foot_contact_velocity", "roll_angle_limit", "body_shaking",
                       "simultaneous_contact")
    k = k0 ** (0.997 ** iteration)
    seen_negative = False
    for step in range(6):
        _, rew, *_ = e.step(_actions(seed=30 + step) * 5.0)  # violent actions: large penalties
        c_gd, c_gc = 1.0 - iteration / 50000, (1.0 - iteration / 50000) + iteration / 150000
        w = torch.tensor([cfg.rewards.weights[name] for name in TERM_INDEX], dtype=torch.float64)
        w[TERM_INDEX["gait_diversity"]] *= c_gd
        w[TERM_INDEX["gait_change"]] *= c_gc
        for name in curriculum_rows:
            w[TERM_INDEX[name]] *= k
        weighted = e.b.terms.double() * w * cfg.policy_dt_s
        term = weighted[:, TERM_INDEX["termination"]]
        rest = weighted.sum(dim=1) - term
        seen_negative |= bool((rest < 0).any())
        others = torch.cat([weighted[:, :TERM_INDEX["termination"]], weighted[:, TERM_INDEX["termination"] + 1:]], 1)
        pos, neg_per_s = others.clamp(min=0).sum(1), others.clamp(max=0).sum(1) / cfg.policy_dt_s
        want = {"clip": rest.clamp(min=0.0), "sum": rest,
                "exp": pos * torch.exp(neg_per_s / cfg.rewards.exp_temperature_per_s)}[composition] + term
        assert torch.allclose(rew.double(), want, atol=1e-6)
    assert seen_negative  # the clip had something to do


def test_reward_tally_recomposes_the_steps_terms_at_other_temperatures():
    """experiments/gait_reward_terms.py: at the env's own temperature the recomposed sum is the reward the env
    gave; at T = 3 /s it is r_pos * exp(r_neg / 3) of each step's weighted terms, by numpy."""
    from apt_warp.eval.replay import RewardTally
    from kernels.rewards import TERM_INDEX

    cfg = EnvConfig.preset("default", num_envs=N, seed=1)
    e = make_env(cfg)
    tally = RewardTally(e, temperatures_per_s=(cfg.rewards.exp_temperature_per_s, 3.0))
    want, alive = np.zeros(N), np.ones(N, dtype=bool)
    for step in range(5):
        before = e.b.episode_sums.clone()
        _, _, done, _ = tally.step(_actions(seed=40 + step) * 2.0)
        w = (e.b.episode_sums - before).double().numpy()
        w = np.delete(w, TERM_INDEX["termination"], axis=1)
        pos, neg = np.clip(w, 0, None).sum(1), np.clip(w, None, 0).sum(1) / cfg.policy_dt_s
        alive &= ~done.numpy()
        want += np.where(alive, pos * np.exp(neg / 3.0), 0.0)
    assert tally.alive.any()
    np.testing.assert_allclose(tally.recomposed[:, 0].numpy(), tally.reward.numpy(), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(tally.recomposed[:, 1].numpy(), want, rtol=1e-5, atol=1e-6)
    assert not np.allclose(want, tally.reward.numpy(), rtol=1e-3)  # another temperature, another reward


def test_reward_tally_scales_named_terms_before_recomposing():
    """A term scale multiplies that weighted term of each step before the composition (numpy reference)."""
    from apt_warp.eval.replay import RewardTally
    from kernels.rewards import TERM_INDEX

    cfg = EnvConfig.preset("default", num_envs=N, seed=1)
    e = make_env(cfg)
    tally = RewardTally(e, temperatures_per_s=(25.0,), term_scales={"joint_acceleration": 3.0})
    want, alive = np.zeros(N), np.ones(N, dtype=bool)
    for step in range(5):
        before = e.b.episode_sums.clone()
        _, _, done, _ = tally.step(_actions(seed=60 + step) * 2.0)
        w = (e.b.episode_sums - before).double().numpy()
        w[:, TERM_INDEX["joint_acceleration"]] *= 3.0
        w = np.delete(w, TERM_INDEX["termination"], axis=1)
        pos, neg = np.clip(w, 0, None).sum(1), np.clip(w, None, 0).sum(1) / cfg.policy_dt_s
        alive &= ~done.numpy()
        want += np.where(alive, pos * np.exp(neg / 25.0), 0.0)
    np.testing.assert_allclose(tally.recomposed[:, 0].numpy(), want, rtol=1e-5, atol=1e-6)
    assert not np.allclose(want, tally.reward.numpy(), rtol=1e-4)  # the scaled term changed the reward
    with pytest.raises(ValueError, match="no reward term"):
        RewardTally(e, term_scales={"joint_accel": 2.0})


def test_reward_tally_keeps_the_steps_that_recompose_steps_prices_again():
    """The kept steps are each living world's weighted terms; recompose_steps prices them under other scales
    and temperatures as the numpy 'exp' composition does, with nothing after a world's first done."""
    from apt_warp.eval.replay import RewardTally, recompose_steps
    from kernels.rewards import NUM_REWARD_TERMS, TERM_INDEX

    cfg = EnvConfig.preset("default", num_envs=N, seed=1)
    e = make_env(cfg)
    tally = RewardTally(e, temperatures_per_s=(10.0,), keep_steps=True)
    rec, alive = [], np.ones(N, dtype=bool)
    for step in range(6):
        before = e.b.episode_sums.clone()
        _, _, done, _ = tally.step(_actions(seed=70 + step) * 3.0)
        alive &= ~done.numpy()
        rec.append((e.b.episode_sums - before).double().numpy() * alive[:, None])
    rec = np.stack(rec)
    steps = tally.steps()
    assert steps.shape == (6, N, NUM_REWARD_TERMS)
    np.testing.assert_allclose(steps.numpy(), rec, rtol=1e-6, atol=1e-7)
    scale = torch.ones(NUM_REWARD_TERMS)
    scale[TERM_INDEX["joint_acceleration"]] = 6.0
    w = rec * scale.double().numpy()
    w = np.delete(w, TERM_INDEX["termination"], axis=2)
    pos, neg = np.clip(w, 0, None).sum(2), np.clip(w, None, 0).sum(2) / cfg.policy_dt_s
    for t in (25.0, 3.0):
        got = recompose_steps(steps, e.composed_terms.cpu(), t, cfg.policy_dt_s, scale)
        np.testing.assert_allclose(got.numpy(), (pos * np.exp(neg / t)).sum(0), rtol=1e-5, atol=1e-6)
    # unscaled at the tally's own temperature: the same sum the tally made step by step
    np.testing.assert_allclose(recompose_steps(steps, e.composed_terms.cpu(), 10.0, cfg.policy_dt_s).numpy(),
                               tally.recomposed[:, 0].numpy(), rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="keep_steps"):
        RewardTally(e).steps()


def test_additive_terms_are_added_after_the_exp_composition():
    from apt_warp.tvae.frozen import FrozenDecoders
    from kernels.rewards import TERM_INDEX

    cfg = EnvConfig.preset("default", num_envs=N, seed=1)
    cfg.rewards.composition = "exp"
    cfg.rewards.additive_terms = ("gait_diversity",)
    e = AptEnv(cfg, decoders=FrozenDecoders.random_init(device="cpu", seed=1))
    outside = [TERM_INDEX["termination"], TERM_INDEX["gait_diversity"]]
    seen_gd = False
    for step in range(60):  # past the first gait choice, so the gait history is not balanced
        _, rew, *_ = e.step(_actions(gait_logit=4.0, seed=50 + step))
        w = torch.tensor([cfg.rewards.weights[name] for name in TERM_INDEX], dtype=torch.float64)
        weighted = e.b.terms.double() * w * cfg.policy_dt_s
        composed = weighted.clone()
        composed[:, outside] = 0.0
        pos, neg_per_s = composed.clamp(min=0).sum(1), composed.clamp(max=0).sum(1) / cfg.policy_dt_s
        want = pos * torch.exp(neg_per_s / cfg.rewards.exp_temperature_per_s) + weighted[:, outside].sum(1)
        assert torch.allclose(rew.double(), want, atol=1e-6)
        seen_gd |= bool((weighted[:, TERM_INDEX["gait_diversity"]] < -1e-4).all())
    assert seen_gd  # the term had a value to add
    with pytest.raises(ValueError, match="additive_terms"):
        type(cfg.rewards)(additive_terms=("no_such_term",))


@pytest.mark.parametrize("bad", [{"penalty_curriculum_init": 0.0}, {"penalty_curriculum_init": 1.5},
                                 {"penalty_curriculum_decay": 0.0}, {"composition": "max"},
                                 {"exp_temperature_per_s": 0.0}])
def test_reward_config_rejects_bad_values(bad):
    from apt_warp.env.config import RewardConfig

    with pytest.raises(ValueError, match=next(iter(bad))):
        RewardConfig(**bad)


def test_running_episodes_get_new_commands_every_resample_interval():
    from dataclasses import replace

    from apt_warp.env.config import CommandConfig

    cmds = replace(CommandConfig(), resample_s=0.05)  # every 5 policy steps of 10 ms
    e = make_env(EnvConfig.preset("default", num_envs=N, seed=3, commands=cmds))
    zero = torch.zeros(N, ACTION.dim)
    for _ in range(12):
        before = e.commands.heading.clone()
        _, _, done, _ = e.step(zero)
        length = e.episode_length_buf  # after the step (0 where reset)
        changed = e.commands.heading != before
        due = (length % 5 == 0) & (length > 0)
        assert torch.equal(changed, due | done), (length, changed)
    with pytest.raises(ValueError, match="resample_s"):
        replace(CommandConfig(), resample_s=0.0)


def test_depth_group_stacks_this_steps_images_and_refills_on_reset():
    import dataclasses
    import math

    from apt_warp.env.observations import preprocess_depth
    from apt_warp.layouts import DEPTH_OBS_HW
    from kernels.depth_camera import DepthCamera
    from kernels.sensor_layout import DepthCameraConfig

    cam = DepthCameraConfig()
    cfg = dataclasses.replace(EnvConfig.preset("default", num_envs=N, seed=5), depth_camera=cam, depth_frames=3)
    env = make_env(cfg)
    obs = env.get_observations()
    assert obs["depth"].shape == (N, 3, *DEPTH_OBS_HW)
    assert "depth" not in make_env(EnvConfig.preset("default", num_envs=N, seed=5)).get_observations().keys()
    first = obs["depth"][:, 0].clone()
    assert torch.equal(obs["depth"][:, 1], first) and torch.equal(obs["depth"][:, 2], first)  # fresh: all slots
    # standing on the flat plane, 30 deg down: the image centre sees the ground at height / sin(30 deg)
    cam_z = env.sim.base_pos_w[:, 2] + cam.pos_b[2]
    centre = (first[:, 28:30, 42:45].mean(dim=(1, 2)) + 0.5) * cam.far_m
    assert torch.allclose(centre, cam_z / math.sin(math.radians(cam.pitch_down_deg)), rtol=0.03)
    frames = [first, first, first]  # what each slot holds: newest first
    for k in range(3):
        obs, _, done, _ = env.step(_actions(seed=k))
        assert not done.any()
        frames.insert(0, obs["depth"][:, 0].clone())
        ref = wp.zeros((N, cam.height, cam.width), dtype=wp.float32, device="cpu")  # this step's pose, rendered anew
        DepthCamera(cam, device="cpu").launch(env.grid, env.sim.base_pos_wp, env.sim.base_quat_wp, ref)
        torch.testing.assert_close(frames[0], preprocess_depth(wp.to_torch(ref), cam.far_m))
        for j in range(3):  # slot j holds the image of j steps ago
            assert torch.equal(obs["depth"][:, j], frames[j])
    env._reset(torch.tensor([False, True, False, False]))
    env._compute_observations()
    d = env.get_observations()["depth"]
    assert all(torch.equal(d[1, j], d[1, 0]) for j in range(3))  # the reset world starts a new stack
    assert torch.equal(d[0, 1], frames[0][0]) and torch.equal(d[2, 2], frames[1][2])  # the others shifted on
