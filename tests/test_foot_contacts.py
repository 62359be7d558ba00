"""Foot-sphere contacts with the heightfield (kernels/foot_contacts.py).

Against a numpy reference (closest point of each triangle by plane projection or the nearest of
its three edges, a different construction from the kernel's Voronoi regions) on a rough grid with
a stair riser, a concave corner that needs two contacts, and the physics against MuJoCo-Warp's
own heightfield collider: robots standing on flat ground, a stair landing and a 0.9 m platform, on rough ground."""

import numpy as np
import pytest
import torch
import warp as wp

from kernels.foot_contacts import contact_writer, foot_contacts_kernel
from kernels.height_samples import height_grid

wp.config.quiet = True
RES = 0.05
R = 0.025
RISER_COL = 6  # the heights step up by 0.15 m between vertex columns 6 and 7


def _heights(seed=0):
    rng = np.random.default_rng(seed)
    h = rng.uniform(-0.02, 0.02, (12, 14)).astype(np.float32)
    h[:, RISER_COL + 1:] += 0.15
    return h


def _triangles(h):
    """All grid triangles, split p00-p11 as MuJoCo's hfield: (p00, p10, p11) and (p00, p11, p01)."""
    tris = []
    for r in range(h.shape[0] - 1):
        for c in range(h.shape[1] - 1):
            p = {(i, j): np.array([(c + i) * RES, (r + j) * RES, h[r + j, c + i]]) for i in (0, 1) for j in (0, 1)}
            tris += [(p[0, 0], p[1, 0], p[1, 1]), (p[0, 0], p[1, 1], p[0, 1])]
    return np.array(tris)


