"""Warp kernels that write the course heightfield, one thread per grid vertex.

Grid convention (Newton's and MuJoCo's): ``heights[row, col]`` is the surface height [m] at
``x = origin_x + col * res``, ``y = origin_y + row * res``; rows follow +y, columns +x. All
geometry is decided in whole cells with integer arithmetic, so the Warp path and the numpy
reference (:mod:`terrains.reference`) agree exactly on where every obstacle is.

Per vertex: border -> 0; spawn zone -> 0; else lane ``(row - border) // lane_width``, section
``(col - border - spawn) // section``, and the lane's generator decides the height from the
position ``s`` (cells from the section start) and ``y`` (cells from the lane's first row).
"""

from __future__ import annotations

import warp as wp

from terrains.config import DISCRETE, GAP, HIGH_STEP, HURDLE, STAIRS, STEPPING_STONES
from terrains.hashing import hash4, hash_int, hash_unit

_STAIRS = wp.constant(STAIRS)
_STONES = wp.constant(STEPPING_STONES)
_HURDLE = wp.constant(HURDLE)
_DISCRETE = wp.constant(DISCRETE)
_HIGH_STEP = wp.constant(HIGH_STEP)
_GAP = wp.constant(GAP)


@wp.struct
class CourseLayout:
    """Course layout in cells (see :class:`terrains.config.TerrainConfig`)."""

    border: int
    lane_width: int
    spawn: int
    section: int
    run_up: int
    num_sections: int
    num_lanes: int
    rough_stride: int
    """Vertices between rough-noise nodes (downsample / resolution)."""


