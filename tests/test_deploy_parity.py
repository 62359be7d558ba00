"""The deploy kit (numpy) against the env (Warp and torch): the builder's inputs equal the env's
observation groups on a recorded rollout (episode starts, gait switches, a mid-run reset, the 40 Hz
LiDAR, the depth stack); the LiDAR binning equals the kernels' on a stepped course; the torque law
equals the PD kernel; the heading controller equals the command sampler's."""

import math

import numpy as np
import pytest
import torch
import warp as wp

from apt_warp.deploy import ObservationBuilder, PolicySpec, Readings, pd_torque
from apt_warp.deploy.sensors import heading_yaw_rate, lidar_bins, preprocess_depth
from apt_warp.env import AptEnv, EnvConfig
from apt_warp.env.observations import preprocess_depth as env_preprocess_depth
from apt_warp.layouts import ACTION, DEPTH_OBS_HW, POLICY
from apt_warp.tvae.frozen import FrozenDecoders
from kernels.height_samples import height_grid
from kernels.lidar import Lidar2D
from kernels.pd_torque import pd_torque_kernel
from kernels.sensor_layout import DepthCameraConfig
from robots import load_robot_spec

TOL = 1e-5
N, STEPS, FLIP_AT = 3, 62, 20


def _spec() -> PolicySpec:
    s = load_robot_spec()
    return PolicySpec(q_default_rad=s.q_default_rad, torque_limit_Nm=s.torque_limit_Nm,
                      speed_limit_rad_s=s.speed_limit_rad_s, no_load_speed_rad_s=s.no_load_speed_rad_s)


def _wxyz(q_xyzw: np.ndarray) -> np.ndarray:
    return q_xyzw[:, [3, 0, 1, 2]].astype(np.float64)


def _readings(env, scanned: np.ndarray) -> Readings:
    """What a robot's sensors would report, read off the env's simulator (not its observation buffers)."""
    sim, b = env.sim, env.b
    base_z = sim.base_pos_w[:, 2].numpy().astype(np.float64)
    return Readings(
        joint_pos_rad=sim.q.numpy(), joint_vel_rad_s=sim.qd.numpy(), joint_torque_Nm=sim.torque.numpy(),
        base_quat_wxyz=_wxyz(sim.base_quat_w.numpy()), base_ang_vel_b_rad_s=sim.base_ang_vel_b.numpy(),
        command=b.command.numpy(), terrain_z_m=np.zeros((env.num_envs, 210)), base_z_m=base_z,  # flat ground at z = 0
        lidar_ranges_m=env.lidar.ranges.numpy(), lidar_scanned=scanned, depth_m=env._depth_m.numpy())


@pytest.fixture(scope="module")
def recorded():
    """The env's observations and the builder's inputs over a rollout with gait logits on both sides
    of 0.5, large actions (the +-10 clamp), and world 1 turned over at FLIP_AT (a reset mid-run)."""
    torch.set_num_threads(1)
    cfg = EnvConfig.preset("default", num_envs=N, seed=3, depth_camera=DepthCameraConfig())
    env = AptEnv(cfg, decoders=FrozenDecoders.random_init(seed=3))
    builder = ObservationBuilder(_spec(), N)
    g = torch.Generator().manual_seed(0)
    rows = []
    obs, done = env.get_observations(), torch.ones(N, dtype=torch.bool)
    for k in range(STEPS):
        if done.any():
            builder.reset(done.numpy())
        scanned = env._scan_due.numpy() | done.numpy()  # the 40 Hz clocks' worlds, and every reset world
        mine = builder.observe(_readings(env, scanned))
        rows.append(({key: obs[key].numpy().copy() for key in ("policy", "extero", "depth")}, mine, done.numpy().copy()))
        a = 0.3 * torch.randn(N, ACTION.dim, generator=g)
        a[:, ACTION["gait_logit"]] = 2.0 * math.sin(0.7 * k)
        if k % 7 == 3:
            a[:, ACTION["latent"].start] = 14.0  # beyond the clamp
        builder.record_action(a.numpy())
        if k == FLIP_AT:
            q = env.sim.joint_q.clone()
            q[1, 3:7] = torch.tensor([1.0, 0.0, 0.0, 0.0])
            env.sim.reset_worlds(torch.tensor([False, True, False]), q, env.sim.joint_qd.clone())
        obs, _, done, _ = env.step(a)
    return rows


def test_builder_matches_the_env_policy_group_through_resets_and_gait_switches(recorded):
    worst = max(np.abs(env["policy"] - mine["policy"]).max() for env, mine, _ in recorded)
    assert worst <= TOL, worst
    flags = np.array([env["policy"][:, POLICY["is_gait_selected"]][:, 0] for env, _, _ in recorded])
    assert flags[[0, 50], 0].tolist() == [1.0, 1.0] and flags[1:50, 0].sum() == 0  # world 0: one episode
    assert any(d[1] for _, _, d in recorded[FLIP_AT + 1:FLIP_AT + 2])  # world 1 did restart
    hist = np.array([env["policy"][0, POLICY["selected_gait_history"]] for env, _, _ in recorded])
    assert len({tuple(h) for h in hist}) >= 3  # zeros, the first choice filling, the switch at step 50


def test_builder_matches_the_env_extero_group_and_its_40_hz_lidar(recorded):
    worst = max(np.abs(env["extero"] - mine["extero"]).max() for env, mine, _ in recorded)
    assert worst <= TOL, worst
    lidar = np.array([mine["lidar"] for _, mine, _ in recorded])
    assert np.all(lidar[:, :, :5] > -0.6)  # the near bins see the ground about 0.5 m below the base