def _segment_closest(p, a, b):
    t = np.clip(np.dot(p - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
    return a + t * (b - a)


def _closest(p, tri):
    """Closest point of a triangle: the plane projection if it falls inside, else the nearest edge point."""
    a, b, c = tri
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n)
    q = p - np.dot(p - a, n) * n
    inside = all(np.dot(np.cross(v1 - v0, q - v0), n) >= 0.0 for v0, v1 in ((a, b), (b, c), (c, a)))
    if inside:
        return q
    cands = [_segment_closest(p, u, v) for u, v in ((a, b), (b, c), (c, a))]
    return min(cands, key=lambda x: np.linalg.norm(p - x))


def _surface_z(h, x, y):
    """Height of the triangulated surface at (x, y)."""
    c, r = int(x // RES), int(y // RES)
    fx, fy = x / RES - c, y / RES - r
    h00, h10, h01, h11 = h[r, c], h[r, c + 1], h[r + 1, c], h[r + 1, c + 1]
    if fx >= fy:  # triangle (p00, p10, p11)
        return h00 + fx * (h10 - h00) + fy * (h11 - h10)
    return h00 + fy * (h01 - h00) + fx * (h11 - h01)


def _quat_xyzw(rng):
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def _rotation(q):
    """Rotation matrix of an xyzw quaternion."""
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _rotate_inv(q, v):
    return _rotation(q).T @ v


def _run(h, centers, quats, per_foot=8):
    """Contacts of spheres at ``centers`` (world), each the only foot of its own body."""
    import newton

    n = len(centers)
    grid = height_grid(wp.array(h, dtype=wp.float32, device="cpu"), (0.0, 0.0), RES)
    offset_b = np.array([0.0, 0.0, -0.1])  # sphere centre in its body frame
    body_q = np.zeros((n, 7), dtype=np.float32)
    for i, (c, q) in enumerate(zip(centers, quats)):  # place each body so that its sphere lands on c
        body_q[i, :3] = c - _rotation(q) @ offset_b
        body_q[i, 3:] = q
    cap = n * per_foot
    contacts = newton.Contacts(cap, 0, device="cpu")
    wp.launch(foot_contacts_kernel, dim=n, device="cpu", inputs=[
        grid, wp.array(body_q, dtype=wp.transform, device="cpu"), wp.array(np.arange(n, dtype=np.int32), device="cpu"),
        wp.array(100 + np.arange(n, dtype=np.int32), device="cpu"),
        wp.array(np.tile(offset_b, (n, 1)).astype(np.float32), dtype=wp.vec3, device="cpu"),
        contact_writer(contacts, 7, R)])
    k = int(contacts.rigid_contact_count.numpy()[0])
    assert k <= cap
    res = {key: getattr(contacts, f"rigid_contact_{key}").numpy()[:k]
           for key in ("shape0", "shape1", "point0", "point1", "normal", "offset0", "offset1", "margin0", "margin1")}
    res["offset_b"] = offset_b
    return res


def test_contacts_match_the_closest_points_of_the_triangulated_surface():
    h = _heights()
    rng = np.random.default_rng(1)
    m = 300
    xy = rng.uniform([0.05, 0.05], [0.60, 0.50], (m, 2))
    z = np.array([_surface_z(h, x, y) for x, y in xy]) + rng.uniform(0.002, 0.05, m)  # centres above the surface
    centers = np.column_stack([xy, z])
    quats = [_quat_xyzw(rng) for _ in range(m)]
    out = _run(h, centers, quats)
    tris = _triangles(h)

    foot = out["shape1"] - 100
    assert np.all(out["shape0"] == 7)
    np.testing.assert_allclose(out["margin1"], R)
    np.testing.assert_allclose(out["margin0"], 0.0)
    np.testing.assert_allclose(out["point1"], np.tile(out["offset_b"], (len(foot), 1)), atol=1e-7)
    seen = 0
    for i in range(m):
        c = centers[i]
        q_ref = min((_closest(c, t) for t in tris), key=lambda q: np.linalg.norm(c - q))
        d_ref = np.linalg.norm(c - q_ref) - R
        mine = np.flatnonzero(foot == i)
        if d_ref > 1e-4:
            assert len(mine) == 0, (i, d_ref)
            continue
        if d_ref > -1e-4:
            continue  # grazing: either answer is right
        seen += 1
        assert len(mine) >= 1, (i, d_ref)
        p0, n = out["point0"][mine], out["normal"][mine]
        np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-5)
        sep = np.einsum("ij,ij->i", n, c - p0) - R  # the solver's separation (newton.Contacts convention)
        assert np.all(sep < 0.0)
        assert sep.min() == pytest.approx(d_ref, abs=2e-5), (i, sep, d_ref)
        for p in p0:  # every contact point lies on the surface
            assert p[2] == pytest.approx(_surface_z(h, p[0], p[1]), abs=2e-5)
        for j in mine:  # the sphere's surface point, in its body frame
            np.testing.assert_allclose(out["offset1"][j], _rotate_inv(quats[i], -R * out["normal"][j]), atol=1e-5)
    assert seen > 100  # the premise: most spheres penetrate


def test_a_foot_in_the_corner_of_tread_and_riser_gets_both_contacts():
    h = np.zeros((4, 14), dtype=np.float32)
    h[:, RISER_COL + 1:] = 0.15  # riser: a 71.6 deg slope across cell column 6
    x_k, y = RISER_COL * RES, 1 * RES + 0.03  # away from the cells' diagonals
    centre = np.array([x_k - 0.01, y, R - 0.002])
    out = _run(h, [centre], [np.array([0.0, 0.0, 0.0, 1.0])])
    n = out["normal"]
    assert len(n) == 2
    slope = np.array([-3.0, 0.0, 1.0]) / np.sqrt(10.0)
    up = [np.allclose(v, [0.0, 0.0, 1.0], atol=1e-5) for v in n]
    side = [np.allclose(v, slope, atol=1e-5) for v in n]
    assert sorted(up) == [False, True] and sorted(side) == [False, True]
    sep = np.einsum("ij,ij->i", n, centre - out["point0"]) - R
    np.testing.assert_allclose(sorted(sep), sorted([-0.002, (0.03 + R - 0.002) / np.sqrt(10.0) - R]), atol=1e-6)


def test_a_sphere_above_the_ground_or_off_the_grid_has_no_contact():
    h = _heights()
    centres = [np.array([0.15, 0.3, _surface_z(h, 0.15, 0.3) + R + 0.03]), np.array([-1.0, 0.3, -1.0]),
               np.array([0.3, 5.0, 0.0])]
    out = _run(h, centres, [np.array([0.0, 0.0, 0.0, 1.0])] * 3)
    assert len(out["normal"]) == 0


@pytest.fixture(scope="module")
def standing():
    """Base height and foot force after 0.5 s of the static stance, with either contact path."""
    from apt_warp.sim import QuadrupedSim, SimConfig
    from apt_warp.sim.stance import static_stance_torque
    from kernels.height_samples import grid_from_terrain
    from terrains import TerrainConfig, generate_terrain
    from terrains.newton_terrain import add_terrain, contact_budget

    terrain = generate_terrain(TerrainConfig(types=("flat", "stairs", "high_step"), levels=(11,), roughness=True,
                                             num_sections=1, border_m=1.0), device="cpu")
    y = terrain.lane_center_y
    ground = np.array([
        [1.0, y(terrain.lane_index("flat", 11))],
        [terrain.obstacle_x(0) + 0.75, y(terrain.lane_index("high_step", 11))],  # on the 0.9 m platform
        [terrain.obstacle_x(0) + 4 * 0.3 + 0.5, y(terrain.lane_index("stairs", 11))],  # the stair landing
        [1.0, y(terrain.lane_index("stairs", 11))],  # rough ground before the stairs
    ])
    z0 = np.array([terrain.height_at(np.array([g[0]]), g[1])[0] for g in ground])
    grid = grid_from_terrain(terrain)
    nconmax, njmax = contact_budget()
    results = {}
    for mode in ("warp", "mujoco"):
        sim = QuadrupedSim(SimConfig(num_worlds=4, nconmax=nconmax, njmax=njmax, ground_contacts=mode),
                           terrain_fn=lambda b: add_terrain(b, terrain), ground_grid=grid)
        sim.tau_dec[:] = torch.as_tensor(static_stance_torque(sim.spec), dtype=torch.float32)
        q, qd = sim.joint_q.clone(), torch.zeros_like(sim.joint_qd)
        q[:, 0:2] = torch.as_tensor(ground, dtype=q.dtype)
        q[:, 2] = torch.as_tensor(z0, dtype=q.dtype) + sim.spec.nominal_base_height_m + 0.01
        sim.reset_worlds(torch.ones(4, dtype=torch.bool), q, qd)
        for _ in range(50):
            sim.step()
        results[mode] = (sim.base_pos_w[:, 2].clone() - torch.as_tensor(z0, dtype=torch.float32),
                         sim.foot_force_w[:, :, 2].sum(dim=1).clone(), float(sim.spec.total_mass_kg))
    return results


def test_robots_stand_on_the_course_as_with_mujocos_own_collider(standing):
    (z_w, f_w, mass), (z_m, f_m, _) = standing["warp"], standing["mujoco"]
    assert torch.isfinite(z_w).all()
    np.testing.assert_allclose(z_w.numpy(), z_m.numpy(), atol=0.005)
    weight = mass * 9.81
    np.testing.assert_allclose(f_w.numpy(), weight, rtol=0.1)  # the feet carry the robot
    np.testing.assert_allclose(f_m.numpy(), weight, rtol=0.1)