@wp.func
def stairs_height(t: int, f: wp.vec4, i: wp.vec4i) -> float:
    """Flight of ``i[1]`` steps up, a landing of ``i[2]`` cells, the same flight down; ``t`` from the first riser."""
    tread = i[0]
    up = i[1] * tread
    h = float(0.0)
    if t >= 0 and t < up:
        h = float(t // tread + 1) * f[0]
    elif t >= up and t < up + i[2]:
        h = float(i[1]) * f[0]
    elif t >= up + i[2] and t < 2 * up + i[2]:
        h = float(i[1] - 1 - (t - up - i[2]) // tread) * f[0]
    return h


@wp.func
def stones_height(t: int, y: int, width: int, f: wp.vec4, i: wp.vec4i, seed: wp.uint32, lane: int, sec: int) -> float:
    """``i[2]`` rows of square stones (size ``i[1]``) on a ``i[0]`` pitch, ground ``f[1]`` below zero."""
    pitch = i[0]
    h = float(0.0)
    if t >= 0 and t < i[2] * pitch:
        h = -f[1]
        margin = (pitch - i[1]) // 2
        ty = y - (width - (width // pitch) * pitch) // 2
        if ty >= 0 and ty < (width // pitch) * pitch:
            ix = t // pitch
            iy = ty // pitch
            tx = t - ix * pitch - margin
            tyy = ty - iy * pitch - margin
            if tx >= 0 and tx < i[1] and tyy >= 0 and tyy < i[1]:
                h = f[0] * hash_unit(hash4(seed, lane, sec, 1024 * ix + iy))
    return h


@wp.func
def bar_height(t: int, thickness: int, height: float) -> float:
    """A full-width bar (hurdle, platform, trench) starting at ``t = 0``."""
    h = float(0.0)
    if t >= 0 and t < thickness:
        h = height
    return h


@wp.func
def discrete_height(s: int, y: int, section: int, width: int, f: wp.vec4, i: wp.vec4i, seed: wp.uint32, lane: int, sec: int) -> float:
    """``i[2]`` random rectangles per section, drawn in order (later ones overwrite earlier ones)."""
    h = float(0.0)
    for b in range(i[2]):
        key = 8 * b
        bx = hash_int(hash4(seed, lane, sec, key + 0), 0, section - 1)
        by = hash_int(hash4(seed, lane, sec, key + 1), 0, width - 1)
        sx = hash_int(hash4(seed, lane, sec, key + 2), i[0], i[1])
        sy = hash_int(hash4(seed, lane, sec, key + 3), i[0], i[1])
        if s >= bx and s < bx + sx and y >= by and y < by + sy:
            choice = hash_int(hash4(seed, lane, sec, key + 4), 0, 3)
            scale = wp.where(choice < 2, -1.0 + 0.5 * float(choice), 0.5 + 0.5 * float(choice - 2))
            h = scale * f[0]
    return h


@wp.func
def obstacle_height(
    kind: int, s: int, y: int, layout: CourseLayout, f: wp.vec4, i: wp.vec4i, seed: wp.uint32, lane: int, sec: int
) -> float:
    t = s - layout.run_up
    h = float(0.0)
    if kind == _STAIRS:
        h = stairs_height(t, f, i)
    elif kind == _STONES:
        h = stones_height(t, y, layout.lane_width, f, i, seed, lane, sec)
    elif kind == _HURDLE:
        thickness = wp.where(hash4(seed, lane, sec, 0) % wp.uint32(2) == wp.uint32(0), i[0], i[1])
        h = bar_height(t, thickness, f[0])
    elif kind == _DISCRETE:
        h = discrete_height(s, y, layout.section, layout.lane_width, f, i, seed, lane, sec)
    elif kind == _HIGH_STEP:
        h = bar_height(t, hash_int(hash4(seed, lane, sec, 0), i[0], i[1]), f[0])
    elif kind == _GAP:
        h = bar_height(t, i[0], -f[0])
    return h


@wp.func
def lane_cell(row: int, col: int, layout: CourseLayout) -> wp.vec4i:
    """(lane, section, s, y) of a vertex, lane = -1 outside the obstacle sections."""
    lj = row - layout.border
    t = col - layout.border - layout.spawn
    out = wp.vec4i(-1, 0, 0, 0)
    if lj >= 0 and lj < layout.num_lanes * layout.lane_width and t >= 0 and t < layout.num_sections * layout.section:
        lane = lj // layout.lane_width
        sec = t // layout.section
        out = wp.vec4i(lane, sec, t - sec * layout.section, lj - lane * layout.lane_width)
    return out


@wp.kernel
def obstacle_kernel(
    layout: CourseLayout,
    lane_kind: wp.array(dtype=wp.int32),
    lane_f: wp.array(dtype=wp.vec4),
    lane_i: wp.array(dtype=wp.vec4i),
    seed: wp.uint32,
    heights: wp.array2d(dtype=wp.float32),
):
    """Write the obstacle height of every vertex (no roughness)."""
    row, col = wp.tid()
    c = lane_cell(row, col, layout)
    h = float(0.0)
    if c[0] >= 0:
        lane = c[0]
        h = obstacle_height(lane_kind[lane], c[2], c[3], layout, lane_f[lane], lane_i[lane], seed, lane, c[1])
    heights[row, col] = h


@wp.kernel
def roughness_kernel(
    layout: CourseLayout,
    lane_rough: wp.array(dtype=wp.vec2),
    seed: wp.uint32,
    heights: wp.array2d(dtype=wp.float32),
):
    """Add uniform noise drawn on a coarse grid (every ``rough_stride`` vertices), bilinear in between.

    Applies to every lane vertex, spawn zone included; borders stay flat.
    """
    row, col = wp.tid()
    lj = row - layout.border
    li = col - layout.border
    if lj >= 0 and lj < layout.num_lanes * layout.lane_width and li >= 0:
        if li < layout.spawn + layout.num_sections * layout.section:
            r = lane_rough[lj // layout.lane_width]
            k = layout.rough_stride
            ci = col // k
            cj = row // k
            fx = float(col - ci * k) / float(k)
            fy = float(row - cj * k) / float(k)
            u00 = hash_unit(hash4(seed, ci, cj, 0))
            u10 = hash_unit(hash4(seed, ci + 1, cj, 0))
            u01 = hash_unit(hash4(seed, ci, cj + 1, 0))
            u11 = hash_unit(hash4(seed, ci + 1, cj + 1, 0))
            u = (1.0 - fy) * ((1.0 - fx) * u00 + fx * u10) + fy * ((1.0 - fx) * u01 + fx * u11)
            heights[row, col] = heights[row, col] + r[0] + (r[1] - r[0]) * u
