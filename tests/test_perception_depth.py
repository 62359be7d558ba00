"""Depth camera (kernels/depth_camera.py) against a closed form on flat ground, against Warp's BVH
ray query on a random surface, and against Newton's SensorCamera where both triangulate alike."""

import math
import types

import numpy as np
import pytest
import warp as wp

from kernels.depth_camera import DepthCamera
from kernels.height_samples import height_grid
from kernels.sensor_layout import DepthCameraConfig
from reference_mesh import heightfield_mesh

wp.config.quiet = True
CFG = DepthCameraConfig()


def _quat(roll, pitch, yaw):  # xyzw of R = Rz(yaw) Ry(pitch) Rx(roll)
    cr, sr, cp, sp = math.cos(roll / 2), math.sin(roll / 2), math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy]


def _rot(q):
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _camera_rays_w(cfg, pos, quat):
    """Per world: optical centre (3,), camera-to-world rotation (3, 3) and the pixel rays in the world
    frame (H, Wd, 3), built from the pinhole model directly (pixel centres, square pixels)."""
    f = 0.5 * cfg.height / math.tan(math.radians(cfg.vfov_deg) / 2)
    u = (np.arange(cfg.width) + 0.5 - cfg.width / 2) / f
    v = (np.arange(cfg.height) + 0.5 - cfg.height / 2) / f
    d = np.stack(np.broadcast_arrays(1.0, -u[None, :], -v[:, None]), axis=-1)  # x forward, y left, z up
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    a = math.radians(cfg.pitch_down_deg)
    mount = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])  # Ry(a)
    r = _rot(quat) @ mount
    return np.asarray(pos) + _rot(quat) @ np.asarray(cfg.pos_b), r, d @ r.T, d


def _render(h, origin, res, poses, cfg=CFG, active=None, out=None):
    grid = height_grid(wp.array(h, dtype=wp.float32, device="cpu"), origin, res)
    w = len(poses)
    pos = wp.array(np.array([p for p, _ in poses], np.float32), dtype=wp.vec3, device="cpu")
    quat = wp.array(np.array([q for _, q in poses], np.float32), dtype=wp.quat, device="cpu")
    if out is None:
        out = wp.zeros((w, cfg.height, cfg.width), dtype=wp.float32, device="cpu")
    DepthCamera(cfg, device="cpu").launch(grid, pos, quat, out, active)
    return out.numpy()


