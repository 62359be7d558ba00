"""The course as a Newton heightfield under SolverMuJoCo (MuJoCo contacts) on the CPU: HOUND robots
standing on flat ground, on a 0.9 m high-step platform and on a 1.26 m stair landing rest with
their feet on the surface -- no fall-through, right heights, right places."""

from contextlib import nullcontext

import numpy as np
import pytest
import warp as wp

from robots.hound import LEGS, MJCF_PATH, load_robot_spec
from terrains import TerrainConfig, generate_terrain
from terrains.newton_terrain import add_terrain, coarse_heightfield_meshes, contact_budget, heightfield_of

wp.config.quiet = True
N = 4  # fixed world count (kernel specialisation)
DT = 0.0025
STEPS = 320  # 0.8 s


@wp.kernel
def _hold_pose(q: wp.array(dtype=float), qd: wp.array(dtype=float), q_des: wp.array(dtype=float),
               joint_f: wp.array(dtype=float)):
    w, j = wp.tid()
    joint_f[w * 18 + 6 + j] = 300.0 * (q_des[j] - q[w * 19 + 7 + j]) - 8.0 * qd[w * 18 + 6 + j]


@pytest.fixture(scope="module")
def terrain():
    cfg = TerrainConfig(types=("flat", "stairs", "high_step"), levels=(11,), roughness=False, num_sections=1, border_m=1.0)
    return generate_terrain(cfg, device="cpu")


def test_heightfield_matches_grid_convention(terrain):
    hf, xform = heightfield_of(terrain)
    assert (hf.nrow, hf.ncol) == terrain.heights_np.shape
    lo, hi = terrain.bounds
    p = np.array(xform.p)
    np.testing.assert_allclose([p[0] - hf.hx, p[1] - hf.hy], lo[:2], atol=1e-6)
    np.testing.assert_allclose([p[0] + hf.hx, p[1] + hf.hy], hi[:2], atol=1e-6)
    world = hf.min_z + hf.data * (hf.max_z - hf.min_z)  # Newton's own de-normalisation
    np.testing.assert_allclose(world, terrain.heights_np, atol=1e-5)


def _ground_points(terrain):
    """Where the N robots stand: flat spawn, on the high-step platform, on a stair landing, flat again."""
    y = terrain.lane_center_y
    return np.array([
        [1.0, y(terrain.lane_index("flat", 11)), 0.0],  # flat spawn zone
        [terrain.obstacle_x(0) + 0.75, y(terrain.lane_index("high_step", 11)), 0.9],  # on the platform
        [terrain.obstacle_x(0) + 4 * 0.3 + 0.5, y(terrain.lane_index("stairs", 11)), 4 * 0.315],  # landing
        [1.0, y(terrain.lane_index("high_step", 11)), 0.0],
    ])


def _settle(terrain, ground, steps: int, coarse_mesh: bool = False):
    """N robots put on ``ground`` holding their default pose for ``steps`` physics steps (MuJoCo contacts,
    the steps replayed as a Warp graph); ``coarse_mesh``: finalize inside ``coarse_heightfield_meshes``.
    Returns the model and the last state."""
    import newton

    spec = load_robot_spec()
    robot = newton.ModelBuilder()
    robot.add_mjcf(str(MJCF_PATH), floating=True, enable_self_collisions=False)
    builder = newton.ModelBuilder()
    builder.replicate(robot, N)
    add_terrain(builder, terrain)
    with coarse_heightfield_meshes() if coarse_mesh else nullcontext():
        model = builder.finalize(device="cpu")
    q = model.joint_q.numpy().reshape(N, -1)
    q[:, 0:3] = ground + [0.0, 0.0, spec.nominal_base_height_m + 0.02]
    q[:, 3:7] = [0.0, 0.0, 0.0, 1.0]
    q[:, 7:] = spec.q_default_rad
    model.joint_q.assign(q.reshape(-1).astype(np.float32))

    s0, s1, control = model.state(), model.state(), model.control()
    newton.eval_fk(model, model.joint_q, model.joint_qd, s0)
    nconmax, njmax = contact_budget()
    solver = newton.solvers.SolverMuJoCo(model, use_mujoco_contacts=True, nconmax=nconmax, njmax=njmax)
    q_des = wp.array(spec.q_default_rad.astype(np.float32), dtype=float, device="cpu")

    def two_steps():
        for a, b in ((s0, s1), (s1, s0)):
            wp.launch(_hold_pose, dim=(N, 12), inputs=[a.joint_q, a.joint_qd, q_des, control.joint_f], device="cpu")
            solver.step(a, b, control, None, DT)

    two_steps()  # warm-up outside the capture
    with wp.ScopedCapture(device="cpu") as cap:
        two_steps()
    for _ in range(steps // 2 - 1):
        wp.capture_launch(cap.graph)
    return model, s0


def test_robots_rest_on_the_heightfield(terrain):
    spec = load_robot_spec()
    ground = _ground_points(terrain)
    for g in ground:  # the test's premise: the surface height under each robot, read off the grid
        assert terrain.height_at(g[0] + np.array([-0.35, 0.35]), g[1]) == pytest.approx(g[2], abs=1e-5)
    model, s0 = _settle(terrain, ground, STEPS)

    body_q = s0.body_q.numpy().reshape(N, model.body_count // N, 7)
    labels = [model.body_label[i].rsplit("/", 1)[-1] for i in range(model.body_count // N)]
    base_clearance = body_q[:, labels.index("base"), 2] - ground[:, 2]
    assert np.all((base_clearance > 0.40) & (base_clearance < 0.50)), base_clearance
    for leg in LEGS:
        tf = body_q[:, labels.index(f"{leg}_shank")]
        foot = np.array([wp.transform_point(wp.transform(wp.vec3(*t[:3]), wp.quat(*t[3:])),
                                            wp.vec3(0.0, 0.0, -spec.shank_length_m)) for t in tf])
        np.testing.assert_allclose(foot[:, 2] - ground[:, 2], spec.foot_radius_m, atol=0.005, err_msg=leg)
        # each foot stays under its hip: the robots did not slide off their platforms
        np.testing.assert_allclose(foot[:, :2], ground[:, :2] + spec.hfe_pos_b_m[LEGS.index(leg), :2], atol=0.05)


def test_the_coarse_stand_in_mesh_changes_no_physics(terrain):
    """SimConfig.heightfield_mesh off: Newton's triangle mesh of the heightfield is a 2 x 2 stand-in. MuJoCo's
    hfield, which is what collides, comes from the heightfield itself, so the robots settle bit for bit as with
    the full mesh."""
    import newton

    heights = terrain.heights_np.T
    full = newton.Mesh.create_heightfield(heights, extent_x=1.0, extent_y=1.0, ground_z=-1.0, compute_inertia=False)
    with coarse_heightfield_meshes():
        stand_in = newton.Mesh.create_heightfield(heights, extent_x=1.0, extent_y=1.0, ground_z=-1.0,
                                                  compute_inertia=False)
    assert len(stand_in.vertices) <= 16 < heights.size <= len(full.vertices)
    assert newton.Mesh.create_heightfield(heights, 1.0, 1.0, compute_inertia=False).vertices.shape == full.vertices.shape
    ground = _ground_points(terrain)
    runs = [_settle(terrain, ground, 80, coarse_mesh=c)[1].body_q.numpy() for c in (False, True)]
    np.testing.assert_array_equal(runs[0], runs[1])
