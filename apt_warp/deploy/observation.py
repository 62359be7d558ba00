"""The graph inputs of N robots from their raw readings: every history, flag and clock of the env's
observation (apt_warp/env/observations.py, buffers.py), in numpy.

Per policy step: :meth:`ObservationBuilder.observe` with this step's readings, run the graph, then
:meth:`ObservationBuilder.record_action` with its ``action_mean``. :meth:`~ObservationBuilder.reset`
marks robots whose next readings start an episode. docs/deploy.md lists every field's convention.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from apt_warp.deploy.gait import GaitSchedule
from apt_warp.deploy.sensors import height_samples, lidar_bins, preprocess_depth, projected_gravity
from apt_warp.deploy.spec import PolicySpec
from apt_warp.layouts import ACTION, ESTIMATED_FIELDS, LATENT_DIM, NUM_LIDAR_BINS, POLICY
from robots import NUM_JOINTS

OBS_CLIP = 100.0  # the env's sanitising clip (apt_warp.env.observations.OBS_CLIP)
HIST = 3  # slots t, t-1, t-2


@dataclass
class Readings:
    """One policy step's raw readings of N robots, SI units, project joint order."""

    joint_pos_rad: np.ndarray  # [N, 12] absolute joint angles
    joint_vel_rad_s: np.ndarray  # [N, 12]
    joint_torque_Nm: np.ndarray  # [N, 12] torque applied at the last 400 Hz tick (after the motor limits)
    base_quat_wxyz: np.ndarray  # [N, 4] IMU orientation, base -> world, z up
    base_ang_vel_b_rad_s: np.ndarray  # [N, 3] gyro, base frame
    command: np.ndarray  # [N, 3] (vx [m/s], vy [m/s], yaw rate [rad/s]), base frame
    terrain_z_m: np.ndarray | None = None  # [N, 210] terrain height at sensors.height_sample_points_w (teacher)
    base_z_m: np.ndarray | None = None  # [N] base height in the terrain's frame (teacher)
    lidar_ranges_m: np.ndarray | None = None  # [N, R] a fresh scan along the beams (None: no new scan)
    lidar_scanned: np.ndarray | None = None  # [N] bool: the rows of lidar_ranges_m that are fresh (default all)
    depth_m: np.ndarray | None = None  # [N, H, W] head-camera depth along the optical axis (student)


def _push(hist: np.ndarray, value: np.ndarray) -> None:
    hist[:, 1:] = hist[:, :-1].copy()
    hist[:, 0] = value