def test_flat_ground_reads_the_closed_form_depth_and_far_above_the_horizon():
    z0 = 0.1
    h = np.full((80, 120), z0, dtype=np.float32)
    origin = (-2.0, -2.0)
    poses = [((0.0, 0.0, 0.55), _quat(0, 0, 0)), ((0.3, -0.2, 0.6), _quat(0.1, -0.35, 0.4))]
    img = _render(h, origin, 0.05, poses)
    for k, (p, q) in enumerate(poses):
        c, _, dw, dc = _camera_rays_w(CFG, p, q)
        t = (z0 - c[2]) / dw[..., 2]  # ray parameter down to the plane z = z0
        hit_w = c + t[..., None] * dw
        inside = (dw[..., 2] < 0) & (hit_w[..., 0] > origin[0]) & (hit_w[..., 0] < origin[0] + 119 * 0.05) \
            & (hit_w[..., 1] > origin[1]) & (hit_w[..., 1] < origin[1] + 79 * 0.05)
        want = np.where(inside, np.minimum(t * dc[..., 0], CFG.far_m), CFG.far_m)
        np.testing.assert_allclose(img[k], want, atol=1e-4)
        assert 0.05 < np.mean(want < CFG.far_m) < 0.95  # the premise: ground and far pixels both occur
    # level and 0.58 m above the ground, pitched 30 deg down: the image centre sees the ground at the
    # slant range h / sin(30 deg) along the axis
    centre = img[0, CFG.height // 2 - 1: CFG.height // 2 + 1, CFG.width // 2 - 1: CFG.width // 2 + 1].mean()
    cam_z = 0.55 + CFG.pos_b[2]
    assert centre == pytest.approx((cam_z - z0) / math.sin(math.radians(CFG.pitch_down_deg)), rel=0.02)


@wp.kernel
def _mesh_depth(mesh: wp.uint64, o: wp.array(dtype=wp.vec3), d: wp.array(dtype=wp.vec3), t: wp.array(dtype=float)):
    i = wp.tid()
    q = wp.mesh_query_ray(mesh, o[i], d[i], 50.0)
    t[i] = wp.where(q.result, q.t, -1.0)


def _mesh_image(mesh, pose):
    """Depth image of one pose by Warp's BVH ray query on ``mesh``, through the pinhole model directly."""
    c, _, dw, dc = _camera_rays_w(CFG, *pose)
    n = dw.shape[0] * dw.shape[1]
    t = wp.zeros(n, dtype=float, device="cpu")
    wp.launch(_mesh_depth, dim=n, inputs=[mesh.id, wp.array(np.tile(c, (n, 1)).astype(np.float32), dtype=wp.vec3,
              device="cpu"), wp.array(dw.reshape(-1, 3).astype(np.float32), dtype=wp.vec3, device="cpu"), t],
              device="cpu")
    t = t.numpy().reshape(dw.shape[:2])
    return np.where(t >= 0, np.minimum(t * dc[..., 0], CFG.far_m), CFG.far_m)


def test_random_surface_matches_bvh_ray_query():
    rng = np.random.default_rng(3)
    nrow, ncol, res, origin = 80, 120, 0.05, (-2.0, -2.0)
    h = rng.uniform(-0.05, 0.05, (nrow, ncol)).astype(np.float32)
    h[:, 70:74] += 0.5  # a wall across the view: it hides the ground behind it
    h[30:40, 50:60] -= 0.3  # a pit
    poses = [((float(rng.uniform(-1.0, 0.5)), float(rng.uniform(-0.5, 0.5)), float(rng.uniform(0.45, 0.7))),
              _quat(*rng.uniform(-0.3, 0.3, 2), rng.uniform(-0.6, 0.6))) for _ in range(4)]
    img = _render(h, origin, res, poses)
    mesh = heightfield_mesh(h, origin, res)
    for k, pose in enumerate(poses):
        want = _mesh_image(mesh, pose)
        np.testing.assert_allclose(img[k], want, atol=2e-4)
        assert np.mean(want < CFG.far_m) > 0.3


def test_masked_launch_renders_only_the_active_worlds():
    h = np.zeros((40, 60), dtype=np.float32)
    poses = [((0.0, 0.0, 0.5), _quat(0, 0, 0))] * 3
    out = wp.array(np.full((3, CFG.height, CFG.width), 9.0, np.float32), device="cpu")
    img = _render(h, (-1.0, -1.0), 0.05, poses, active=wp.array([False, True, False], dtype=wp.bool, device="cpu"),
                  out=out)
    assert np.all(img[[0, 2]] == 9.0) and np.all(img[1] <= CFG.far_m)


def test_config_rejects_bad_values():
    for bad in (dict(width=0), dict(vfov_deg=180.0), dict(far_m=0.0)):
        with pytest.raises(ValueError):
            DepthCameraConfig(**bad)


def _sensor_camera_depth(h, origin, res, poses):
    """Newton SensorCamera's forward depth of the heightfield at the poses, no-hit and beyond far_m as far_m."""
    newton = pytest.importorskip("newton")
    from newton.sensors import SensorCamera

    from terrains.newton_terrain import heightfield_of

    nrow, ncol = h.shape
    w = len(poses)
    b = newton.ModelBuilder()
    for _ in range(w):  # SensorCamera renders view i in world i: give every world a (shapeless) body
        b.begin_world()
        b.add_body(xform=wp.transform((0.0, 0.0, -50.0), wp.quat_identity()), mass=1.0)
        b.end_world()
    terrain = types.SimpleNamespace(heights_np=h, nrow=nrow, ncol=ncol, size_xy=((ncol - 1) * res, (nrow - 1) * res),
                                    origin_xy=origin)
    hf, xf = heightfield_of(terrain)
    b.add_shape_heightfield(heightfield=hf, xform=xf)
    model = b.finalize(device="cpu")
    to_usd = np.array([[0, 0, -1], [-1, 0, 0], [0, 1, 0]], float)  # SensorCamera looks along -z, y up
    xforms = []
    for p, q in poses:
        c, r, _, _ = _camera_rays_w(CFG, p, q)
        m = r @ to_usd
        qw = 0.5 * math.sqrt(1 + np.trace(m))
        xforms.append(wp.transform(wp.vec3(*c), wp.quat((m[2, 1] - m[1, 2]) / (4 * qw), (m[0, 2] - m[2, 0]) / (4 * qw),
                                                        (m[1, 0] - m[0, 1]) / (4 * qw), qw)))
    cam = SensorCamera(model, load_textures=False)
    rays = SensorCamera.compute_camera_rays_pinhole(CFG.width, CFG.height, camera_fov=math.radians(CFG.vfov_deg),
                                                    device="cpu")
    depth = cam.allocate_image_depth_forward(w, CFG.width, CFG.height)
    cam.update(model.state(), wp.array(xforms, dtype=wp.transformf, device="cpu"), rays, forward_depth_image=depth)
    theirs = depth.numpy()
    return np.where((theirs <= 0) | (theirs > CFG.far_m), CFG.far_m, theirs)  # 0 = no hit


def test_matches_newton_sensor_camera_where_both_triangulate_alike():
    """Newton's SensorCamera renders the heightfield through its own mesh, whose cells are split
    along the other diagonal than MuJoCo's collision surface (and ours). On a surface that is
    constant across the heading (steps, walls, gaps along x) both splits give the same surface,
    so the two renderers must agree there."""
    nrow, ncol, res, origin = 60, 140, 0.05, (-2.0, -1.5)
    x = origin[0] + res * np.arange(ncol)
    profile = np.where(x > 1.0, 0.3, 0.0) + np.where((x > -0.2) & (x < 0.2), -0.4, 0.0) + 0.05 * np.sin(3 * x)
    h = np.tile(profile.astype(np.float32), (nrow, 1))
    poses = [((-1.0, 0.0, 0.55), _quat(0, 0, 0)), ((-0.6, 0.2, 0.6), _quat(0.0, 0.15, 0.0)),
             ((-1.2, -0.3, 0.5), _quat(0.05, -0.1, 0.0))]
    ours = _render(h, origin, res, poses)
    theirs = _sensor_camera_depth(h, origin, res, poses)
    near = ours < CFG.far_m - 0.05  # the clip edge: a hair either side of far_m
    assert near.mean() > 0.3
    np.testing.assert_allclose(ours[near], theirs[near], atol=2e-3)
    assert np.mean(np.abs(ours - theirs) < 2e-3) > 0.99


def test_sensor_camera_splits_cells_along_the_other_diagonal():
    """On rough ground SensorCamera's image is the p01-p10 triangulation's (a BVH query on that mesh
    reproduces it), while ours is the collision surface's p00-p11, and the two differ."""
    rng = np.random.default_rng(5)
    res, origin = 0.05, (-2.0, -1.5)
    h = rng.uniform(0.0, 0.05, (60, 120)).astype(np.float32)
    h[:, 70:80] += 0.3
    poses = [((-0.5, 0.0, 0.55), _quat(0, 0, 0)), ((0.0, 0.3, 0.6), _quat(0.1, 0.2, 0.3))]
    theirs = _sensor_camera_depth(h, origin, res, poses)
    other = heightfield_mesh(h, origin, res, split="p01-p10")
    for k, pose in enumerate(poses):
        d = np.abs(theirs[k] - _mesh_image(other, pose))
        assert np.mean(d < 1e-5) > 0.99 and d.max() < 1e-3  # float32 rounding of two BVH walks
    assert np.mean(np.abs(_render(h, origin, res, poses) - theirs) > 1e-3) > 0.2