def test_builder_depth_stack_matches_the_env(recorded):
    worst = max(np.abs(env["depth"] - mine["depth"]).max() for env, mine, _ in recorded)
    assert worst <= TOL, worst
    assert recorded[0][1]["depth"].shape == (N, 10, *DEPTH_OBS_HW)


def test_depth_preprocessing_equals_torch_bilinear_resize():
    rng = np.random.default_rng(1)
    img = rng.uniform(-0.5, 4.0, size=(2, 60, 106)).astype(np.float32)
    ref = env_preprocess_depth(torch.from_numpy(img), 3.0).numpy()
    assert np.abs(preprocess_depth(img, 3.0, DEPTH_OBS_HW) - ref).max() <= TOL


def _stepped_grid(rng):
    """A course of random steps and a wall across x (rows: y), 0.05 m cells."""
    nx, ny, res = 200, 60, 0.05
    steps = np.repeat(rng.uniform(-0.3, 0.4, size=nx // 20), 20)
    h = np.tile(steps, (ny, 1)).astype(np.float32) + rng.uniform(0, 0.02, size=(ny, nx)).astype(np.float32)
    h[:, 120:124] = 1.2  # a wall 4.5 m ahead: shadows behind it
    return height_grid(wp.array(h, dtype=wp.float32, device="cpu"), (-1.0, -1.5), res)


def test_lidar_binning_from_raw_ranges_equals_the_kernels_on_a_stepped_course():
    rng = np.random.default_rng(0)
    grid = _stepped_grid(rng)
    n = 6
    yaw, pitch, roll = rng.uniform(-0.3, 0.3, n), rng.uniform(-0.25, 0.25, n), rng.uniform(-0.2, 0.2, n)
    cy, sy, cp, sp, cr, sr = (f(a / 2) for a in (yaw, pitch, roll) for f in (np.cos, np.sin))
    q_wxyz = np.stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
                       cr * cp * sy - sr * sp * cy], axis=1)
    pos = np.stack([rng.uniform(0, 1, n), rng.uniform(-0.3, 0.3, n), rng.uniform(0.5, 0.8, n)], axis=1)
    lidar = Lidar2D(n, device="cpu")
    out = wp.zeros((n, 45), dtype=wp.float32, device="cpu")
    lidar.launch(grid, wp.array(pos.astype(np.float32), dtype=wp.vec3, device="cpu"),
                 wp.array(q_wxyz[:, [1, 2, 3, 0]].astype(np.float32), dtype=wp.quat, device="cpu"), out)
    ref = out.numpy()
    mine = lidar_bins(lidar.ranges.numpy(), q_wxyz)
    assert (ref == -2.0).any() and (ref > 0.0).any()  # shadows and the wall's top are in the scan
    assert np.abs(mine - ref).max() <= 1e-4  # float32 kernel hit points against float64 from the ranges


def test_torque_law_equals_the_pd_kernel_inside_and_beyond_the_envelope():
    spec, rng, n = _spec(), np.random.default_rng(2), 64
    q = spec.q_default_rad + rng.uniform(-0.8, 0.8, (n, 12))
    qd = rng.uniform(-50, 50, (n, 12))  # past the corner and the no-load speeds
    tau_dec, aux = rng.uniform(-150, 150, (n, 12)), rng.uniform(-10, 10, (n, 12))
    f32 = lambda x: wp.array(np.asarray(x, dtype=np.float32), dtype=wp.float32, device="cpu")  # noqa: E731
    joint_f = wp.zeros(n * 18, dtype=wp.float32, device="cpu")
    tau = wp.zeros((n, 12), dtype=wp.float32, device="cpu")
    q_flat = np.concatenate([np.zeros((n, 7)), q], axis=1).ravel()
    qd_flat = np.concatenate([np.zeros((n, 6)), qd], axis=1).ravel()
    wp.launch(pd_torque_kernel, dim=(n, 12), device="cpu",
              inputs=[wp.array(tau_dec.astype(np.float32), device="cpu"), wp.array(aux.astype(np.float32), device="cpu"),
                      f32(q_flat), f32(qd_flat), f32(spec.q_default_rad), f32(spec.torque_limit_Nm),
                      f32(spec.speed_limit_rad_s), f32(spec.no_load_speed_rad_s), spec.kp_Nm_per_rad,
                      spec.kd_Nms_per_rad, spec.a_scale_rad, 19, 7, 18, 6], outputs=[joint_f, tau])
    f = lambda x: np.asarray(x, dtype=np.float32).astype(np.float64)  # noqa: E731  the kernel's inputs
    mine = pd_torque(f(tau_dec), f(aux), f(q), f(qd), spec)
    assert np.abs(mine - tau.numpy()).max() <= 1e-3  # [N m] on torques up to 240: float32 rounding
    assert (np.abs(tau.numpy()) < spec.torque_limit_Nm - 1).any() and (np.abs(qd) > spec.no_load_speed_rad_s).any()


def test_heading_controller_equals_the_command_sampler():
    from apt_warp.env.commands import CommandSampler
    from apt_warp.env.config import CommandConfig

    cfg, n = CommandConfig(), 8
    c = CommandSampler(cfg, n, "cpu", torch.Generator())
    c.heading.copy_(torch.linspace(-3.0, 3.0, n))
    yaw = torch.linspace(2.9, -2.9, n)
    c.update_yaw_rate(yaw)
    mine = heading_yaw_rate(c.heading.numpy(), yaw.numpy(), cfg.heading_kp, cfg.max_yaw_rate_rad_s)
    assert np.abs(mine - c.vel[:, 2].numpy()).max() <= TOL
