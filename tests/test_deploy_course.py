"""The course in plain MuJoCo (apt_warp/sim2sim/course.py): the hfield is the generated terrain grid,
and the robots start on their lanes as the env's reset puts them."""

import mujoco
import numpy as np
import pytest


@pytest.fixture(scope="module")
def course():
    from apt_warp.sim2sim.course import lane_terrain

    return lane_terrain("stairs", 5, num_robots=2, duration_s=1.0, speed_m_s=1.0, seed=3)


def _ray_down_z(model, data, xy: np.ndarray) -> np.ndarray:
    """Surface height under each (x, y) [m], cast from 5 m straight down at MuJoCo's ground group."""
    group = np.zeros(6, dtype=np.uint8)
    group[0] = 1
    geom = np.zeros(1, dtype=np.int32)
    return np.array([5.0 - mujoco.mj_ray(model, data, np.array([x, y, 5.0]), np.array([0.0, 0.0, -1.0]), group, 1,
                                         -1, geom) for x, y in xy])


def _triangle_z(h: np.ndarray, origin, res: float, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Height inside a cell on its triangles split along the (r, c)-(r+1, c+1) diagonal (the MuJoCo
    hfield's, kernels.height_samples.cell_triangle), from the vertex array alone."""
    gx, gy = (x - origin[0]) / res, (y - origin[1]) / res
    c, r = np.floor(gx).astype(int), np.floor(gy).astype(int)
    fx, fy = gx - c, gy - r
    h00, h11 = h[r, c], h[r + 1, c + 1]
    lower = h00 + fx * (h[r, c + 1] - h00) + fy * (h11 - h[r, c + 1])  # fy <= fx: p00, p10, p11
    upper = h00 + fy * (h[r + 1, c] - h00) + fx * (h11 - h[r + 1, c])  # fy > fx: p00, p11, p01
    return np.where(fy <= fx, lower, upper)


def test_mujoco_hfield_heights_equal_the_terrain_grid(course):
    from apt_warp.sim2sim.world import build_model

    model = build_model(terrain=course)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    h, res, (x0, y0) = course.heights_np.astype(np.float64), course.resolution_m, course.origin_xy
    assert np.ptp(h) > 0.1  # stairs: the test sees relief, not a plane
    rng = np.random.default_rng(0)
    r, c = rng.integers(0, course.nrow - 1, 300), rng.integers(0, course.ncol - 1, 300)
    at_vertices = _ray_down_z(model, data, np.stack([x0 + c * res, y0 + r * res], 1))
    np.testing.assert_allclose(at_vertices, h[r, c], atol=1e-5)
    x, y = x0 + (c + rng.uniform(0.05, 0.95, 300)) * res, y0 + (r + rng.uniform(0.05, 0.95, 300)) * res
    inside = _ray_down_z(model, data, np.stack([x, y], 1))
    np.testing.assert_allclose(inside, _triangle_z(h, (x0, y0), res, x, y), atol=1e-5)


def test_height_samples_read_the_grid_the_hfield_is_built_from(course):
    """A robot on a grid vertex with yaw 0: its 210 sample points are vertices (0.1 m is two cells), where
    the bilinear read, the vertex array and MuJoCo's surface agree."""
    from apt_warp.deploy.sensors import height_sample_points_w
    from apt_warp.sim2sim.world import MujocoRobots

    robots = MujocoRobots(1, terrain=course)
    res, (x0, y0) = course.resolution_m, course.origin_xy
    base = np.array([[x0 + 200 * res, y0 + 60 * res, 0.5]])  # 8 m along the lane: on the stairs
    pts = height_sample_points_w(base, np.array([[1.0, 0.0, 0.0, 0.0]]))[0]
    col, row = np.rint((pts[:, 0] - x0) / res).astype(int), np.rint((pts[:, 1] - y0) / res).astype(int)
    z = robots.terrain_z(pts[None])[0]
    np.testing.assert_allclose(z, course.heights_np[row, col], atol=1e-6)
    np.testing.assert_allclose(z, _ray_down_z(robots.model, robots.datas[0], pts), atol=1e-5)
    assert np.ptp(z) > 0.05


def test_robots_spawn_on_their_lanes_with_the_feet_just_clear(course):
    from apt_warp.sim2sim.world import MujocoRobots
    from robots import FOOT_SHAPE_NAMES

    robots = MujocoRobots(3, terrain=course, seed=1)
    lane_w = course.config.lane_width_m
    pos = robots.base_pos()
    np.testing.assert_allclose(pos[:, 1], (np.array([0, 1, 0]) + 0.5) * lane_w)  # replica i % 2
    np.testing.assert_allclose(pos[:, 0], 0.5 * course.config.spawn_length_m)
    feet = [robots.model.geom(n).id for n in FOOT_SHAPE_NAMES]
    for d in robots.datas:
        bottom = d.geom_xpos[feet, 2] - robots.model.geom_size[feet, 0]
        clearance = bottom - course.height_at(d.geom_xpos[feet, 0], d.geom_xpos[feet, 1])
        assert clearance.min() >= 0.005 - 1e-9 and clearance.min() < 0.1, clearance
