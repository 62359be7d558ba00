"""N HOUND robots in plain MuJoCo (one model, one MjData each): ``robots/hound.xml`` with a floor (a
plane, or a course's lanes as a heightfield, :mod:`apt_warp.sim2sim.course`), friction 0.85 on the
floor and the feet, torques applied through ``qfrc_applied`` (the MJCF has no actuators), and what a
robot's sensors would read: joints, IMU, the terrain under the height samples (the course's bilinear
grid height, as the env reads it), the 2D LiDAR's ranges and the head camera's depth image
(``mj_multiRay`` on the floor's geom group)."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from apt_warp.deploy.sensors import depth_camera_rays_w, lidar_beam_dirs_w, quat_rotate
from apt_warp.sim2sim.course import add_hfield, lane_origins
from kernels.sensor_layout import DepthCameraConfig, LidarConfig
from robots import FOOT_SHAPE_NAMES, MJCF_PATH, NUM_JOINTS, THIGH_SHAPE_NAMES, TRUNK_SHAPE_NAME
from terrains.terrain import Terrain

GROUND_GROUP = 0  # the floor's geom group: the only one the LiDAR sees (robot geoms are groups 1 and 3)
FREE_Q, FREE_V = 7, 6


@dataclass(frozen=True)
class WorldConfig:
    friction: float = 0.85  # floor and feet (the paper's evaluation friction; hound.xml's default is 1.0)
    solver_iterations: int = 20  # as SimConfig: Newton's SolverMuJoCo settings
    ls_iterations: int = 10
    spawn_foot_clearance_m: float = 0.005  # as RandomizationConfig
    init_joint_noise_rad: float = 0.1
    init_yaw_range_rad: tuple[float, float] = (-0.3, 0.3)


def build_model(cfg: WorldConfig = WorldConfig(), terrain: Terrain | None = None) -> mujoco.MjModel:
    """hound.xml plus a floor: the plane z = 0, or ``terrain`` as a heightfield (MuJoCo takes the larger
    friction of a pair: both set)."""
    spec = mujoco.MjSpec.from_file(str(MJCF_PATH))
    if terrain is None:
        floor = spec.worldbody.add_geom()
        floor.name, floor.type, floor.size = "floor", mujoco.mjtGeom.mjGEOM_PLANE, [0.0, 0.0, 0.05]
    else:
        floor = add_hfield(spec, terrain, "floor")
    floor.group, floor.contype, floor.conaffinity = GROUND_GROUP, 1, 1
    floor.friction = [cfg.friction, 0.005, 0.0001]
    for name in FOOT_SHAPE_NAMES:
        spec.geom(name).friction = [cfg.friction, 0.005, 0.0001]
    for g in spec.geoms:  # no self-collisions (Newton's import: enable_self_collisions=False): the robot's
        if g.name != "floor":  # geoms collide with the floor only (hound.xml would let a thigh hit the trunk)
            g.conaffinity = 0
    m = spec.compile()
    m.opt.iterations, m.opt.ls_iterations = cfg.solver_iterations, cfg.ls_iterations
    m.opt.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    m.opt.solver = mujoco.mjtSolver.mjSOL_NEWTON
    return m


class MujocoRobots:
    """The robots' MjData, their spawn, stepping under given joint torques, and their sensor readings."""

    def __init__(self, num_robots: int, cfg: WorldConfig = WorldConfig(), seed: int = 0,
                 terrain: Terrain | None = None) -> None:
        self.cfg, self.terrain, self.model = cfg, terrain, build_model(cfg, terrain)
        self.datas = [mujoco.MjData(self.model) for _ in range(num_robots)]
        self.lidar = LidarConfig()
        self._group = np.zeros(6, dtype=np.uint8)
        self._group[GROUND_GROUP] = 1
        m = self.model
        self.floor_id = m.geom("floor").id
        self.body_geoms = {m.geom(n).id for n in (TRUNK_SHAPE_NAME, *THIGH_SHAPE_NAMES)}
        self.q_lower, self.q_upper = m.jnt_range[1:, 0].copy(), m.jnt_range[1:, 1].copy()
        self.spawn(np.random.default_rng(seed))

    def spawn(self, rng: np.random.Generator) -> None:
        """As the env's reset: the standing keyframe (its base height above the spawn point) with the
        reset noise (yaw, joint angles), lifted where the lowest foot would clear the terrain under it by
        less than ``spawn_foot_clearance_m``. Spawn points: a course's lane origins
        (:func:`~apt_warp.sim2sim.course.lane_origins`), on the plane (0, 2 i) [m] (robots never meet)."""
        m, c, n = self.model, self.cfg, len(self.datas)
        key = m.key("stand").id
        feet = [m.geom(name).id for name in FOOT_SHAPE_NAMES]
        origins = lane_origins(self.terrain, n) if self.terrain is not None else \
            np.stack([np.zeros(n), 2.0 * np.arange(n), np.zeros(n)], axis=1)
        for i, d in enumerate(self.datas):
            mujoco.mj_resetDataKeyframe(m, d, key)
            yaw = rng.uniform(*c.init_yaw_range_rad)
            d.qpos[:3] = origins[i] + [0.0, 0.0, m.key_qpos[key][2]]
            d.qpos[3:7] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
            q = d.qpos[FREE_Q:] + rng.uniform(-c.init_joint_noise_rad, c.init_joint_noise_rad, NUM_JOINTS)
            d.qpos[FREE_Q:] = np.clip(q, self.q_lower, self.q_upper)
            mujoco.mj_kinematics(m, d)
            foot = np.array([d.geom_xpos[g] for g in feet])
            clearance = foot[:, 2] - m.geom_size[feet, 0] - self.terrain_z(foot[:, :2])
            d.qpos[2] += max(0.0, c.spawn_foot_clearance_m - float(clearance.min()))
            mujoco.mj_forward(m, d)

    def step(self, i: int, torque_Nm: np.ndarray) -> None:
        """One physics tick of robot ``i`` under the joint torques [12] [N m]."""
        d = self.datas[i]
        d.qfrc_applied[FREE_V:] = torque_Nm
        mujoco.mj_step(self.model, d)

    # ---------------------------------------------------------------- readings
    def joint_pos(self) -> np.ndarray:
        return np.stack([d.qpos[FREE_Q:] for d in self.datas])

    def joint_vel(self) -> np.ndarray:
        return np.stack([d.qvel[FREE_V:] for d in self.datas])

    def base_pos(self) -> np.ndarray:
        return np.stack([d.qpos[:3] for d in self.datas])

    def base_quat_wxyz(self) -> np.ndarray:
        return np.stack([d.qpos[3:7] / np.linalg.norm(d.qpos[3:7]) for d in self.datas])

    def gyro_b(self) -> np.ndarray:
        """The base's angular rate in the base frame [rad/s] (a free joint's qvel[3:6] is body-local)."""
        return np.stack([d.qvel[3:6] for d in self.datas])

    def terrain_z(self, points_w: np.ndarray) -> np.ndarray:
        """Terrain height [...] [m] at world points [..., 2]: the course's bilinear grid height (what the
        env's height samples and heights above the terrain read), or 0 on the plane."""
        if self.terrain is None:
            return np.zeros(points_w.shape[:-1])
        return self.terrain.height_at(points_w[..., 0], points_w[..., 1])

    def cast(self, i: int, origin_w: np.ndarray, dirs_w: np.ndarray, cutoff_m: float) -> np.ndarray:
        """Distances [R] [m] along unit rays [R, 3] from ``origin_w`` [3] to the floor (its geom group
        only: a robot does not see itself) in robot ``i``'s world; -1 where nothing lies within ``cutoff_m``."""
        nray = len(dirs_w)
        geomid, dist = np.zeros(nray, dtype=np.int32), np.zeros(nray)
        mujoco.mj_multiRay(self.model, self.datas[i], origin_w, np.ascontiguousarray(dirs_w).ravel(), self._group, 1, -1,
                           geomid, dist, None, nray, cutoff_m)
        return np.where((geomid >= 0) & (dist <= cutoff_m), dist, -1.0)

    def lidar_ranges(self, which: np.ndarray) -> np.ndarray:
        """Beam ranges [N, R] [m] of the robots in ``which`` [N] bool (-1: no return within range; rows
        of the others are nan)."""
        q = self.base_quat_wxyz()
        dirs = lidar_beam_dirs_w(q, self.lidar)
        origin = self.base_pos() + quat_rotate(q, np.broadcast_to(np.asarray(self.lidar.sensor_pos_b), q.shape[:-1] + (3,)))
        out = np.full(dirs.shape[:2], np.nan)
        for i in np.flatnonzero(which):
            out[i] = self.cast(i, origin[i], dirs[i], self.lidar.max_range_m)
        return out

    def depth_images(self, cfg: DepthCameraConfig) -> np.ndarray:
        """The head camera's depth [N, H, W] [m] along the optical axis, as the env's camera renders it:
        the floor only, ``far_m`` where no surface lies within ``far_m`` of depth; row 0 at the top."""
        origin, dirs, cos = depth_camera_rays_w(self.base_pos(), self.base_quat_wxyz(), cfg)
        cutoff = cfg.far_m / float(cos.min())  # the longest ray that can still be within far_m of depth
        out = np.empty((len(self.datas), cfg.height * cfg.width))
        for i in range(len(self.datas)):
            dist = self.cast(i, origin[i], dirs[i], cutoff)
            depth = dist * cos
            out[i] = np.where((dist >= 0) & (depth <= cfg.far_m), depth, cfg.far_m)
        return out.reshape(-1, cfg.height, cfg.width)

    def fallen(self, max_roll_rad: float, max_pitch_rad: float, min_base_height_m: float) -> np.ndarray:
        """[N] bool: the env's termination rules a MuJoCo run can see: trunk or thigh touching the
        floor, |roll| or |pitch| past its limit, the base below its minimum height above the terrain
        under it, a joint beyond its range."""
        out = np.zeros(len(self.datas), dtype=bool)
        base_height = self.base_pos()[:, 2] - self.terrain_z(self.base_pos()[:, :2])
        for i, d in enumerate(self.datas):
            w, x, y, z = d.qpos[3:7] / np.linalg.norm(d.qpos[3:7])
            roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
            pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1, 1))
            touch = any({int(c.geom1), int(c.geom2)} & self.body_geoms for c in d.contact[:d.ncon])
            q = d.qpos[FREE_Q:]
            out[i] = touch or abs(roll) > max_roll_rad or abs(pitch) > max_pitch_rad or base_height[i] < min_base_height_m \
                or bool(np.any((q < self.q_lower) | (q > self.q_upper))) or not np.all(np.isfinite(d.qpos))
        return out
