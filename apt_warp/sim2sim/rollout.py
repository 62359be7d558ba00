"""One sim-to-sim run: a fixed command, N robots in MuJoCo, the exported graph (the teacher's on height
samples and LiDAR, or the student's on depth images and LiDAR, its GRU state carried by the
controller) driving them through :class:`apt_warp.deploy.Controller`, measured per agent as
:func:`apt_warp.eval.rollout.rollout` does (the metrics are :mod:`apt_warp.eval.metrics`'). Options degrade the loop to show the margin: the
observation one or more policy steps late, sensor noise, and a torque applied some 400 Hz ticks late."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from apt_warp.deploy import Controller, Readings
from apt_warp.deploy.sensors import heading_yaw_rate, height_sample_points_w, yaw_rad
from apt_warp.eval.metrics import command_direction_w, positive_power_W
from apt_warp.sim2sim.world import MujocoRobots, WorldConfig
from kernels.sensor_layout import advance_scan_clocks, scan_phases

# One standard deviation of the sensor noise at --noise 1 (a plausible robot: encoders, gyro, LiDAR).
NOISE_STD = {"joint_pos_rad": 0.01, "joint_vel_rad_s": 0.3, "base_ang_vel_b_rad_s": 0.05, "lidar_ranges_m": 0.02,
             "terrain_z_m": 0.02}


@dataclass(frozen=True)
class Sim2SimCase:
    """The command (vx, vy [m/s] base frame; heading [rad] world) and the loop's degradations."""

    vx_m_s: float = 1.0
    vy_m_s: float = 0.0
    heading_rad: float = 0.0
    latency_steps: int = 0  # the graph sees the readings of this many policy steps ago
    noise: float = 0.0  # sensor noise in units of NOISE_STD
    torque_delay_ticks: int = 0  # a torque computed at a 400 Hz tick is applied this many ticks later

    @property
    def speed_m_s(self) -> float:
        return float(np.hypot(self.vx_m_s, self.vy_m_s))


def read(robots: MujocoRobots, ctl: Controller, case: Sim2SimCase, torque_Nm: np.ndarray, scanned: np.ndarray,
         rng: np.random.Generator) -> Readings:
    """What the robots' sensors report now (the torque is the one applied at the last tick)."""
    spec, q = ctl.spec, robots.base_quat_wxyz()
    pos = robots.base_pos()
    yaw_rate = heading_yaw_rate(case.heading_rad, yaw_rad(q), spec.heading_kp, spec.max_yaw_rate_rad_s)
    n = len(pos)
    command = np.stack([np.full(n, case.vx_m_s), np.full(n, case.vy_m_s), yaw_rate], axis=1)
    teacher, student = "extero" in ctl.input_names, "depth" in ctl.input_names  # the graph's exteroception
    r = Readings(joint_pos_rad=robots.joint_pos(), joint_vel_rad_s=robots.joint_vel(), joint_torque_Nm=torque_Nm.copy(),
                 base_quat_wxyz=q, base_ang_vel_b_rad_s=robots.gyro_b(), command=command,
                 terrain_z_m=robots.terrain_z(height_sample_points_w(pos, q)) if teacher else None,
                 base_z_m=pos[:, 2] if teacher else None, lidar_ranges_m=robots.lidar_ranges(scanned),
                 lidar_scanned=scanned, depth_m=robots.depth_images(spec.depth_camera) if student else None)
    if case.noise > 0:
        for name, std in NOISE_STD.items():
            v = getattr(r, name)
            if v is None:
                continue
            noisy = v + case.noise * std * rng.standard_normal(v.shape)
            setattr(r, name, np.where(np.isfinite(v) & (v > 0) if name == "lidar_ranges_m" else True, noisy, v))
    return r


def run_sim2sim(onnx_path, case: Sim2SimCase, num_robots: int, num_steps: int, seed: int = 0,
                world: WorldConfig = WorldConfig(), terminations=None, terrain=None,
                usd_path=None) -> dict[str, np.ndarray]:
    """``num_steps`` policy steps on the plane or on ``terrain``'s lanes (a one-lane course,
    :func:`apt_warp.sim2sim.course.lane_terrain`); per agent [N] the keys ``apt_warp.eval.metrics.summarize_run`` takes
    (``survived``, ``time_survived_s``, ``distance_m`` along the command, ``energy_J``, ``bound_steps``,
    ``alive_steps``) and ``displacement_m``. A robot counts until the first step after which it has
    fallen (``MujocoRobots.fallen``, the env's limits ``terminations``: a ``TerminationConfig``), and is
    frozen from then on. ``usd_path``: also write the run there as a USD stage (frame 0 the spawn,
    frame k the state after step k; :mod:`apt_warp.sim2sim.usd`). Energy is sampled as in the eval:
    the last tick's torque times the joint
    velocity after the step, times the policy dt."""
    if terminations is None:
        from apt_warp.env.config import TerminationConfig

        terminations = TerminationConfig()
    rng = np.random.default_rng(seed)
    robots = MujocoRobots(num_robots, world, seed, terrain)
    ctl = Controller(onnx_path, num_robots)
    spec, n, dt = ctl.spec, num_robots, ctl.spec.policy_dt_s
    along = command_direction_w(case.vx_m_s, case.vy_m_s, case.heading_rad)
    clock, per_step = scan_phases(n), spec.lidar.scans_per_step(dt)
    applied = np.zeros((n, 12))
    pending = deque([np.zeros((n, 12))] * case.torque_delay_ticks)
    alive = np.ones(n, dtype=bool)
    stats = {k: np.zeros(n) for k in ("energy_J", "bound_steps", "alive_steps")}
    start_xy = robots.base_pos()[:, :2].copy()
    last_xy = start_xy.copy()
    usd = None
    if usd_path is not None:
        from apt_warp.sim2sim.usd import MujocoUsdRecorder

        usd = MujocoUsdRecorder(usd_path, robots, 1.0 / dt)
        usd.add_frame(ctl.psi)
    ctl.reset()
    first = read(robots, ctl, case, applied, np.ones(n, dtype=bool), rng)
    seen = deque([first] * (case.latency_steps + 1), maxlen=case.latency_steps + 1)
    for _ in range(num_steps):
        ctl.act(seen[0])
        for _ in range(spec.decimation):
            pending.append(ctl.torque(robots.joint_pos(), robots.joint_vel()))
            applied = pending.popleft()
            for i in np.flatnonzero(alive):
                robots.step(i, applied[i])
        alive &= ~robots.fallen(terminations.max_roll_rad, terminations.max_pitch_rad, terminations.min_base_height_m)
        ok = alive.astype(np.float64)
        stats["energy_J"] += positive_power_W(applied, robots.joint_vel()) * ok * dt
        stats["bound_steps"] += ctl.psi * ok
        stats["alive_steps"] += ok
        last_xy = np.where(alive[:, None], robots.base_pos()[:, :2], last_xy)
        scanned = advance_scan_clocks(clock, per_step) if per_step is not None else np.ones(n, dtype=bool)
        seen.append(read(robots, ctl, case, applied, scanned, rng))
        if usd is not None:
            usd.add_frame(ctl.psi)
    if usd is not None:
        usd.close()
    return {"survived": alive.astype(np.float64), "distance_m": (last_xy - start_xy) @ along,
            "displacement_m": np.linalg.norm(last_xy - start_xy, axis=1), **stats,
            "time_survived_s": stats["alive_steps"] * dt, "latent_clipped_steps": np.array(ctl.latent_clipped_steps)}
