"""Teacher height samples: 210 terrain heights around the base, one thread per (world, point).

Points (paper, Supplementary "states"): x in {-0.8 .. -0.2} U {0.2 .. 1.5}, y in {-0.5 .. -0.1} U
{0.1 .. 0.5}, 0.1 m apart: 21 x values times 10 y values = 210. Order: x-major, i.e.
``index = ix * 10 + iy`` with ``x`` ascending (-0.8 first) and ``y`` ascending (-0.5 first).
The pattern is rotated by the base yaw only (roll and pitch ignored) and centred on the base
position; each value is ``terrain_height(point) - base_z`` [m] (about -0.49 standing on flat
ground), read by bilinear interpolation of the vertex grid and clamped at the grid edge.

No torch and no env code here: inputs and outputs are Warp arrays.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from kernels.sensor_layout import sample_points_b


@wp.struct
class HeightGrid:
    """A heightfield on a regular vertex grid: ``heights[row, col]`` at ``origin + (col, row) * res``."""

    heights: wp.array2d(dtype=wp.float32)
    origin: wp.vec2
    res: float
    max_z: float
    """Highest vertex [m]."""
    block: int
    """Cells per side of a ``block_max`` block."""
    block_max: wp.array2d(dtype=wp.float32)
    """Highest vertex of every block of ``block`` x ``block`` cells (rows <-> y), for ray casts."""


@wp.kernel
def _block_max_kernel(heights: wp.array2d(dtype=wp.float32), block: int, out: wp.array2d(dtype=wp.float32)):
    bj, bi = wp.tid()
    r1 = wp.min((bj + 1) * block, heights.shape[0] - 1)
    c1 = wp.min((bi + 1) * block, heights.shape[1] - 1)
    m = float(-1.0e30)
    for r in range(bj * block, r1 + 1):
        for c in range(bi * block, c1 + 1):
            m = wp.max(m, heights[r, c])
    out[bj, bi] = m


DEFAULT_BLOCK = 16  # cells per side of a ray-cast skip block


def height_grid(heights: wp.array, origin_xy, resolution_m: float, block: int = DEFAULT_BLOCK) -> HeightGrid:
    """Build the kernel-side grid from a ``wp.array2d`` of heights [m] (rows <-> y, columns <-> x).

    Launches one small kernel (block maxima) and reads their maximum back: call it once per
    terrain, not per step, and again if the heights change.
    """
    nrow, ncol = heights.shape
    nb = (-(-(nrow - 1) // block), -(-(ncol - 1) // block))
    g = HeightGrid()
    g.heights = heights
    g.origin = wp.vec2(float(origin_xy[0]), float(origin_xy[1]))
    g.res = float(resolution_m)
    g.block = int(block)
    g.block_max = wp.zeros(nb, dtype=wp.float32, device=heights.device)
    wp.launch(_block_max_kernel, dim=nb, inputs=[heights, int(block)], outputs=[g.block_max], device=heights.device)
    g.max_z = float(g.block_max.numpy().max())
    return g


def flat_grid(device) -> HeightGrid:
    """The plane z = 0 as one 2 x 2-vertex grid spanning everything (the env and sim without a course)."""
    return height_grid(wp.zeros((2, 2), dtype=wp.float32, device=device), (-1.0e4, -1.0e4), 2.0e4)


def grid_from_terrain(terrain, block: int = DEFAULT_BLOCK) -> HeightGrid:
    """Duck-typed: anything with ``heights`` (wp.array2d), ``origin_xy`` and ``resolution_m``."""
    return height_grid(terrain.heights, terrain.origin_xy, terrain.resolution_m, block)


@wp.func
def cell_triangle(grid: HeightGrid, r: int, c: int, upper: bool):
    """Triangle (p00, p10, p11) of cell (r, c), or (p00, p11, p01) when ``upper`` (the y > x half): the
    split along the p00-p11 diagonal that MuJoCo's hfield collides with, used by every kernel that
    needs the surface between the vertices (ray casts, foot contacts)."""
    x0 = grid.origin[0] + float(c) * grid.res
    y0 = grid.origin[1] + float(r) * grid.res
    p00 = wp.vec3(x0, y0, grid.heights[r, c])
    p11 = wp.vec3(x0 + grid.res, y0 + grid.res, grid.heights[r + 1, c + 1])
    if upper:
        return p00, p11, wp.vec3(x0, y0 + grid.res, grid.heights[r + 1, c])
    return p00, wp.vec3(x0 + grid.res, y0, grid.heights[r, c + 1]), p11


@wp.func
def slab(o: float, d: float, lo: float, hi: float, t0: float, t1: float) -> wp.vec2:
    """Clip [t0, t1] to the parameter range where o + t d lies in [lo, hi]."""
    if wp.abs(d) < 1.0e-12:
        if o < lo or o > hi:
            t1 = -1.0
    else:
        a = (lo - o) / d
        b = (hi - o) / d
        t0 = wp.max(t0, wp.min(a, b))
        t1 = wp.min(t1, wp.max(a, b))
    return wp.vec2(t0, t1)


@wp.func
def dda_axis(u: float, du: float, t: float, i: int):
    """One axis of an Amanatides-Woo walk: at parameter ``t`` the ray is at ``u`` [cells] in cell ``i``
    and moves ``du`` cells per unit of ``t``. Returns (``t`` at the next cell boundary, ``t`` between
    boundaries, cell step +-1); an axis the ray does not move along never steps (1e30, 1e30, 0)."""
    if du > 1.0e-12:
        return t + (float(i + 1) - u) / du, 1.0 / du, 1
    if du < -1.0e-12:
        return t + (float(i) - u) / du, -1.0 / du, -1
    return 1.0e30, 1.0e30, 0


@wp.func
def grid_height(grid: HeightGrid, x: float, y: float) -> float:
    """Bilinear height of the vertex grid at world (x, y), clamped to the grid [m]."""
    nrow = grid.heights.shape[0]
    ncol = grid.heights.shape[1]
    gx = wp.clamp((x - grid.origin[0]) / grid.res, 0.0, float(ncol - 1))
    gy = wp.clamp((y - grid.origin[1]) / grid.res, 0.0, float(nrow - 1))
    c = wp.min(int(wp.floor(gx)), ncol - 2)
    r = wp.min(int(wp.floor(gy)), nrow - 2)
    fx = gx - float(c)
    fy = gy - float(r)
    h0 = (1.0 - fx) * grid.heights[r, c] + fx * grid.heights[r, c + 1]
    h1 = (1.0 - fx) * grid.heights[r + 1, c] + fx * grid.heights[r + 1, c + 1]
    return (1.0 - fy) * h0 + fy * h1


@wp.func
def yaw_of(q: wp.quat) -> float:
    """Yaw [rad] of an xyzw quaternion (rotation about world z)."""
    return wp.atan2(2.0 * (q[3] * q[2] + q[0] * q[1]), 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2]))


@wp.kernel
def height_samples_kernel(
    grid: HeightGrid,
    points_b: wp.array(dtype=wp.vec2),  # [P] offsets in the yaw frame [m]
    base_pos: wp.array(dtype=wp.vec3),  # [W] world base position [m]
    base_quat: wp.array(dtype=wp.quat),  # [W] world base orientation, xyzw
    active: wp.array(dtype=wp.bool),  # [W] worlds to sample; the others keep their rows
    out: wp.array2d(dtype=wp.float32),  # [W, P] terrain height minus base height [m]
):
    w, i = wp.tid()
    if not active[w]:
        return
    p = base_pos[w]
    yaw = yaw_of(base_quat[w])
    c = wp.cos(yaw)
    s = wp.sin(yaw)
    o = points_b[i]
    x = p[0] + c * o[0] - s * o[1]
    y = p[1] + s * o[0] + c * o[1]
    out[w, i] = grid_height(grid, x, y) - p[2]


_ALL_WORLDS: dict[tuple[int, str], wp.array] = {}


def all_worlds(n: int, device) -> wp.array:
    """A shared, read-only [n] wp.bool mask of true: the default ``active`` of the sensor launches.
    Allocated at the first call for (n, device); a launch that will be graph-captured should get a
    mask made before the capture (the env makes its own)."""
    key = (int(n), str(wp.get_device(device)))
    if key not in _ALL_WORLDS:
        _ALL_WORLDS[key] = wp.ones(n, dtype=wp.bool, device=device)
    return _ALL_WORLDS[key]


class HeightSampler:
    """Owns the point table; :meth:`launch` writes ``out[W, 210]`` (one launch, graph-capturable)."""

    def __init__(self, device=None, points_b: np.ndarray | None = None):
        pts = sample_points_b() if points_b is None else np.asarray(points_b, dtype=np.float32)
        self.points_b = wp.array(pts, dtype=wp.vec2, device=device)
        self.num_points = int(pts.shape[0])

    def launch(self, grid: HeightGrid, base_pos: wp.array, base_quat: wp.array, out: wp.array,
               active: wp.array | None = None) -> None:
        """Sample the worlds where ``active`` [W] (wp.bool, default all) is true; the others keep their rows."""
        n = base_pos.shape[0]
        if tuple(out.shape) != (n, self.num_points):
            raise ValueError(f"out must have shape ({n}, {self.num_points}), got {tuple(out.shape)}")
        wp.launch(height_samples_kernel, dim=(n, self.num_points),
                  inputs=[grid, self.points_b, base_pos, base_quat, all_worlds(n, out.device) if active is None else active],
                  outputs=[out], device=out.device)
