"""The 2D LiDAR's fast cast: every beam of a scan against the terrain's profile in the scan plane.

The scan plane is the vertical plane through the sensor along the base heading (pitch and yaw
move with the body; roll is taken out, as a roll-stabilised mount would). In that plane the
triangulated heightfield is a polyline z(s) over the horizontal distance s from the sensor: its
vertices are where the line crosses cell edges and cell diagonals. A beam at slope m (tan of its
elevation) hits first where z(s) - z_o >= m s, i.e. where sigma(s) = (z(s) - z_o) / s reaches m.
Along one straight piece of the polyline sigma is monotone, so the pieces' ends carry its maxima;
with M(s) the running maximum of sigma, a beam hits where M first reaches m, and M is monotone,
so each beam finds its piece by binary search. Three launches:

1. ``chunk_max``: one thread per (world, chunk of ``chunk_m`` along s): max of sigma over its vertices;
2. ``prefix_max``: one thread per world: running maximum over the chunks;
3. ``plane_hits``: one thread per (world, beam): binary search for the chunk, walk its pieces, and
   intersect the beam with the piece it crosses -- exact, like a ray/triangle test.

Work per world: O(chunks x pieces + beams x log(chunks)), against O(beams x cells) for casting each
beam through the grid. Hits come out ordered: a steeper beam never lands farther than a
shallower one (it is below it everywhere before its own hit), so ``plane_bins`` fills each bin by
a binary search over the beams (no atomics). Same outputs as :mod:`kernels.lidar`'s cast.
"""

from __future__ import annotations

import warp as wp

from kernels.height_samples import HeightGrid, dda_axis, slab, yaw_of

SKY = wp.constant(1.0e30)
"""Forward distance stored for a beam that meets no surface (keeps hits ordered)."""
NEG = wp.constant(-1.0e30)
S_EPS = wp.constant(1.0e-4)
"""Smallest s [m] at which sigma is evaluated (sigma is infinite at the sensor)."""


@wp.func
def surface_in_cell(grid: HeightGrid, r: int, c: int, x: float, y: float) -> float:
    """Height [m] at (x, y) of the triangle of cell (r, c) under it (split p00-p11, as MuJoCo's hfield)."""
    fx = wp.clamp((x - grid.origin[0]) / grid.res - float(c), 0.0, 1.0)
    fy = wp.clamp((y - grid.origin[1]) / grid.res - float(r), 0.0, 1.0)
    h00 = grid.heights[r, c]
    h11 = grid.heights[r + 1, c + 1]
    if fx >= fy:  # triangle (p00, p10, p11)
        return h00 + fx * (grid.heights[r, c + 1] - h00) + fy * (h11 - grid.heights[r, c + 1])
    return h00 + fy * (grid.heights[r + 1, c] - h00) + fx * (h11 - grid.heights[r + 1, c])


@wp.func
def grid_span(grid: HeightGrid, o: wp.vec3, g: wp.vec2, s0: float, s1: float) -> wp.vec2:
    """Clip [s0, s1] to the part of the line o + s g that lies over the grid."""
    x_hi = grid.origin[0] + float(grid.heights.shape[1] - 1) * grid.res
    y_hi = grid.origin[1] + float(grid.heights.shape[0] - 1) * grid.res
    span = slab(o[0], g[0], grid.origin[0], x_hi, s0, s1)
    return slab(o[1], g[1], grid.origin[1], y_hi, span[0], span[1])


