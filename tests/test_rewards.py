"""Each S3 reward term of the fused Warp kernel against an independent numpy transcription of table S3."""

import numpy as np
import pytest
import warp as wp

from apt_warp.warp_init import init_warp
from kernels.rewards import NUM_REWARD_TERMS, REWARD_TERMS, TERM_INDEX, reward_terms_kernel

N = 64
R_PHASE, K_T = 0.57, 0.72


def _inputs(rng):
    f = lambda *s: rng.normal(size=s).astype(np.float32)  # noqa: E731
    cmd = f(N, 3) * np.array([3.0, 0.5, 0.5], np.float32)
    cmd[: N // 4, 0] = rng.uniform(-0.5, 0.1, N // 4)  # the low-speed branch of r_lv
    standing = (rng.random(N) < 0.3).astype(np.float32)
    contact = (rng.random((N, 4)) < 0.5).astype(np.float32)
    return dict(
        cmd=cmd, v_avg=cmd + f(N, 3) * 0.5, lin_vel_b=f(N, 3), ang_vel_b=f(N, 3),
        latent_hist=f(N, 3, 16), aux_hist=f(N, 3, 12), torque=f(N, 12) * 50, qdd=f(N, 12) * 30, q_rel=f(N, 12) * 0.3,
        terminated=(rng.random(N) < 0.2).astype(np.float32), psi_hist=(rng.random((N, 10)) < 0.5).astype(np.float32),
        gait_mean_count=rng.integers(0, 11, N).astype(np.float32),
        contact=contact, foot_height=np.abs(f(N, 4)) * 0.1, foot_vel=f(N, 4, 3), foot_force=np.abs(f(N, 4)) * 3,
        air_time=np.abs(f(N, 4)) * 0.3, stance_time=np.abs(f(N, 4)) * 0.3,
        first_contact=contact * (rng.random((N, 4)) < 0.5), roll_rad=f(N) * 0.8, standing=standing,
    )


def _numpy_terms(x):
    """Table S3, written directly from the paper."""
    out = {}
    c, v = x["cmd"], x["v_avg"]
    err = np.sum((c[:, :2] - v[:, :2]) ** 2, axis=1)
    rel = err / np.maximum(c[:, 0], 1e-9) ** 2
    out["lin_vel_tracking"] = np.where(c[:, 0] > 0.1, np.exp(-rel / 0.25), np.exp(-err / 0.25))
    out["ang_vel_tracking"] = np.exp(-((c[:, 2] - v[:, 2]) ** 2) / 0.25)
    la = x["latent_hist"]
    out["latent_action_smoothness"] = np.sum((la[:, 0] - la[:, 1]) ** 2, 1) + 0.15 * np.sum(
        (la[:, 0] - 2 * la[:, 1] + la[:, 2]) ** 2, 1)
    ax = x["aux_hist"]
    out["aux_action_smoothness"] = np.sum((ax[:, 0] - ax[:, 1]) ** 2, 1) + np.sum((ax[:, 0] - 2 * ax[:, 1] + ax[:, 2]) ** 2, 1)
    out["aux_action_scale"] = np.sum(ax[:, 0] ** 2, 1)
    out["joint_torque"] = R_PHASE / K_T**2 * np.sum(x["torque"] ** 2, 1)
    out["joint_acceleration"] = np.sum(x["qdd"] ** 2, 1)
    out["termination"] = x["terminated"]
    psi = x["psi_hist"]
    # psi_bar: the mean of the newest `count` entries (all ten for a count of 0)
    count = np.where(x["gait_mean_count"] < 1, 10, x["gait_mean_count"]).astype(int)
    psi_bar = np.array([psi[i, 10 - count[i]:].mean() for i in range(len(psi))])
    out["gait_diversity"] = (psi_bar - 0.5) ** 2
    out["gait_change"] = np.sum(np.diff(psi[:, -6:], axis=1) ** 2, 1)
    stand = x["standing"] > 0.5
    cf, h = x["contact"], x["foot_height"]
    speed = np.linalg.norm(x["foot_vel"], axis=2)
    out["foot_clearance"] = np.where(stand, 0.0, np.sum((1 - cf) * (h - 0.25) ** 2 * speed, 1))
    out["foot_brushing"] = np.sum(cf * np.sum(x["foot_vel"][:, :, :2] ** 2, 2), 1)
    ta, ts = x["air_time"], x["stance_time"]
    stand_air = np.sum(np.minimum(ta, 0.25) * (ta < 0.3) + np.minimum(ts, 0.25) * (ts < 0.3), 1)
    move_air = np.sum(np.clip(ts - ta, -0.3, 0.3), 1)
    out["foot_airtime"] = np.where(stand, stand_air, move_air)
    vcmd2 = np.sum(c[:, :2] ** 2, 1)
    out["nominal_configuration"] = np.sum(x["q_rel"] ** 2, 1) / np.maximum(vcmd2, 1.0)
    out["foot_collision"] = np.any((x["foot_force"] > 1.0) & (h > 0.05), axis=1).astype(np.float32)
    out["foot_contact_velocity"] = np.sum(speed * x["first_contact"], 1)
    out["roll_angle_limit"] = (np.abs(x["roll_rad"]) > np.pi / 4).astype(np.float32)
    w_xy2 = np.sum(x["ang_vel_b"][:, :2] ** 2, 1)
    vz2 = x["lin_vel_b"][:, 2] ** 2
    out["body_shaking"] = np.where(np.sqrt(vcmd2) > 1, vz2 + 0.5 * w_xy2 / np.maximum(vcmd2, 1e-9), vz2 + 0.5 * w_xy2)
    n_c = cf.sum(1)
    out["simultaneous_contact"] = np.where(stand, n_c != 4, n_c != 2).astype(np.float32)
    return out


# Table S3 of the paper, row by row (its name -> our term, its weight), copied by hand from the paper
S3_WEIGHTS = {
    ("Linear velocity tracking", "lin_vel_tracking"): 1.5,
    ("Angular velocity tracking", "ang_vel_tracking"): 0.5,
    ("Latent action smoothness", "latent_action_smoothness"): -0.01,
    ("Auxiliary action smoothness", "aux_action_smoothness"): -0.01,
    ("Auxiliary action scale", "aux_action_scale"): -0.007,
    ("Joint torque", "joint_torque"): -1.0e-7,
    ("Joint acceleration", "joint_acceleration"): -1.0e-5,
    ("Termination penalty", "termination"): -1.5,
    ("Gait diversity", "gait_diversity"): -15.0,
    ("Gait change penalty", "gait_change"): -0.15,
    ("Foot clearance", "foot_clearance"): -1.3,
    ("Foot brushing penalty", "foot_brushing"): -0.5,
    ("Foot airtime", "foot_airtime"): 0.1,
    ("Nominal configuration", "nominal_configuration"): -0.005,
    ("Foot collision", "foot_collision"): -5.0,
    ("Foot contact velocity", "foot_contact_velocity"): -0.2,
    ("Roll angle limit", "roll_angle_limit"): -0.04,
    ("Body shaking", "body_shaking"): -0.4,
    ("Simultaneous contact", "simultaneous_contact"): -0.25,
}


def test_reward_table_matches_s3_weights():
    """All 19 rows of S3, in the kernel's table and in the env's default RewardConfig."""
    from apt_warp.env.config import RewardConfig

    paper = {term: w for (_, term), w in S3_WEIGHTS.items()}
    assert len(paper) == NUM_REWARD_TERMS == 19
    assert dict(REWARD_TERMS) == paper
    assert RewardConfig().weights == paper


def test_every_term_matches_numpy():
    init_warp()
    x = _inputs(np.random.default_rng(0))
    vec = {"cmd", "v_avg", "lin_vel_b", "ang_vel_b"}
    args = []
    for k, v in x.items():
        if k in vec:
            args.append(wp.array(v, dtype=wp.vec3))
        elif k == "foot_vel":
            args.append(wp.array(v, dtype=wp.vec3))
        else:
            args.append(wp.array(v, dtype=wp.float32))
    terms = wp.zeros((N, NUM_REWARD_TERMS), dtype=wp.float32)
    wp.launch(reward_terms_kernel, dim=N, inputs=[*args, R_PHASE / K_T**2], outputs=[terms], device="cpu")
    got = terms.numpy()
    ref = _numpy_terms(x)
    for name, _ in REWARD_TERMS:
        np.testing.assert_allclose(got[:, TERM_INDEX[name]], ref[name], rtol=2e-4, atol=1e-5, err_msg=name)
    # the random inputs exercise both branches of the branchy terms
    assert 0 < ref["foot_collision"].sum() < N and 0 < ref["simultaneous_contact"].sum() < N
    assert 0 < ref["roll_angle_limit"].sum() < N


@pytest.mark.parametrize("it, c_gd, c_gc", [(0, 1.0, 1.0), (25000, 0.5, 0.5 + 1 / 6), (50000, 0.0, 1 / 3)])
def test_gait_schedule(it, c_gd, c_gc):
    from apt_warp.env.env import AptEnv

    class _Stub:
        cfg = type("C", (), {"rewards": type("R", (), {"gait_schedule_iterations": 50000.0})()})()

    stub = _Stub()
    stub.training_iteration = it
    got = AptEnv.gait_coefficients(stub)
    assert got == pytest.approx((c_gd, c_gc))


@pytest.mark.parametrize("mean", ["episode", "filled"])
def test_gait_diversity_in_the_env_against_a_numpy_replay(mean):
    """psi_bar in the env, through its gait switches and a reset, against a numpy replay of the choices:
    'episode' averages the episode's choices so far (at most 10), 'filled' the 10-entry history that
    the first choice fills."""
    import torch

    from apt_warp.env import AptEnv, EnvConfig
    from apt_warp.env.config import RewardConfig
    from apt_warp.eval.rollout import ScaledDecoders
    from apt_warp.layouts import ACTION
    from apt_warp.tvae.frozen import FrozenDecoders

    init_warp()
    cfg = EnvConfig(num_envs=2, device="cpu", gait_switch_period_steps=2,
                    rewards=RewardConfig(gait_diversity_mean=mean))
    # decoder torque off: the PD law holds the stance, so no robot falls and resets on its own
    env = AptEnv(cfg, decoders=ScaledDecoders(FrozenDecoders.random_init(device="cpu", seed=0), 0.0))
    period = cfg.gait_switch_period_steps
    # env 0 alternates bound, trot, ...; env 1 bounds, then trots from its third choice on
    choices = [[1, 0, 1, 0, 1, 0, 1, 0, 1, 0, 1, 0, 1, 0], [1, 1, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0]]
    got, want = [], []
    for k in range(len(choices[0])):
        if k == 7:  # env 1 starts a new episode: its replay starts again
            env._reset(torch.tensor([False, True]))
        for step in range(period):
            act = torch.zeros(2, env.num_actions)
            for i in range(2):
                act[i, ACTION["gait_logit"]] = 5.0 if choices[i][k] else -5.0
            _, _, done, _ = env.step(act)
            assert not done.any()
            if step == 0:
                got.append(env.b.terms[:, TERM_INDEX["gait_diversity"]].clone().numpy())
        want_k = []
        for i in range(2):
            start = 7 if (i == 1 and k >= 7) else 0
            seen = choices[i][start:k + 1]
            hist = ([seen[0]] * 10 + seen[1:])[-10:]  # the first choice fills, the rest roll in
            psi_bar = np.mean(seen[-10:]) if mean == "episode" else np.mean(hist)
            want_k.append((psi_bar - 0.5) ** 2)
        want.append(want_k)
    np.testing.assert_allclose(np.array(got), np.array(want), atol=1e-6)
    if mean == "episode":
        assert np.array(got)[1, 0] == 0.0  # alternating: psi_bar = 0.5 from the second choice on
    else:
        assert np.array(got)[1, 0] > 0.1  # alternating still pays: 9 of the 10 entries are the first choice


def test_a_checkpoint_without_the_count_averages_the_whole_history():
    """Env state saved before the count existed resumes as the 'filled' rule read it: all 10 entries."""
    import torch

    from apt_warp.env import AptEnv, EnvConfig
    from apt_warp.eval.rollout import ScaledDecoders
    from apt_warp.tvae.frozen import FrozenDecoders

    init_warp()
    make = lambda: AptEnv(EnvConfig(num_envs=2, device="cpu"),  # noqa: E731
                          decoders=ScaledDecoders(FrozenDecoders.random_init(device="cpu", seed=0), 0.0))
    env = make()
    for _ in range(3):
        env.step(torch.zeros(2, env.num_actions))
    assert env.b.gait_mean_count.tolist() == [1.0, 1.0]  # one choice so far
    state = env.state_dict()
    del state["buffers"]["gait_mean_count"]
    other = make()
    other.load_state_dict(state)
    assert other.b.gait_mean_count.tolist() == [10.0, 10.0]
