"""Foot-sphere contacts with the heightfield, one thread per (world, foot), written as Newton contacts.

Why our own: MuJoCo-Warp collides a sphere with a heightfield by running GJK/EPA against every
triangular prism under it, which made a step on the course 2.4x dearer than on a plane (H100,
``env_throughput_h100.json``: 0.41 of the plane rate, bare simulation). The feet are the only
geoms that touch the ground (``SimConfig.body_ground_contacts`` off), and a sphere against a
triangulated grid has a closed form: the closest point of each triangle under the sphere.

The surface is the one MuJoCo's ``hfield`` and our ray casts use: each cell of the vertex grid
split along its p00-p11 diagonal into (p00, p10, p11) and (p00, p11, p01). For each triangle whose
plane the sphere penetrates, the closest point to the centre is found (Ericson, Real-Time Collision
Detection 5.1.5):

* inside the triangle's face: a contact with the face normal (one per touched face, so a foot
  in a concave corner -- tread and riser -- gets both);
* on an edge or vertex: not emitted by itself, since the neighbouring triangle reports the same
  point; the deepest such contact is emitted once, with its normal from that point to the centre,
  when no face contact exists (the sphere sits on a convex ridge or corner) or when it is deeper
  than every face contact, so the deepest penetration is always among the contacts.

Only penetrating contacts are written (distance < 0): MuJoCo activates a contact at distance
< margin, and every geom margin is 0 here, so others would be dropped by the solver anyway.

Output convention (``newton.Contacts``): shape 0 is the ground (no body, world frame), shape 1 the
foot; ``point1`` is the sphere centre in its body frame; the normal points from ground to foot;
``margin1`` is the radius, so the solver's distance is ``n . (c - p) - r``.
"""

from __future__ import annotations

import warp as wp

from kernels.height_samples import HeightGrid, cell_triangle

FACE_EPS = wp.constant(1.0e-6)  # barycentric tolerance: a point this close to an edge is on the edge


@wp.func
def closest_on_triangle(p: wp.vec3, a: wp.vec3, b: wp.vec3, c: wp.vec3) -> wp.vec4:
    """Closest point of triangle abc to p (xyz) and 1 in w when it lies strictly inside the face."""
    ab = b - a
    ac = c - a
    ap = p - a
    d1 = wp.dot(ab, ap)
    d2 = wp.dot(ac, ap)
    if d1 <= 0.0 and d2 <= 0.0:
        return wp.vec4(a[0], a[1], a[2], 0.0)
    bp = p - b
    d3 = wp.dot(ab, bp)
    d4 = wp.dot(ac, bp)
    if d3 >= 0.0 and d4 <= d3:
        return wp.vec4(b[0], b[1], b[2], 0.0)
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        q = a + ab * (d1 / (d1 - d3))
        return wp.vec4(q[0], q[1], q[2], 0.0)
    cp = p - c
    d5 = wp.dot(ab, cp)
    d6 = wp.dot(ac, cp)
    if d6 >= 0.0 and d5 <= d6:
        return wp.vec4(c[0], c[1], c[2], 0.0)
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        q = a + ac * (d2 / (d2 - d6))
        return wp.vec4(q[0], q[1], q[2], 0.0)
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        q = b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)))
        return wp.vec4(q[0], q[1], q[2], 0.0)
    denom = 1.0 / (va + vb + vc)
    v = vb * denom
    w = vc * denom
    q = a + ab * v + ac * w
    face = float(0.0)
    if v > FACE_EPS and w > FACE_EPS and 1.0 - v - w > FACE_EPS:
        face = 1.0
    return wp.vec4(q[0], q[1], q[2], face)


@wp.struct
class FootContactWriter:
    """Where the kernel writes (the arrays of a ``newton.Contacts``) and what every contact carries."""

    count: wp.array(dtype=wp.int32)
    shape0: wp.array(dtype=wp.int32)
    shape1: wp.array(dtype=wp.int32)
    point0: wp.array(dtype=wp.vec3)
    point1: wp.array(dtype=wp.vec3)
    normal: wp.array(dtype=wp.vec3)
    offset0: wp.array(dtype=wp.vec3)
    offset1: wp.array(dtype=wp.vec3)
    margin0: wp.array(dtype=wp.float32)
    margin1: wp.array(dtype=wp.float32)
    ground_shape: int
    radius_m: float
    ground_margin_m: float
    foot_margin_m: float