@wp.func
def profile_walk(grid: HeightGrid, o: wp.vec3, g: wp.vec2, sa: float, sb: float, m: float):
    """Walk the profile's pieces over [sa, sb] (inside the grid), stopping at the first vertex whose
    sigma reaches ``m``. Returns (s, z) of the previous and of that vertex [m], whether it was
    reached, and the max of sigma over the vertices walked (all of them when ``m`` is never reached)."""
    nrow = grid.heights.shape[0]
    ncol = grid.heights.shape[1]
    inv = 1.0 / grid.res
    du = g[0] * inv
    dv = g[1] * inv
    u = (o[0] + sa * g[0] - grid.origin[0]) * inv
    v = (o[1] + sa * g[1] - grid.origin[1]) * inv
    c = wp.clamp(int(wp.floor(u)), 0, ncol - 2)
    r = wp.clamp(int(wp.floor(v)), 0, nrow - 2)
    next_u, delta_u, step_c = dda_axis(u, du, sa, c)
    next_v, delta_v, step_r = dda_axis(v, dv, sa, r)
    s = sa
    z = surface_in_cell(grid, r, c, o[0] + s * g[0], o[1] + s * g[1])
    sig = (z - o[2]) / wp.max(s, S_EPS)
    best = sig
    found = sig >= m
    s_prev = s
    z_prev = z
    ddiag = du - dv
    while not found and s < sb:
        s_edge = wp.min(next_u, next_v)
        s_next = wp.min(s_edge, sb)
        if wp.abs(ddiag) > 1.0e-12:  # this cell's diagonal, where its local (x - y) passes 0
            w_loc = ((o[0] + s * g[0] - grid.origin[0]) * inv - float(c)) - ((o[1] + s * g[1] - grid.origin[1]) * inv - float(r))
            sd = s - w_loc / ddiag
            if sd > s + 1.0e-6 and sd < s_next:
                s_next = sd
        z_next = surface_in_cell(grid, r, c, o[0] + s_next * g[0], o[1] + s_next * g[1])
        s_prev = s
        z_prev = z
        s = s_next
        z = z_next
        sig = (z - o[2]) / wp.max(s, S_EPS)
        best = wp.max(best, sig)
        found = sig >= m
        if s >= s_edge and s < sb:  # crossed into the next cell
            if next_u <= next_v:
                next_u = next_u + delta_u
                c = c + step_c
            else:
                next_v = next_v + delta_v
                r = r + step_r
            if c < 0 or c > ncol - 2 or r < 0 or r > nrow - 2:
                sb = s  # left the grid (only by rounding: the span was clipped to it)
    return s_prev, z_prev, s, z, found, best


@wp.func
def scan_frame(base_pos: wp.vec3, base_quat: wp.quat, sensor_pos_b: wp.vec3):
    """Sensor origin [m], horizontal heading (unit), and the elevation of the body's x axis [rad]."""
    o = base_pos + wp.quat_rotate(base_quat, sensor_pos_b)
    fx = wp.quat_rotate(base_quat, wp.vec3(1.0, 0.0, 0.0))
    yaw = yaw_of(base_quat)
    g = wp.vec2(wp.cos(yaw), wp.sin(yaw))
    e0 = wp.atan2(fx[2], wp.sqrt(fx[0] * fx[0] + fx[1] * fx[1]))
    return o, g, e0


@wp.func
def chunk_span(grid: HeightGrid, o: wp.vec3, g: wp.vec2, j: int, chunk: float, s_max: float) -> wp.vec2:
    return grid_span(grid, o, g, float(j) * chunk, wp.min(float(j + 1) * chunk, s_max))


@wp.kernel
def chunk_max_kernel(
    grid: HeightGrid,
    base_pos: wp.array(dtype=wp.vec3),
    base_quat: wp.array(dtype=wp.quat),
    sensor_pos_b: wp.vec3,
    chunk: float,
    s_max: float,
    active: wp.array(dtype=wp.bool),
    cmax: wp.array2d(dtype=wp.float32),  # [W, C] max of sigma over the chunk's vertices
):
    w, j = wp.tid()
    if not active[w]:
        return
    o, g, e0 = scan_frame(base_pos[w], base_quat[w], sensor_pos_b)
    span = chunk_span(grid, o, g, j, chunk, s_max)
    best = float(NEG)
    if span[0] <= span[1]:
        _sp, _zp, _s, _z, _f, best = profile_walk(grid, o, g, span[0], span[1], 1.0e30)
    cmax[w, j] = best


@wp.kernel
def prefix_max_kernel(
    base_pos: wp.array(dtype=wp.vec3),
    base_quat: wp.array(dtype=wp.quat),
    sensor_pos_b: wp.vec3,
    active: wp.array(dtype=wp.bool),
    cmax: wp.array2d(dtype=wp.float32),  # [W, C] in: chunk maxima; out: running maxima
    frame: wp.array2d(dtype=wp.vec3),  # [W, 2] out: sensor origin [m]; (heading x, heading y, x-axis elevation [rad])
):
    w = wp.tid()
    if not active[w]:
        return
    run = float(NEG)
    for j in range(cmax.shape[1]):
        run = wp.max(run, cmax[w, j])
        cmax[w, j] = run
    o, g, e0 = scan_frame(base_pos[w], base_quat[w], sensor_pos_b)
    frame[w, 0] = o
    frame[w, 1] = wp.vec3(g[0], g[1], e0)


