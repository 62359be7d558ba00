"""2D LiDAR ray casts against closed-form answers (flat ground, a step, a wall, a gap), against
Warp's BVH ray query on a random surface, and the heightmap mode."""

import numpy as np
import pytest
import warp as wp

from kernels.height_samples import HeightGrid, height_grid
from kernels.lidar import Lidar2D, LidarConfig
from kernels.raycast import raycast_grid
from reference_mesh import heightfield_mesh

wp.config.quiet = True
RES = 0.05
W = 2  # fixed world count
X0 = -1.0  # grid starts here along x
NX, NY = 181, 41  # x in [-1, 8], y in [-1, 1]
BASE_Z = 0.5
CFG = LidarConfig()
CENTERS = CFG.bin_start_m + CFG.bin_step_m * np.arange(CFG.num_bins)


def grid_from_profile(zx):
    """A surface uniform in y with heights ``zx`` at the vertices x = X0 + i * RES."""
    h = np.tile(np.asarray(zx, dtype=np.float32), (NY, 1))
    return height_grid(wp.array(h, dtype=wp.float32, device="cpu"), (X0, -1.0), RES), h


def xs():
    return X0 + RES * np.arange(NX)


def run(grid, pitch=0.0, yaw=0.0, cfg=CFG, base_z=BASE_Z):
    q = np.array([0.0, np.sin(pitch / 2), 0.0, np.cos(pitch / 2)])
    if yaw:
        q = np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])
    pos = wp.array(np.tile([0.0, 0.0, base_z], (W, 1)).astype(np.float32), dtype=wp.vec3, device="cpu")
    quat = wp.array(np.tile(q, (W, 1)).astype(np.float32), dtype=wp.quat, device="cpu")
    lidar = Lidar2D(W, device="cpu", cfg=cfg)
    out = wp.zeros((W, cfg.num_bins), dtype=wp.float32, device="cpu")
    lidar.launch(grid, pos, quat, out)
    return lidar.ranges.numpy()[0], out.numpy()[0]


def sensor(pitch=0.0):
    """Sensor origin (x, z) in the world for a base at (0, 0, BASE_Z) pitched by ``pitch``."""
    sx, _, sz = CFG.sensor_pos_b
    return sx * np.cos(pitch) + sz * np.sin(pitch), BASE_Z - sx * np.sin(pitch) + sz * np.cos(pitch)


def first_hit_piecewise(ox, oz, angle, knots_x, knots_z, t_max):
    """Closed form: first intersection of a ray in the x-z plane with a piecewise-linear profile."""
    dx, dz = np.cos(angle), np.sin(angle)
    best = None
    for (xa, za), (xb, zb) in zip(zip(knots_x[:-1], knots_z[:-1]), zip(knots_x[1:], knots_z[1:])):
        slope = (zb - za) / (xb - xa)
        denom = dz - slope * dx  # oz + t dz = za + slope (ox + t dx - xa)
        if abs(denom) < 1e-12:
            continue
        t = (za + slope * (ox - xa) - oz) / denom
        x = ox + t * dx
        if t >= 0 and xa - 1e-9 <= x <= xb + 1e-9 and (best is None or t < best):
            best = t
    return -1.0 if best is None or best > t_max else best


def test_flat_ground_ranges_and_profile():
    grid, _ = grid_from_profile(np.zeros(NX))
    for pitch in (0.0, 0.2):
        ranges, prof = run(grid, pitch=pitch)
        ox, oz = sensor(pitch)
        world_angle = CFG.beam_angles_rad() - pitch
        expected = np.array([first_hit_piecewise(ox, oz, a, [X0, 8.0], [0.0, 0.0], CFG.max_range_m) for a in world_angle])
        np.testing.assert_allclose(ranges, expected, atol=1e-4)
        assert np.all(ranges[world_angle >= 0] == -1.0)  # beams at or above the horizon see nothing
        np.testing.assert_allclose(prof, -BASE_Z, atol=1e-5)  # every bin: ground, 0.5 m below the base


