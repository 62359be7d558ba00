"""Teacher height samples against a numpy bilinear reference, and the documented point table."""

import numpy as np
import pytest
import warp as wp

from kernels.height_samples import HeightSampler, height_grid, sample_points_b

wp.config.quiet = True
W = 8  # fixed world count (kernel specialisation)


def quat_xyzw(roll, pitch, yaw):
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return np.array([
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    ])


def rotmat(q):
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def bilinear(h, origin, res, x, y):
    """Textbook bilinear interpolation on the vertex grid, clamped at the edges."""
    nrow, ncol = h.shape
    gx = np.clip((x - origin[0]) / res, 0, ncol - 1)
    gy = np.clip((y - origin[1]) / res, 0, nrow - 1)
    c = np.minimum(gx.astype(int), ncol - 2)
    r = np.minimum(gy.astype(int), nrow - 2)
    tx, ty = gx - c, gy - r
    return (h[r, c] * (1 - tx) * (1 - ty) + h[r, c + 1] * tx * (1 - ty)
            + h[r + 1, c] * (1 - tx) * ty + h[r + 1, c + 1] * tx * ty)


def test_point_table_has_210_points_in_documented_order():
    p = sample_points_b()
    assert p.shape == (210, 2)
    np.testing.assert_allclose(np.unique(p[:, 0]), [*np.arange(-8, -1) / 10, *np.arange(2, 16) / 10], atol=1e-6)
    np.testing.assert_allclose(np.unique(p[:, 1]), [-0.5, -0.4, -0.3, -0.2, -0.1, 0.1, 0.2, 0.3, 0.4, 0.5], atol=1e-6)
    assert not np.any((np.abs(p[:, 0]) < 0.15) | (np.abs(p[:, 1]) < 0.05))  # the hole under the body
    np.testing.assert_allclose(p[0], [-0.8, -0.5], atol=1e-6)
    np.testing.assert_allclose(p[9], [-0.8, 0.5], atol=1e-6)
    np.testing.assert_allclose(p[10], [-0.7, -0.5], atol=1e-6)
    np.testing.assert_allclose(p[-1], [1.5, 0.5], atol=1e-6)


def test_height_samples_match_numpy_bilinear_yaw_only():
    rng = np.random.default_rng(0)
    res, origin = 0.05, (-3.0, -2.0)
    h = rng.uniform(-0.3, 0.5, (90, 120)).astype(np.float32)
    grid = height_grid(wp.array(h, dtype=wp.float32, device="cpu"), origin, res)
    pos = np.column_stack([rng.uniform(-1.5, 1.5, W), rng.uniform(-0.5, 1.5, W), rng.uniform(0.2, 0.8, W)])
    pos[0, :2] = [-2.9, -1.9]  # near a corner: points outside the grid clamp to its edge
    eul = np.column_stack([rng.uniform(-0.4, 0.4, W), rng.uniform(-0.4, 0.4, W), rng.uniform(-np.pi, np.pi, W)])
    quat = np.stack([quat_xyzw(*e) for e in eul])
    out = wp.zeros((W, 210), dtype=wp.float32, device="cpu")
    HeightSampler(device="cpu").launch(
        grid, wp.array(pos.astype(np.float32), dtype=wp.vec3, device="cpu"),
        wp.array(quat.astype(np.float32), dtype=wp.quat, device="cpu"), out)

    pts = sample_points_b().astype(np.float64)
    for w in range(W):
        fwd = rotmat(quat[w]) @ np.array([1.0, 0.0, 0.0])
        yaw = np.arctan2(fwd[1], fwd[0])  # heading of the body x axis projected on the ground
        c, s = np.cos(yaw), np.sin(yaw)
        x = pos[w, 0] + c * pts[:, 0] - s * pts[:, 1]
        y = pos[w, 1] + s * pts[:, 0] + c * pts[:, 1]
        expected = bilinear(h.astype(np.float64), origin, res, x, y) - pos[w, 2]
        np.testing.assert_allclose(out.numpy()[w], expected, atol=2e-5)


def test_flat_ground_reads_minus_base_height():
    h = np.full((30, 30), 0.2, dtype=np.float32)
    grid = height_grid(wp.array(h, dtype=wp.float32, device="cpu"), (-0.75, -0.75), 0.05)
    pos = np.tile([0.0, 0.0, 0.7], (W, 1)).astype(np.float32)
    quat = np.tile(quat_xyzw(0.0, 0.0, 0.3), (W, 1)).astype(np.float32)
    out = wp.zeros((W, 210), dtype=wp.float32, device="cpu")
    HeightSampler(device="cpu").launch(grid, wp.array(pos, dtype=wp.vec3, device="cpu"),
                                       wp.array(quat, dtype=wp.quat, device="cpu"), out)
    assert out.numpy() == pytest.approx(-0.5, abs=1e-6)


def test_inactive_worlds_keep_their_rows():
    """``active`` limits the launch (a reset re-samples only its worlds): the others' rows are untouched."""
    h = np.full((30, 30), 0.2, dtype=np.float32)
    grid = height_grid(wp.array(h, dtype=wp.float32, device="cpu"), (-0.75, -0.75), 0.05)
    pos = np.tile([0.0, 0.0, 0.7], (W, 1)).astype(np.float32)
    quat = np.tile(quat_xyzw(0.0, 0.0, 0.0), (W, 1)).astype(np.float32)
    active = np.arange(W) % 3 == 0
    out = wp.array(np.full((W, 210), 7.0, dtype=np.float32), device="cpu")
    HeightSampler(device="cpu").launch(grid, wp.array(pos, dtype=wp.vec3, device="cpu"),
                                       wp.array(quat, dtype=wp.quat, device="cpu"), out,
                                       wp.array(active, dtype=wp.bool, device="cpu"))
    got = out.numpy()
    assert got[active] == pytest.approx(-0.5, abs=1e-6)
    assert np.all(got[~active] == 7.0)