@wp.kernel
def plane_hits_kernel(
    grid: HeightGrid,
    base_pos: wp.array(dtype=wp.vec3),
    beam_angles: wp.array(dtype=wp.float32),  # [R] elevation in the body's x-z plane [rad], ascending
    chunk: float,
    max_range: float,
    active: wp.array(dtype=wp.bool),
    pmax: wp.array2d(dtype=wp.float32),  # [W, C] from prefix_max_kernel
    frame: wp.array2d(dtype=wp.vec3),  # [W, 2] from prefix_max_kernel
    hits: wp.array2d(dtype=wp.vec3),  # [W, R] (forward [m], height - base z [m], 1 hit / 0 none)
    ranges: wp.array2d(dtype=wp.float32),  # [W, R] [m], -1 none
):
    w, k = wp.tid()
    if not active[w]:
        return
    p = base_pos[w]
    o = frame[w, 0]
    f = frame[w, 1]
    g = wp.vec2(f[0], f[1])
    e0 = f[2]
    elev = wp.clamp(e0 + beam_angles[k], -1.5690, 1.5690)  # beams past the vertical stop just short of it
    m = wp.tan(elev)
    nc = pmax.shape[1]
    lo = int(0)
    hi = nc
    while lo < hi:  # first chunk whose running max of sigma reaches m
        mid = (lo + hi) // 2
        if pmax[w, mid] >= m:
            hi = mid
        else:
            lo = mid + 1
    fwd0 = (o[0] - p[0]) * g[0] + (o[1] - p[1]) * g[1]
    if lo == nc:  # sky
        hits[w, k] = wp.vec3(SKY, 0.0, 0.0)
        ranges[w, k] = -1.0
        return
    span = chunk_span(grid, o, g, lo, chunk, max_range)
    sp, zp, s, z, found, _b = profile_walk(grid, o, g, span[0], span[1], m)
    f0 = zp - o[2] - m * sp
    f1 = z - o[2] - m * s
    sh = s
    if s > sp and f1 > f0:  # the beam crosses the piece between the two vertices
        sh = sp + (s - sp) * wp.clamp(-f0 / (f1 - f0), 0.0, 1.0)
    t = sh * wp.sqrt(1.0 + m * m)
    ok = found and t <= max_range
    hits[w, k] = wp.vec3(fwd0 + sh, o[2] + m * sh - p[2], wp.where(ok, 1.0, 0.0))
    ranges[w, k] = wp.where(ok, t, -1.0)


@wp.func
def segment_max(sa: float, ha: float, sb: float, hb: float, lo: float, hi: float, best: float) -> float:
    """Max of ``best`` and the segment's height over the window [lo, hi) (the segment may be a point)."""
    if sb < sa:
        ts = sa
        sa = sb
        sb = ts
        th = ha
        ha = hb
        hb = th
    a = wp.max(sa, lo)
    b = wp.min(sb, hi)
    if a <= b and a < hi:
        span = sb - sa
        if span > 1.0e-9:
            best = wp.max(best, wp.max(ha + (hb - ha) * (a - sa) / span, ha + (hb - ha) * (b - sa) / span))
        else:
            best = wp.max(best, wp.max(ha, hb))
    return best


@wp.func
def connected(a: wp.vec3, e: wp.vec3, max_step: float, max_gap: float) -> bool:
    """Consecutive beams' hits joined into one surface (both hit, a small height step and forward gap)."""
    return a[2] > 0.5 and e[2] > 0.5 and wp.abs(e[1] - a[1]) <= max_step and wp.abs(e[0] - a[0]) <= max_gap


@wp.kernel
def plane_bins_kernel(
    hits: wp.array2d(dtype=wp.vec3),  # [W, R] ordered by forward distance (plane_hits_kernel)
    bin_start: float,
    bin_step: float,
    max_step: float,
    max_gap: float,
    no_return: float,
    active: wp.array(dtype=wp.bool),
    out: wp.array2d(dtype=wp.float32),  # [W, B] [m]
):
    """One thread per (world, bin): the beams whose hits or joining segments reach the bin are a
    contiguous run (hits are ordered), found by binary search; the bin takes their highest point."""
    w, b = wp.tid()
    if not active[w]:
        return
    lo = bin_start + (float(b) - 0.5) * bin_step
    hi = lo + bin_step
    nr = hits.shape[1]
    a = int(0)
    z = nr
    while a < z:  # first beam landing at or beyond the window's start
        mid = (a + z) // 2
        if hits[w, mid][0] >= lo:
            z = mid
        else:
            a = mid + 1
    best = float(NEG)
    k = wp.max(a - 1, 0)  # the segment into the window starts one beam earlier
    while k < nr:
        h = hits[w, k]
        if h[0] >= hi:
            break
        if h[2] > 0.5:
            best = segment_max(h[0], h[1], h[0], h[1], lo, hi, best)
            if k + 1 < nr:
                e = hits[w, k + 1]
                if connected(h, e, max_step, max_gap):
                    best = segment_max(h[0], h[1], e[0], e[1], lo, hi, best)
        k += 1
    out[w, b] = wp.where(best > 0.5 * NEG, best, no_return)
