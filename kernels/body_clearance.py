"""Clearance of the trunk box, the four thigh capsules and the four shank capsules above the terrain, per world.

Why: the env ends an episode when the trunk or a leg above the foot touches the ground (S3
terminations, the paper's "leg coll."), so those bodies need not collide with the terrain at all --
MuJoCo-Warp tests every heightfield prism under each colliding geom at every substep, and the five
body geoms cost more than the four feet (``SimConfig.body_ground_contacts``). This kernel measures
the same event geometrically. The shank capsules (``robots/hound.xml``, class ``clearance``) exist
for this check only and stop short of the foot sphere, so a foot on the ground never fires it.

Sample points: a grid over the trunk box's volume, at most ``spacing_m`` apart along each axis
(corners included), and points along each capsule's axis at most ``capsule_spacing_m`` apart (ends
included). A point's clearance is its height minus the terrain height under it (bilinear,
``grid_height``), minus the radius for a capsule point. A part's clearance is the minimum over its
points: exact on flat ground at any orientation (the lowest point of a box is a corner, of a capsule
an axis end minus the radius), and negative once the terrain enters the part by more than about the
point spacing.

One thread per (world, point), ``atomic_min`` into ``out[W, NUM_PARTS]`` (trunk, then thighs in
leg order, then shanks in leg order), cleared by a first launch. No torch and no env code here.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from kernels.height_samples import HeightGrid, all_worlds, grid_height
from robots import LEGS, NUM_LEGS

NUM_PARTS = 1 + 2 * NUM_LEGS  # trunk, one thigh per leg, one shank per leg (robots.LEGS order)
THIGH_PARTS = slice(1, 1 + NUM_LEGS)  # columns of out[W, NUM_PARTS]
SHANK_PARTS = slice(1 + NUM_LEGS, NUM_PARTS)
PART_NAMES = ("trunk", *(f"{leg}_thigh" for leg in LEGS), *(f"{leg}_shank" for leg in LEGS))  # the columns' names
PART_KINDS = ("trunk", "thigh", "shank")
PART_KIND_OF_COLUMN = (0, *([1] * NUM_LEGS), *([2] * NUM_LEGS))  # index into PART_KINDS of each column
FAR = wp.constant(1.0e30)


def sample_points(box_pos_b, box_half, capsules, spacing_m: float = 0.05, capsule_spacing_m: float = 0.025):
    """(points (S, 3) float32 in their part's frame, part (S,) int32, radius (S,) float32).

    ``capsules``: (axis end points (2, 3) [m], radius [m]) of each leg capsule kind, in part order
    (thigh, then shank), the same on every leg. Trunk points (part 0) are in the base frame; the
    points of capsule kind c on leg k (part 1 + c * NUM_LEGS + k) in that leg body's frame.
    """
    if spacing_m <= 0 or capsule_spacing_m <= 0:
        raise ValueError(f"spacing_m and capsule_spacing_m must be > 0, got {spacing_m}, {capsule_spacing_m}")
    half = np.asarray(box_half, dtype=np.float64)
    axes = [np.linspace(-h, h, max(2, math.ceil(2 * h / spacing_m) + 1)) for h in half]
    gx, gy, gz = np.meshgrid(*axes, indexing="ij")
    box = np.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=1) + np.asarray(box_pos_b, dtype=np.float64)
    pts, part, radius = [box], [np.zeros(len(box))], [np.zeros(len(box))]
    for c, (ends, r) in enumerate(capsules):
        p0, p1 = (np.asarray(e, dtype=np.float64) for e in ends)
        n = max(2, math.ceil(np.linalg.norm(p1 - p0) / capsule_spacing_m) + 1)
        cap = p0 + np.linspace(0.0, 1.0, n)[:, None] * (p1 - p0)
        for k in range(NUM_LEGS):
            pts.append(cap)
            part.append(np.full(n, 1 + c * NUM_LEGS + k))
            radius.append(np.full(n, float(r)))
    return (np.concatenate(pts).astype(np.float32), np.concatenate(part).astype(np.int32),
            np.concatenate(radius).astype(np.float32))


@wp.kernel
def _clear_kernel(active: wp.array(dtype=wp.bool), out: wp.array2d(dtype=wp.float32)):
    w, k = wp.tid()
    if active[w]:
        out[w, k] = FAR


@wp.kernel
def body_clearance_kernel(
    grid: HeightGrid,
    body_q: wp.array(dtype=wp.transform),  # [W * bodies_per_world] world poses
    bodies_per_world: int,
    part_body: wp.array(dtype=wp.int32),  # [NUM_PARTS] body index within a world: base, thighs, shanks
    points: wp.array(dtype=wp.vec3),  # [S] in the part's body frame [m]
    part: wp.array(dtype=wp.int32),  # [S] 0 trunk, then thighs, then shanks
    radius: wp.array(dtype=wp.float32),  # [S] [m]
    active: wp.array(dtype=wp.bool),  # [W] worlds to measure; the others keep their rows
    out: wp.array2d(dtype=wp.float32),  # [W, NUM_PARTS] clearance [m], cleared to FAR
):
    w, s = wp.tid()
    if not active[w]:
        return
    k = part[s]
    p = wp.transform_point(body_q[w * bodies_per_world + part_body[k]], points[s])
    wp.atomic_min(out, w, k, p[2] - radius[s] - grid_height(grid, p[0], p[1]))


class BodyClearance:
    """Sample table and launches; :meth:`launch` fills ``out[W, NUM_PARTS]`` (two launches, graph-capturable)."""

    def __init__(self, spec, part_body, device=None, spacing_m: float = 0.05, capsule_spacing_m: float = 0.025):
        capsules = [(spec.thigh_capsule_m, spec.thigh_capsule_radius_m), (spec.shank_capsule_m, spec.shank_capsule_radius_m)]
        pts, part, radius = sample_points(spec.trunk_box_pos_b_m, spec.trunk_box_half_m, capsules, spacing_m,
                                          capsule_spacing_m)
        if len(part_body) != NUM_PARTS:
            raise ValueError(f"part_body needs {NUM_PARTS} body indices (base, the thighs, the shanks), "
                             f"got {len(part_body)}")
        self.points = wp.array(pts, dtype=wp.vec3, device=device)
        self.part = wp.array(part, dtype=wp.int32, device=device)
        self.radius = wp.array(radius, dtype=wp.float32, device=device)
        self.part_body = wp.array(np.asarray(part_body, dtype=np.int32), dtype=wp.int32, device=device)
        self.num_points = len(pts)

    def launch(self, grid: HeightGrid, body_q: wp.array, bodies_per_world: int, out: wp.array,
               active: wp.array | None = None) -> None:
        """Measure the worlds where ``active`` [W] (wp.bool, default all) is true; the others keep their rows."""
        n = out.shape[0]
        if out.shape[1] != NUM_PARTS or body_q.shape[0] != n * bodies_per_world:
            raise ValueError(f"out must be (W, {NUM_PARTS}) and body_q hold W * {bodies_per_world} poses, "
                             f"got {tuple(out.shape)} and {body_q.shape[0]}")
        active = all_worlds(n, out.device) if active is None else active
        wp.launch(_clear_kernel, dim=out.shape, inputs=[active], outputs=[out], device=out.device)
        wp.launch(body_clearance_kernel, dim=(n, self.num_points),
                  inputs=[grid, body_q, bodies_per_world, self.part_body, self.points, self.part, self.radius, active],
                  outputs=[out], device=out.device)
