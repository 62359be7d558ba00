"""The first hit of a ray with the triangulated heightfield: a two-level grid walk (blocks, then
cells), exact on the same p00-p11 split that Newton and MuJoCo-Warp collide with. Shared by the
LiDAR's per-beam mode and the depth camera; no torch and no env code here."""

from __future__ import annotations

import warp as wp

from kernels.height_samples import HeightGrid, cell_triangle, dda_axis, slab


@wp.func
def ray_triangle(o: wp.vec3, d: wp.vec3, a: wp.vec3, b: wp.vec3, c: wp.vec3) -> float:
    """Moller-Trumbore, two-sided; distance along ``d`` or -1."""
    e1 = b - a
    e2 = c - a
    p = wp.cross(d, e2)
    det = wp.dot(e1, p)
    t = float(-1.0)
    if wp.abs(det) > 1.0e-12:
        inv = 1.0 / det
        s = o - a
        u = wp.dot(s, p) * inv
        q = wp.cross(s, e1)
        v = wp.dot(d, q) * inv
        if u >= -1.0e-6 and v >= -1.0e-6 and u + v <= 1.0 + 1.0e-6:
            t = wp.dot(e2, q) * inv
    return t


@wp.func
def cell_hit(grid: HeightGrid, r: int, c: int, o: wp.vec3, d: wp.vec3, z_low: float) -> float:
    """First hit of the ray with the two triangles of cell (r, c) (split p00-p11, as Newton/MuJoCo).

    ``z_low`` is the lowest height of the ray over the cell: a cell entirely below it is skipped
    after four loads, which is the common case (most cells a beam crosses lie far below it).
    """
    h00 = grid.heights[r, c]
    h10 = grid.heights[r, c + 1]
    h01 = grid.heights[r + 1, c]
    h11 = grid.heights[r + 1, c + 1]
    t = float(-1.0)
    if wp.max(wp.max(h00, h10), wp.max(h01, h11)) >= z_low:
        a0, b0, c0 = cell_triangle(grid, r, c, False)
        a1, b1, c1 = cell_triangle(grid, r, c, True)
        t0 = ray_triangle(o, d, a0, b0, c0)
        t1 = ray_triangle(o, d, a1, b1, c1)
        if t0 >= 0.0:
            t = t0
        if t1 >= 0.0 and (t < 0.0 or t1 < t):
            t = t1
    return t


@wp.func
def dda_step(next_u: float, next_v: float, delta_u: float, delta_v: float, i: int, j: int, step_i: int,
             step_j: int):
    """One Amanatides-Woo step: cross the nearer of the next u and v grid lines.
    Returns (t at the crossing, next_u, next_v, i, j) after the step."""
    t = float(0.0)
    if next_u < next_v:
        t = next_u
        next_u = next_u + delta_u
        i = i + step_i
    else:
        t = next_v
        next_v = next_v + delta_v
        j = j + step_j
    return t, next_u, next_v, i, j


@wp.func
def walk_cells(grid: HeightGrid, o: wp.vec3, d: wp.vec3, t: float, t_end: float, c_lo: int, c_hi: int,
               r_lo: int, r_hi: int) -> float:
    """Amanatides-Woo walk over the cells in [c_lo, c_hi] x [r_lo, r_hi] from ``t`` to ``t_end``."""
    u = (o[0] + t * d[0] - grid.origin[0]) / grid.res
    v = (o[1] + t * d[1] - grid.origin[1]) / grid.res
    c = wp.clamp(int(wp.floor(u)), c_lo, c_hi)
    r = wp.clamp(int(wp.floor(v)), r_lo, r_hi)
    du = d[0] / grid.res
    dv = d[1] / grid.res
    next_u, delta_u, step_c = dda_axis(u, du, t, c)
    next_v, delta_v, step_r = dda_axis(v, dv, t, r)
    t_hit = float(-1.0)
    inside = bool(True)
    while t_hit < 0.0 and inside and t <= t_end:
        t_out = wp.min(wp.min(next_u, next_v), t_end)
        z_low = o[2] + d[2] * wp.where(d[2] < 0.0, t_out, t) - 1.0e-4
        t_hit = cell_hit(grid, r, c, o, d, z_low)
        t, next_u, next_v, c, r = dda_step(next_u, next_v, delta_u, delta_v, c, r, step_c, step_r)
        inside = c >= c_lo and c <= c_hi and r >= r_lo and r <= r_hi
    return t_hit


@wp.func
def raycast_grid(grid: HeightGrid, o: wp.vec3, d: wp.vec3, t_max: float) -> float:
    """Distance to the first surface hit along unit ``d`` within ``t_max``, or -1.

    Two levels: an Amanatides-Woo walk over blocks of ``grid.block`` x ``grid.block`` cells
    crosses a block in one step where its maximum height lies below the ray over the block; the
    others are walked cell by cell and each cell's two triangles are intersected exactly.
    """
    nrow = grid.heights.shape[0]
    ncol = grid.heights.shape[1]
    x_hi = grid.origin[0] + float(ncol - 1) * grid.res
    y_hi = grid.origin[1] + float(nrow - 1) * grid.res
    span = slab(o[0], d[0], grid.origin[0], x_hi, 0.0, t_max)
    span = slab(o[1], d[1], grid.origin[1], y_hi, span[0], span[1])
    span = slab(o[2], d[2], -1.0e6, grid.max_z, span[0], span[1])  # nothing to hit above max_z
    t_hit = float(-1.0)
    if span[0] > span[1]:
        return t_hit
    k = grid.block
    size = float(k) * grid.res
    nbj = grid.block_max.shape[0]
    nbi = grid.block_max.shape[1]
    t = span[0]
    u = (o[0] + t * d[0] - grid.origin[0]) / size
    v = (o[1] + t * d[1] - grid.origin[1]) / size
    bi = wp.clamp(int(wp.floor(u)), 0, nbi - 1)
    bj = wp.clamp(int(wp.floor(v)), 0, nbj - 1)
    du = d[0] / size
    dv = d[1] / size
    next_u, delta_u, step_i = dda_axis(u, du, t, bi)
    next_v, delta_v, step_j = dda_axis(v, dv, t, bj)
    inside = bool(True)
    while t_hit < 0.0 and inside and t <= span[1]:
        t_end = wp.min(wp.min(next_u, next_v), span[1])
        z_low = o[2] + d[2] * wp.where(d[2] < 0.0, t_end, t) - 1.0e-4
        if grid.block_max[bj, bi] >= z_low:
            t_hit = walk_cells(grid, o, d, t, t_end, bi * k, wp.min(bi * k + k - 1, ncol - 2), bj * k,
                               wp.min(bj * k + k - 1, nrow - 2))
        t, next_u, next_v, bi, bj = dda_step(next_u, next_v, delta_u, delta_v, bi, bj, step_i, step_j)
        inside = bi >= 0 and bi < nbi and bj >= 0 and bj < nbj
    if t_hit > t_max:
        t_hit = -1.0
    return t_hit