class ObservationBuilder:
    """Keeps the histories, gait schedule, last LiDAR profile and depth stack of ``num_robots`` robots."""

    def __init__(self, spec: PolicySpec, num_robots: int = 1) -> None:
        n = self.num_robots = int(num_robots)
        self.spec = spec
        self.gait = GaitSchedule(n, spec.gait_switch_period_steps, spec.gait_threshold)
        self.q_hist, self.qd_hist, self.torque_hist = (np.zeros((n, HIST, NUM_JOINTS)) for _ in range(3))
        self.latent_hist, self.aux_hist = np.zeros((n, HIST, LATENT_DIM)), np.zeros((n, HIST, NUM_JOINTS))
        self.lidar = np.zeros((n, NUM_LIDAR_BINS))
        self.lidar_known = np.zeros(n, dtype=bool)
        self.depth = None  # [N, F, h, w] newest first, made at the first image
        self.starting = np.ones(n, dtype=bool)  # the next readings are an episode's first

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Robots in ``mask`` [N] bool (default all) start an episode with their next readings:
        no actions, trot held, gait clock at step 0; their first readings fill the angle history,
        the rate and torque histories start at zero, the depth stack at the first image."""
        m = np.ones(self.num_robots, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        self.starting |= m
        self.gait.reset(m)
        self.latent_hist[m] = 0.0
        self.aux_hist[m] = 0.0
        self.lidar_known[m] = False

    def observe(self, r: Readings) -> dict[str, np.ndarray]:
        """This step's graph inputs (float32): ``policy`` [N, 171] always; ``extero`` [N, 255] with
        height samples; ``lidar`` [N, 45] once a scan was given; ``depth`` [N, F, h, w] with images."""
        s = self.starting
        for hist, value in ((self.q_hist, r.joint_pos_rad), (self.qd_hist, r.joint_vel_rad_s),
                            (self.torque_hist, r.joint_torque_Nm)):
            _push(hist, value)
        self.q_hist[s] = np.asarray(r.joint_pos_rad)[s, None]
        self.qd_hist[s] = 0.0
        self.torque_hist[s] = 0.0
        out = {"policy": self._policy(r)}
        if r.lidar_ranges_m is not None:
            fresh = np.ones(self.num_robots, dtype=bool) if r.lidar_scanned is None else np.asarray(r.lidar_scanned)
            if fresh.any():
                self.lidar[fresh] = lidar_bins(np.asarray(r.lidar_ranges_m)[fresh], np.asarray(r.base_quat_wxyz)[fresh],
                                               self.spec.lidar)
            self.lidar_known |= fresh
        if self.lidar_known.all():
            out["lidar"] = self.lidar.astype(np.float32)
        elif r.terrain_z_m is not None or self.lidar_known.any():
            raise ValueError("a robot starting an episode needs a LiDAR scan in its first readings "
                             f"(robots without one: {np.flatnonzero(~self.lidar_known).tolist()})")
        if r.terrain_z_m is not None:
            heights = height_samples(np.asarray(r.terrain_z_m), np.asarray(r.base_z_m))
            out["extero"] = np.concatenate([heights, self.lidar], axis=1).astype(np.float32)
        if r.depth_m is not None:
            out["depth"] = self._push_depth(r.depth_m)
        self.starting[:] = False
        return {k: _sanitize(v) for k, v in out.items()}

    def _policy(self, r: Readings) -> np.ndarray:
        g, q0 = self.gait, self.spec.q_default_rad
        values = {
            "base_ang_vel_b": r.base_ang_vel_b_rad_s, "command_vel": r.command,
            "projected_gravity": projected_gravity(np.asarray(r.base_quat_wxyz, dtype=np.float64)),
            "joint_pos": self.q_hist[:, 0] - q0, "joint_vel": self.qd_hist[:, 0],
            "joint_pos_hist2": self.q_hist[:, 2] - q0, "joint_vel_hist2": self.qd_hist[:, 2],
            "joint_torque": self.torque_hist[:, 0], "joint_torque_hist2": self.torque_hist[:, 2],
            "aux_action": self.aux_hist[:, 0], "aux_action_hist2": self.aux_hist[:, 2],
            "selected_gait_history": g.psi_history, "gait_output_history": g.gait_output_history,
            "latent_action": self.latent_hist[:, 0], "latent_action_hist2": self.latent_hist[:, 2],
            "is_gait_selected": g.switch_due().astype(np.float64), "gait_output": g.gait_output,
        }
        out = np.zeros((self.num_robots, POLICY.dim))
        for name, sl in POLICY.slices.items():
            if name not in ESTIMATED_FIELDS:  # the estimator's slots: zero, the graph fills them
                out[:, sl] = np.asarray(values[name]).reshape(self.num_robots, -1)
        return out.astype(np.float32)

    def _push_depth(self, depth_m: np.ndarray) -> np.ndarray:
        """Preprocess and stack this step's images, newest first; a starting robot's whole stack is its image."""
        sp = self.spec
        frame = preprocess_depth(depth_m, sp.depth_camera.far_m, sp.depth_hw)
        if self.depth is None:
            self.depth = np.repeat(frame[:, None], sp.depth_frames, axis=1)
        self.depth[:, 1:] = self.depth[:, :-1].copy()
        self.depth[:, 0] = frame
        self.depth[self.starting] = frame[self.starting, None]
        return self.depth.astype(np.float32)

    def record_action(self, action_mean: np.ndarray) -> np.ndarray:
        """Take the graph's ``action_mean`` [N, 29]: clamped to +-``action_clip`` (NaN -> 0) as the env
        does, its latent and aux pushed into their histories and its gait output into the gait
        schedule. Returns the clamped action."""
        a = np.clip(np.nan_to_num(np.asarray(action_mean, dtype=np.float64), nan=0.0), -self.spec.action_clip,
                    self.spec.action_clip)
        logit = a[:, ACTION["gait_logit"]].reshape(-1)
        self.gait.advance(1.0 / (1.0 + np.exp(-logit)))
        _push(self.latent_hist, a[:, ACTION["latent"]])
        _push(self.aux_hist, a[:, ACTION["aux"]])
        return a


def _sanitize(x: np.ndarray) -> np.ndarray:
    """As the env: NaN -> 0, everything clipped to +-100."""
    return np.clip(np.nan_to_num(x, nan=0.0, posinf=OBS_CLIP, neginf=-OBS_CLIP), -OBS_CLIP, OBS_CLIP)