def test_flat_ground_is_yaw_invariant():
    cfg = LidarConfig(max_range_m=6.0)  # every hit stays inside both grids
    grid, _ = grid_from_profile(np.zeros(NX))
    r0, p0 = run(grid, cfg=cfg)
    # yawed base on a y-uniform surface: the beams travel diagonally but still see flat ground
    big = height_grid(wp.array(np.zeros((181, 181), np.float32), dtype=wp.float32, device="cpu"), (-1.0, -1.0), RES)
    r1, p1 = run(big, yaw=0.6, cfg=cfg)
    np.testing.assert_allclose(r1, r0, atol=1e-4)
    np.testing.assert_allclose(p1, p0, atol=1e-5)


@pytest.mark.parametrize("height", [0.3, 0.9])
def test_step_ranges_match_closed_form(height):
    step_x = 2.0  # vertices at x >= 2.0 are raised: a one-cell ramp from 1.95 to 2.0
    grid, _ = grid_from_profile(np.where(xs() >= step_x - 1e-9, height, 0.0))
    ranges, prof = run(grid)
    ox, oz = sensor()
    kx, kz = [X0, step_x - RES, step_x, 8.0], [0.0, 0.0, height, height]
    expected = np.array([first_hit_piecewise(ox, oz, a, kx, kz, CFG.max_range_m) for a in CFG.beam_angles_rad()])
    np.testing.assert_allclose(ranges, expected, atol=1e-4)
    before = CENTERS + 0.05 <= step_x - RES + 1e-9
    after = CENTERS - 0.05 >= step_x - 1e-9
    edge = np.flatnonzero(before)[-1]  # its window ends at the ramp foot: the joined scan cuts the corner
    np.testing.assert_allclose(prof[before][:-1], -BASE_Z, atol=1e-5)
    assert prof[edge] == pytest.approx(-BASE_Z, abs=0.01)
    if height < oz:  # the platform top is visible
        np.testing.assert_allclose(prof[after], height - BASE_Z, atol=1e-5)
    else:  # a wall taller than the sensor: its face is seen up to the top, everything behind is hidden
        assert prof[np.argmin(np.abs(CENTERS - step_x))] == pytest.approx(height - BASE_Z, abs=0.02)
        assert np.all(prof[CENTERS - 0.05 >= step_x + 1e-9] == CFG.no_return_m)


def test_wall_hides_ground_behind_it():
    z = np.where((xs() >= 2.0 - 1e-9) & (xs() < 2.3 - 1e-9), 0.8, 0.0)  # a 0.8 m hurdle, 0.3 m thick
    grid, _ = grid_from_profile(z)
    _, prof = run(grid)
    ox, oz = sensor()
    # ground behind the hurdle becomes visible where a beam over its top corner (2.25, 0.8) lands: nowhere
    # (the corner is above the sensor), so every bin behind the hurdle is a no-return
    assert oz < 0.8
    assert np.all(prof[CENTERS - 0.05 >= 2.3] == CFG.no_return_m)
    _, prof_map = run(grid, cfg=LidarConfig(mode="heightmap"))
    np.testing.assert_allclose(prof_map[CENTERS > 2.4], -BASE_Z, atol=1e-5)  # the height map ignores occlusion


def test_gap_shadow_and_far_edge():
    x = xs()
    near, far = 2.0, 2.8  # trench vertices in [2.0, 2.8) at -1 m: ramps 1.95-2.0 and 2.75-2.8
    grid, _ = grid_from_profile(np.where((x >= near - 1e-9) & (x < far - 1e-9), -1.0, 0.0))
    ranges, prof = run(grid)
    ox, oz = sensor()
    corner = near - RES
    # the beam through the near corner meets the far wall at this depth: nothing inside the gap is seen
    depth_at_far_wall = oz / (corner - ox) * (far - RES - corner)
    assert depth_at_far_wall < 1.0
    kx, kz = [X0, corner, near, far - RES, far, 8.0], [0.0, 0.0, -1.0, -1.0, 0.0, 0.0]
    expected = np.array([first_hit_piecewise(ox, oz, a, kx, kz, CFG.max_range_m) for a in CFG.beam_angles_rad()])
    np.testing.assert_allclose(ranges, expected, atol=1e-4)
    assert np.all(prof[CENTERS + 0.05 <= corner + 1e-9] == pytest.approx(-BASE_Z, abs=1e-5))
    shadow = (CENTERS - 0.05 >= corner + 0.05) & (CENTERS + 0.05 <= far - RES)
    assert shadow.sum() >= 6 and np.all(prof[shadow] == CFG.no_return_m)
    np.testing.assert_allclose(prof[CENTERS - 0.05 >= far], -BASE_Z, atol=1e-5)
    _, prof_map = run(grid, cfg=LidarConfig(mode="heightmap"))
    np.testing.assert_allclose(prof_map[shadow], -1.0 - BASE_Z, atol=1e-5)


