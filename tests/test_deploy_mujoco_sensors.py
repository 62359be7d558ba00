"""The student's sensors rendered in plain MuJoCo (apt_warp/sim2sim/world.py on the kit's geometry,
apt_warp/deploy/sensors.py) against closed-form scenes: the head camera's depth over a plane, the
LiDAR's ranges to a plane and to a wall, and the kit's bins of a plane."""

import mujoco
import numpy as np
import pytest

from kernels.sensor_layout import DepthCameraConfig, LidarConfig

H = 0.45  # base height above the floor [m]


def _place(robots, xyz, yaw: float) -> None:
    d = robots.datas[0]
    d.qpos[:3] = xyz
    d.qpos[3:7] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
    mujoco.mj_forward(robots.model, d)


def _wall_course(x_wall_m: float, top_m: float, res: float = 0.05):
    """A plane with a wall: heights 0 up to the vertex column before ``x_wall_m``, ``top_m`` from it on
    (one cell of ramp between), x in [-2, 6], y in [-2, 2] m."""
    from terrains.config import TerrainConfig
    from terrains.terrain import Terrain

    x = -2.0 + res * np.arange(161)
    heights = np.where(x >= x_wall_m - 1e-9, top_m, 0.0)[None].repeat(81, axis=0).astype(np.float32)
    cfg = TerrainConfig(types=("flat",), levels=(0,), resolution_m=res)
    return Terrain(config=cfg, heights_np=heights, heights=None, origin_xy=(-2.0, -2.0), lanes=None,
                   lane_origins=np.zeros((1, 3), np.float32), layout={}, device="cpu")


@pytest.mark.parametrize("yaw", [0.0, 0.7])
def test_depth_image_of_a_plane_matches_the_pinhole_closed_form(yaw):
    from apt_warp.sim2sim.world import MujocoRobots

    cfg = DepthCameraConfig()
    robots = MujocoRobots(1)
    _place(robots, [0.3, -0.2, H], yaw)
    depth = robots.depth_images(cfg)[0]
    # pixel row r looks down by atan(v) more than the axis, v = (r + 0.5 - H/2) / f; along the optical
    # axis the floor is (camera height) / (sin(pitch) + v cos(pitch)) away, the same across the row
    pitch = np.deg2rad(cfg.pitch_down_deg)
    v = (np.arange(cfg.height) + 0.5 - 0.5 * cfg.height) / cfg.focal_px
    down = np.sin(pitch) + v * np.cos(pitch)
    expect = np.where(down > 0, (H + cfg.pos_b[2]) / np.where(down > 0, down, 1.0), np.inf)
    expect = np.where(expect <= cfg.far_m, expect, cfg.far_m)
    np.testing.assert_allclose(depth, np.broadcast_to(expect[:, None], depth.shape), atol=1e-6)
    assert depth.min() < 0.6 and (depth == cfg.far_m).any()  # sees the ground near and the far clip


def test_lidar_ranges_to_a_plane_and_its_bins_read_the_base_height():
    from apt_warp.deploy.sensors import lidar_bins
    from apt_warp.sim2sim.world import MujocoRobots

    cfg = LidarConfig()
    robots = MujocoRobots(1)
    _place(robots, [0.0, 0.0, H], 0.4)
    ranges = robots.lidar_ranges(np.array([True]))[0]
    e = cfg.beam_angles_rad()
    zs = H + cfg.sensor_pos_b[2]
    hit = np.where(np.sin(e) < 0, -zs / np.where(np.sin(e) < 0, np.sin(e), -1.0), np.inf)
    np.testing.assert_allclose(ranges, np.where(hit <= cfg.max_range_m, hit, -1.0), atol=1e-6)
    bins = lidar_bins(ranges[None], robots.base_quat_wxyz(), cfg)[0]
    np.testing.assert_allclose(bins, -H, atol=1e-6)  # flat ground: the floor, H below the base, in every bin


def test_lidar_ranges_to_a_wall_at_a_known_distance():
    from apt_warp.sim2sim.world import MujocoRobots

    cfg, x_wall, top, yaw = LidarConfig(), 2.0, 1.5, 0.3
    robots = MujocoRobots(1, terrain=_wall_course(x_wall, top))
    _place(robots, [0.0, 0.0, H], yaw)
    ranges = robots.lidar_ranges(np.array([True]))[0]
    e = cfg.beam_angles_rad()
    xs, zs = cfg.sensor_pos_b[0] * np.cos(yaw), H + cfg.sensor_pos_b[2]
    slope, x0 = top / 0.05, x_wall - 0.05  # the face: z = slope (x - x0) over the last cell before the wall
    t_wall = (slope * (xs - x0) - zs) / (np.sin(e) - slope * np.cos(e) * np.cos(yaw))
    t_floor = np.where(np.sin(e) < 0, -zs / np.where(np.sin(e) < 0, np.sin(e), -1.0), np.inf)
    x_floor = xs + t_floor * np.cos(e) * np.cos(yaw)
    expect = np.where(x_floor < x0, t_floor, t_wall)
    np.testing.assert_allclose(ranges, expect, atol=1e-5)
    assert (x_floor >= x0).sum() > 100  # most beams see the wall