def contact_writer(contacts, ground_shape: int, radius_m: float, ground_margin_m: float = 0.0,
                   foot_margin_m: float = 0.0) -> FootContactWriter:
    """A :class:`FootContactWriter` onto ``contacts`` (a ``newton.Contacts``); build it once."""
    w = FootContactWriter()
    w.count = contacts.rigid_contact_count
    w.shape0, w.shape1 = contacts.rigid_contact_shape0, contacts.rigid_contact_shape1
    w.point0, w.point1 = contacts.rigid_contact_point0, contacts.rigid_contact_point1
    w.normal = contacts.rigid_contact_normal
    w.offset0, w.offset1 = contacts.rigid_contact_offset0, contacts.rigid_contact_offset1
    w.margin0, w.margin1 = contacts.rigid_contact_margin0, contacts.rigid_contact_margin1
    w.ground_shape = int(ground_shape)
    w.radius_m = float(radius_m)
    w.ground_margin_m = float(ground_margin_m)
    w.foot_margin_m = float(foot_margin_m)
    return w


@wp.func
def write_contact(out: FootContactWriter, normal: wp.vec3, point_ground: wp.vec3, center_b: wp.vec3, rot: wp.quat,
                  foot_shape: int):
    k = wp.atomic_add(out.count, 0, 1)
    if k < out.shape0.shape[0]:
        out.shape0[k] = out.ground_shape
        out.shape1[k] = foot_shape
        out.point0[k] = point_ground
        out.point1[k] = center_b
        out.normal[k] = normal
        out.offset0[k] = wp.vec3(0.0)
        out.offset1[k] = wp.quat_rotate_inv(rot, -normal * out.radius_m)
        out.margin0[k] = out.ground_margin_m
        out.margin1[k] = out.radius_m + out.foot_margin_m


@wp.kernel
def foot_contacts_kernel(
    grid: HeightGrid,
    body_q: wp.array(dtype=wp.transform),  # [bodies] world poses
    foot_body: wp.array(dtype=wp.int32),  # [N*4] body of each foot sphere
    foot_shape: wp.array(dtype=wp.int32),  # [N*4] Newton shape index of each foot sphere
    foot_center_b: wp.array(dtype=wp.vec3),  # [N*4] sphere centre in its body frame [m]
    out: FootContactWriter,
):
    i = wp.tid()
    radius_m = out.radius_m
    X = body_q[foot_body[i]]
    cb = foot_center_b[i]
    ctr = wp.transform_point(X, cb)
    rot = wp.transform_get_rotation(X)
    nrow = grid.heights.shape[0]
    ncol = grid.heights.shape[1]
    c0 = wp.max(int(wp.floor((ctr[0] - radius_m - grid.origin[0]) / grid.res)), 0)
    c1 = wp.min(int(wp.floor((ctr[0] + radius_m - grid.origin[0]) / grid.res)), ncol - 2)
    r0 = wp.max(int(wp.floor((ctr[1] - radius_m - grid.origin[1]) / grid.res)), 0)
    r1 = wp.min(int(wp.floor((ctr[1] + radius_m - grid.origin[1]) / grid.res)), nrow - 2)
    fs = foot_shape[i]
    if c0 > c1 or r0 > r1:  # off the grid
        return
    # A centre below the surface (a foot pushed through it within one substep): one contact with
    # the triangle under it, along its normal, however deep.
    gx = (ctr[0] - grid.origin[0]) / grid.res
    gy = (ctr[1] - grid.origin[1]) / grid.res
    cc = wp.clamp(int(wp.floor(gx)), 0, ncol - 2)
    rc = wp.clamp(int(wp.floor(gy)), 0, nrow - 2)
    a, b, e = cell_triangle(grid, rc, cc, gx - float(cc) < gy - float(rc))
    n = wp.normalize(wp.cross(b - a, e - a))
    h = wp.dot(n, ctr - a)
    if h < 0.0:
        write_contact(out, n, ctr - h * n, cb, rot, fs)
        return
    faces = int(0)
    face_d = float(0.0)  # the deepest face contact
    best_d = float(0.0)  # the deepest edge/vertex contact
    best_n = wp.vec3(0.0, 0.0, 1.0)
    best_p = wp.vec3(0.0)
    for r in range(r0, r1 + 1):
        for c in range(c0, c1 + 1):
            for t in range(2):
                a, b, e = cell_triangle(grid, r, c, t == 1)
                n = wp.normalize(wp.cross(b - a, e - a))
                h = wp.dot(n, ctr - a)  # signed height of the centre over the triangle's plane
                # h < 0: the centre (above the surface) is behind this plane, and a nearer part of
                # the surface lies between them
                if h >= 0.0 and h < radius_m:
                    q4 = closest_on_triangle(ctr, a, b, e)
                    q = wp.vec3(q4[0], q4[1], q4[2])
                    if q4[3] > 0.5:
                        write_contact(out, n, q, cb, rot, fs)
                        faces += 1
                        face_d = wp.min(face_d, h - radius_m)
                    else:
                        v = ctr - q
                        dist_c = wp.length(v)
                        if dist_c - radius_m < best_d and dist_c > 1.0e-9:
                            best_d = dist_c - radius_m
                            best_n = v / dist_c
                            best_p = q
    if best_d < 0.0 and (faces == 0 or best_d < face_d - 1.0e-5):
        write_contact(out, best_n, best_p, cb, rot, fs)