@wp.kernel
def _grid_rays(grid: HeightGrid, o: wp.array(dtype=wp.vec3), d: wp.array(dtype=wp.vec3), t: wp.array(dtype=float)):
    i = wp.tid()
    t[i] = raycast_grid(grid, o[i], d[i], 20.0)


@wp.kernel
def _mesh_rays(mesh: wp.uint64, o: wp.array(dtype=wp.vec3), d: wp.array(dtype=wp.vec3), t: wp.array(dtype=float)):
    i = wp.tid()
    q = wp.mesh_query_ray(mesh, o[i], d[i], 20.0)
    t[i] = wp.where(q.result, q.t, -1.0)


@pytest.mark.parametrize("block", [1, 5, 16])
def test_cell_walk_matches_bvh_ray_query_on_random_surface(block):
    rng = np.random.default_rng(1)
    nrow, ncol, res, origin = 40, 60, 0.1, (-2.0, -1.0)
    h = rng.uniform(-0.4, 0.4, (nrow, ncol)).astype(np.float32)
    h[10:20, 30:45] += 1.0  # a raised patch: some blocks are skipped, others walked
    grid = height_grid(wp.array(h, dtype=wp.float32, device="cpu"), origin, res, block=block)
    mesh = heightfield_mesh(h, origin, res)
    n = 2000
    o = np.column_stack([rng.uniform(-2.5, 4.5, n), rng.uniform(-1.5, 3.5, n), rng.uniform(0.5, 1.5, n)])
    d = rng.normal(size=(n, 3))
    d[:, 2] = -np.abs(d[:, 2]) * rng.uniform(0.05, 1.0, n)
    up = np.arange(n) % 5 == 0  # every fifth ray climbs: only the raised patch can stop it
    d[up, 2] = np.abs(d[up, 2]) * 0.2
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    args = [wp.array(o.astype(np.float32), dtype=wp.vec3, device="cpu"), wp.array(d.astype(np.float32), dtype=wp.vec3, device="cpu")]
    t_grid = wp.zeros(n, dtype=float, device="cpu")
    t_mesh = wp.zeros(n, dtype=float, device="cpu")
    wp.launch(_grid_rays, dim=n, inputs=[grid, *args, t_grid], device="cpu")
    wp.launch(_mesh_rays, dim=n, inputs=[mesh.id, *args, t_mesh], device="cpu")
    tg, tm = t_grid.numpy(), t_mesh.numpy()
    assert np.mean(tm > 0) > 0.25  # many rays hit (the others leave the patch)
    assert 0 < np.sum(tm[up] > 0) < up.sum()  # some climbing rays hit the patch's sides, others pass
    np.testing.assert_array_equal(tg > 0, tm > 0)
    np.testing.assert_allclose(tg[tm > 0], tm[tm > 0], atol=1e-4)


