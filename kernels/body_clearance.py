"""Clearance of the trunk box and the four thigh capsules above the terrain, per world.

Why: the env ends an episode when the trunk or a thigh touches the ground (S3 terminations), so
those bodies need not collide with the terrain at all -- MuJoCo-Warp tests every heightfield
prism under each colliding geom at every substep, and the five body geoms cost more than the four
feet (``SimConfig.body_ground_contacts``). This kernel measures the same event geometrically.

Sample points: a grid over the trunk box's volume, at most ``spacing`` apart along each axis
(corners included), and points along each thigh capsule's axis. A point's clearance is its height
minus the terrain height under it (bilinear, ``grid_height``), minus the radius for a capsule
point. A part's clearance is the minimum over its points: exact on flat ground at any
orientation (the lowest point of a box is a corner, of a capsule an axis end minus the radius),
and negative once the terrain enters the part by more than about the point spacing.

One thread per (world, point), ``atomic_min`` into ``out[W, NUM_PARTS]`` (trunk, then thighs in
leg order), cleared by a first launch. No torch and no env code here.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from kernels.height_samples import HeightGrid, all_worlds, grid_height
from robots import NUM_LEGS

NUM_PARTS = 1 + NUM_LEGS  # trunk, then one thigh per leg (robots.LEGS order)
FAR = wp.constant(1.0e30)


def sample_points(box_pos_b, box_half, capsule, spacing_m: float = 0.05, capsule_points: int = 8):
    """(points (S, 3) float32 in their part's frame, part (S,) int32, radius (S,) float32).

    Trunk points (part 0) are in the base frame; thigh points (parts 1.., one copy per leg) in the
    thigh frame.
    """
    if spacing_m <= 0 or capsule_points < 2:
        raise ValueError(f"spacing_m must be > 0 and capsule_points >= 2, got {spacing_m}, {capsule_points}")
    half = np.asarray(box_half, dtype=np.float64)
    axes = [np.linspace(-h, h, max(2, math.ceil(2 * h / spacing_m) + 1)) for h in half]
    gx, gy, gz = np.meshgrid(*axes, indexing="ij")
    box = np.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=1) + np.asarray(box_pos_b, dtype=np.float64)
    p0, p1 = (np.asarray(c, dtype=np.float64) for c in capsule[0])
    t = np.linspace(0.0, 1.0, capsule_points)[:, None]
    cap = p0 + t * (p1 - p0)
    pts = np.concatenate([box] + [cap] * NUM_LEGS)
    part = np.concatenate([np.zeros(len(box))] + [np.full(len(cap), k + 1) for k in range(NUM_LEGS)])
    radius = np.concatenate([np.zeros(len(box)), np.full(NUM_LEGS * len(cap), float(capsule[1]))])
    return pts.astype(np.float32), part.astype(np.int32), radius.astype(np.float32)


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
    part_body: wp.array(dtype=wp.int32),  # [NUM_PARTS] body index within a world: base, then the thighs
    points: wp.array(dtype=wp.vec3),  # [S] in the part's body frame [m]
    part: wp.array(dtype=wp.int32),  # [S] 0 trunk, 1.. thighs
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

    def __init__(self, spec, part_body, device=None, spacing_m: float = 0.05):
        pts, part, radius = sample_points(spec.trunk_box_pos_b_m, spec.trunk_box_half_m,
                                          (spec.thigh_capsule_m, spec.thigh_capsule_radius_m), spacing_m)
        if len(part_body) != NUM_PARTS:
            raise ValueError(f"part_body needs {NUM_PARTS} body indices (base, then the thighs), got {len(part_body)}")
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