def test_masked_launch_rescans_only_the_active_worlds():
    grid, _ = grid_from_profile(np.where(xs() > 2.0, 0.3, 0.0))
    lidar = Lidar2D(W, device="cpu")
    out = wp.zeros((W, CFG.num_bins), dtype=wp.float32, device="cpu")
    quat = wp.array(np.tile([0.0, 0.0, 0.0, 1.0], (W, 1)).astype(np.float32), dtype=wp.quat, device="cpu")
    at = lambda x: wp.array([[x, 0.0, BASE_Z]] * W, dtype=wp.vec3, device="cpu")  # noqa: E731
    lidar.launch(grid, at(0.0), quat, out)
    before = out.numpy().copy()
    lidar.launch(grid, at(1.0), quat, out, active=wp.array([False, True], dtype=wp.bool, device="cpu"))
    ref = wp.zeros_like(out)
    Lidar2D(W, device="cpu").launch(grid, at(1.0), quat, ref)
    assert np.array_equal(out.numpy()[0], before[0])  # inactive: its old scan
    assert np.array_equal(out.numpy()[1], ref.numpy()[1])  # active: the scan at the new pose
    assert not np.array_equal(before[1], ref.numpy()[1])  # and the step did move in the profile


def _quat(yaw, pitch, roll):
    """xyzw of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cy, sy, cp, sp, cr, sr = (f(a / 2) for a in (yaw, pitch, roll) for f in (np.cos, np.sin))
    return np.stack([cy * cp * sr - sy * sp * cr, cy * sp * cr + sy * cp * sr, sy * cp * cr - cy * sp * sr,
                     cy * cp * cr + sy * sp * sr], axis=-1)


def _rotate(q, v):
    x, y, z, w = q
    u = np.array([x, y, z])
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def _numpy_bins(hits, cfg):
    """The binning rule written out: a bin takes the highest hit point or connected segment inside it."""
    out = np.full(cfg.num_bins, -np.inf)
    for b in range(cfg.num_bins):
        lo = cfg.bin_start_m + (b - 0.5) * cfg.bin_step_m
        hi = lo + cfg.bin_step_m
        for k, (s, z, ok) in enumerate(hits):
            if ok and lo <= s < hi:
                out[b] = max(out[b], z)
            if ok and k + 1 < len(hits):
                s2, z2, ok2 = hits[k + 1]
                if ok2 and abs(z2 - z) <= cfg.max_step_m and abs(s2 - s) <= cfg.max_gap_m:
                    (sa, za), (sb, zb) = sorted([(s, z), (s2, z2)])
                    a, e = max(sa, lo), min(sb, hi)
                    if a <= e and a < hi:
                        f = (lambda x: za + (zb - za) * (x - sa) / (sb - sa)) if sb - sa > 1e-9 else (lambda x: max(za, zb))
                        out[b] = max(out[b], f(a), f(e))
    return np.where(np.isfinite(out), out, cfg.no_return_m)


def test_scan_plane_cast_matches_bvh_ray_query_with_roll():
    """The default mode casts in the vertical plane along the heading (roll taken out): its ranges match
    Warp's BVH ray query for those beams, and its bins follow the binning rule applied to its hits."""
    rng = np.random.default_rng(3)
    nrow, ncol, res, origin = 121, 241, 0.05, (-2.0, -3.0)
    h = rng.uniform(-0.05, 0.05, (nrow, ncol)).astype(np.float32)
    h[:, 60:66] += 0.6  # a wall, a trench and a raised block
    h[:, 140:150] -= 0.8
    h[40:80, 100:120] += 0.25
    grid = height_grid(wp.array(h, dtype=wp.float32, device="cpu"), origin, res)
    mesh = heightfield_mesh(h, origin, res)
    n = 16
    pos = np.column_stack([rng.uniform(-1.5, 9.5, n), rng.uniform(-2.5, 2.5, n), rng.uniform(0.4, 0.9, n)])
    quat = _quat(rng.uniform(-np.pi, np.pi, n), rng.uniform(-0.3, 0.3, n), rng.uniform(-0.3, 0.3, n))
    lidar = Lidar2D(n, device="cpu", cfg=CFG)
    out = wp.zeros((n, CFG.num_bins), dtype=wp.float32, device="cpu")
    lidar.launch(grid, wp.array(pos.astype(np.float32), dtype=wp.vec3, device="cpu"),
                 wp.array(quat.astype(np.float32), dtype=wp.quat, device="cpu"), out)
    # reference beams: from the sensor, along the heading of the body x axis, tilted by its elevation
    o, d = [], []
    for p, q in zip(pos, quat):
        fx = _rotate(q, np.array([1.0, 0.0, 0.0]))
        g = fx[:2] / np.linalg.norm(fx[:2])
        elev = np.arctan2(fx[2], np.linalg.norm(fx[:2])) + CFG.beam_angles_rad()
        o.append(np.tile(p + _rotate(q, np.array(CFG.sensor_pos_b)), (CFG.num_rays, 1)))
        d.append(np.column_stack([np.cos(elev) * g[0], np.cos(elev) * g[1], np.sin(elev)]))
    o, d = np.concatenate(o), np.concatenate(d)
    t_mesh = wp.zeros(len(o), dtype=float, device="cpu")
    wp.launch(_mesh_rays, dim=len(o), inputs=[mesh.id, wp.array(o.astype(np.float32), dtype=wp.vec3, device="cpu"),
              wp.array(d.astype(np.float32), dtype=wp.vec3, device="cpu"), t_mesh], device="cpu")
    tm = t_mesh.numpy().reshape(n, CFG.num_rays)
    tm[tm > CFG.max_range_m] = -1.0
    ranges = lidar.ranges.numpy()
    assert 0.3 < np.mean(tm > 0) < 0.95  # some beams leave the grid or see sky
    np.testing.assert_array_equal(ranges > 0, tm > 0)
    np.testing.assert_allclose(ranges[tm > 0], tm[tm > 0], atol=2e-4)
    hits, prof = lidar.hits.numpy(), out.numpy()
    for w in range(n):
        np.testing.assert_allclose(prof[w], _numpy_bins(hits[w], CFG), atol=1e-5)
    assert np.mean(prof == CFG.no_return_m) > 0.05 and np.mean(prof != CFG.no_return_m) > 0.3  # both kinds of bin


def test_body_fixed_fan_rolls_with_the_body():
    """raycast_3d keeps the fan in the body's x-z plane; the default takes the roll out. On a cross slope
    both scans are straight lines at closed-form heights; unrolled, the two modes agree."""
    y = np.linspace(-1.0, 1.0, NY)
    h = np.tile((0.3 * y)[:, None], (1, NX)).astype(np.float32)  # a cross slope
    grid = height_grid(wp.array(h, dtype=wp.float32, device="cpu"), (X0, -1.0), RES)
    cfg3 = LidarConfig(mode="raycast_3d")

    def scan(roll, cfg):
        q = _quat(np.zeros(W), np.zeros(W), np.full(W, roll))
        lidar = Lidar2D(W, device="cpu", cfg=cfg)
        out = wp.zeros((W, cfg.num_bins), dtype=wp.float32, device="cpu")
        lidar.launch(grid, wp.array(np.tile([0.0, 0.0, BASE_Z], (W, 1)).astype(np.float32), dtype=wp.vec3, device="cpu"),
                     wp.array(q.astype(np.float32), dtype=wp.quat, device="cpu"), out)
        return out.numpy()[0]

    np.testing.assert_allclose(scan(0.0, cfg3), scan(0.0, CFG), atol=1e-5)
    roll = 0.2
    rolled3, rolled = scan(roll, cfg3), scan(roll, CFG)
    y_o = -CFG.sensor_pos_b[2] * np.sin(roll)  # the sensor, rolled with the base
    z_o = BASE_Z + CFG.sensor_pos_b[2] * np.cos(roll)
    # roll-stabilised: every beam stays over y = y_o, where the ground is at 0.3 y_o
    hit = rolled != CFG.no_return_m
    assert hit.sum() > 40
    np.testing.assert_allclose(rolled[hit], 0.3 * y_o - BASE_Z, atol=1e-4)
    # body-fixed: the fan plane (x axis and the rolled z axis) meets the slope in one line, at a
    # fixed offset tau along the rolled z axis: z_o + cos(roll) tau = 0.3 (y_o - sin(roll) tau)
    tau = (0.3 * y_o - z_o) / (np.cos(roll) + 0.3 * np.sin(roll))
    hit3 = rolled3 != CFG.no_return_m
    assert hit3.sum() > 40
    np.testing.assert_allclose(rolled3[hit3], z_o + np.cos(roll) * tau - BASE_Z, atol=1e-4)
