"""2D LiDAR on the heightfield: real ray casts from a head-mounted sensor, binned to the paper's
45-sample elevation profile (0.6 .. 5.0 m ahead of the base, 0.1 m apart).

Three modes (:class:`LidarConfig.mode`):

``"raycast"`` (default)
    The beams lie in the vertical plane through the sensor along the base heading (pitch and yaw
    move with the body, roll is taken out, as on a roll-stabilised mount). All beams of a scan are
    cast at once against the terrain's exact profile in that plane (:mod:`kernels.lidar_plane`):
    the first hit is exact on the same triangulation Newton and MuJoCo collide with, and anything
    behind it is hidden.
``"raycast_3d"``
    The fan moves with the full body pose (roll too): one thread per (world, beam) walks the grid
    cells under the beam (Amanatides-Woo traversal) and intersects the two triangles of each cell,
    so each beam walks up to its range; with no roll the two modes give the same scan.

Both raycast modes turn the hits into the profile the same way: a bin ``[c - 0.05, c + 0.05)``
takes the highest point of the scan inside it, where the scan is the hit points joined by
straight segments between consecutive beams that are *connected* (both hit, height step <=
``max_step_m``, forward gap <= ``max_gap_m``). An occluder always puts a height step between the
last hit on it and the first hit behind it, so shadows stay open while sparse far-range hits on
one surface are joined. Bins no segment or point reaches -- shadows behind walls and gap edges,
beyond range, sky -- read ``no_return_m``.

``"heightmap"``
    What the paper did in simulation: read the terrain height at the 45 points straight ahead
    of the base (yaw-aligned), no occlusion.

All write ``out[W, 45]`` = surface height minus base height [m], bin ``b`` centred at
``bin_start_m + b * bin_step_m`` along the base heading. No torch and no env code here.
"""

from __future__ import annotations

import math

import warp as wp

from kernels.height_samples import HeightGrid, all_worlds, grid_height, yaw_of
from kernels.raycast import raycast_grid
from kernels.lidar_plane import (chunk_max_kernel, connected, plane_bins_kernel, plane_hits_kernel,
                                 prefix_max_kernel, segment_max)
from kernels.sensor_layout import LidarConfig


NO_HIT = wp.constant(-1.0)


@wp.kernel
def lidar_cast_kernel(
    grid: HeightGrid,
    base_pos: wp.array(dtype=wp.vec3),  # [W] [m]
    base_quat: wp.array(dtype=wp.quat),  # [W] xyzw
    sensor_pos_b: wp.vec3,
    ray_dirs_b: wp.array(dtype=wp.vec3),  # [R] unit, base frame
    max_range: float,
    active: wp.array(dtype=wp.bool),  # [W] worlds to scan (others keep their last scan)
    hits: wp.array2d(dtype=wp.vec3),  # [W, R] (forward [m], height - base z [m], 1 hit / 0 none)
    ranges: wp.array2d(dtype=wp.float32),  # [W, R] distance to the hit [m], -1 none
):
    w, k = wp.tid()
    if not active[w]:
        return
    p = base_pos[w]
    q = base_quat[w]
    o = p + wp.quat_rotate(q, sensor_pos_b)
    d = wp.quat_rotate(q, ray_dirs_b[k])
    t = raycast_grid(grid, o, d, max_range)
    ranges[w, k] = t
    if t >= 0.0:
        yaw = yaw_of(q)
        x = o + t * d - p
        hits[w, k] = wp.vec3(wp.cos(yaw) * x[0] + wp.sin(yaw) * x[1], x[2], 1.0)
    else:
        hits[w, k] = wp.vec3(0.0, 0.0, 0.0)


EMPTY_BIN = wp.constant(-1.0e30)


@wp.func
def scatter_segment(out: wp.array2d(dtype=wp.float32), w: int, sa: float, ha: float, sb: float, hb: float,
                    bin_start: float, bin_step: float):
    """Raise every bin the segment (or point) reaches to the segment's highest height inside it
    (atomic max: beams of one world scatter concurrently, and max does not depend on their order)."""
    nb = out.shape[1]
    edge0 = bin_start - 0.5 * bin_step
    b0 = wp.max(int(wp.floor((wp.min(sa, sb) - edge0) / bin_step)) - 1, 0)
    b1 = wp.min(int(wp.floor((wp.max(sa, sb) - edge0) / bin_step)) + 1, nb - 1)
    for b in range(b0, b1 + 1):
        lo = edge0 + float(b) * bin_step
        v = segment_max(sa, ha, sb, hb, lo, lo + bin_step, EMPTY_BIN)
        if v > out[w, b]:  # a plain read first: most beams of a bin do not raise it, and need no atomic
            wp.atomic_max(out, w, b, v)


@wp.kernel
def lidar_bins_clear_kernel(active: wp.array(dtype=wp.bool), out: wp.array2d(dtype=wp.float32)):
    w, b = wp.tid()
    if active[w]:
        out[w, b] = EMPTY_BIN


@wp.kernel
def lidar_bins_scatter_kernel(
    hits: wp.array2d(dtype=wp.vec3),  # [W, R] from lidar_cast_kernel
    bin_start: float,
    bin_step: float,
    max_step: float,
    max_gap: float,
    active: wp.array(dtype=wp.bool),  # [W]
    out: wp.array2d(dtype=wp.float32),  # [W, B] [m], cleared
):
    """One thread per (world, beam): its hit, and the segment to the next beam's hit when the two
    are connected, raise the bins they reach. (One thread per world looping over the beams was
    3/4 of the LiDAR time on an H100 at 4096 worlds: 4096 threads cannot fill the GPU.)"""
    w, k = wp.tid()
    a = hits[w, k]
    if active[w] and a[2] > 0.5:
        scatter_segment(out, w, a[0], a[1], a[0], a[1], bin_start, bin_step)
        if k + 1 < hits.shape[1]:
            e = hits[w, k + 1]
            if connected(a, e, max_step, max_gap):
                scatter_segment(out, w, a[0], a[1], e[0], e[1], bin_start, bin_step)


@wp.kernel
def lidar_bins_finish_kernel(no_return: float, active: wp.array(dtype=wp.bool), out: wp.array2d(dtype=wp.float32)):
    w, b = wp.tid()
    if active[w]:
        out[w, b] = wp.where(out[w, b] > 0.5 * EMPTY_BIN, out[w, b], no_return)


@wp.kernel
def lidar_heightmap_kernel(
    grid: HeightGrid,
    base_pos: wp.array(dtype=wp.vec3),
    base_quat: wp.array(dtype=wp.quat),
    bin_start: float,
    bin_step: float,
    out: wp.array2d(dtype=wp.float32),  # [W, B] [m]
):
    w, b = wp.tid()
    p = base_pos[w]
    yaw = yaw_of(base_quat[w])
    s = bin_start + float(b) * bin_step
    out[w, b] = grid_height(grid, p[0] + s * wp.cos(yaw), p[1] + s * wp.sin(yaw)) - p[2]


MODES = ("raycast", "raycast_3d", "heightmap")


class Lidar2D:
    """Scratch buffers and launches for one world count; :meth:`launch` fills ``out[W, num_bins]``."""

    def __init__(self, num_worlds: int, device=None, cfg: LidarConfig | None = None):
        self.cfg = cfg or LidarConfig()
        if self.cfg.mode not in MODES:
            raise ValueError(f"LidarConfig.mode must be one of {MODES}, got {self.cfg.mode!r}")
        self.num_worlds = int(num_worlds)
        self.ray_dirs_b = wp.array(self.cfg.ray_dirs_b(), dtype=wp.vec3, device=device)
        self.hits = wp.zeros((num_worlds, self.cfg.num_rays), dtype=wp.vec3, device=device)
        self.ranges = wp.zeros((num_worlds, self.cfg.num_rays), dtype=wp.float32, device=device)
        """[W, R] distance of every beam's hit [m] (-1: none); valid after a raycast launch."""
        if self.cfg.mode == "raycast":  # the scan-plane cast's scratch: beam angles, chunk maxima, scan frames
            self.beam_angles = wp.array(self.cfg.beam_angles_rad().astype("float32"), dtype=wp.float32, device=device)
            chunks = int(math.ceil(self.cfg.max_range_m / self.cfg.chunk_m))
            self._cmax = wp.zeros((num_worlds, chunks), dtype=wp.float32, device=device)
            self._frame = wp.zeros((num_worlds, 2), dtype=wp.vec3, device=device)
        self._all = all_worlds(num_worlds, device)

    def cast(self, grid: HeightGrid, base_pos: wp.array, base_quat: wp.array, active: wp.array | None = None) -> None:
        """Fill ``hits`` and ``ranges`` of the worlds where ``active`` (default all)."""
        c, dev = self.cfg, self.hits.device
        act = self._all if active is None else active
        sensor = wp.vec3(*c.sensor_pos_b)
        if c.mode == "raycast_3d":
            wp.launch(lidar_cast_kernel, dim=(self.num_worlds, c.num_rays),
                      inputs=[grid, base_pos, base_quat, sensor, self.ray_dirs_b, c.max_range_m, act],
                      outputs=[self.hits, self.ranges], device=dev)
            return
        wp.launch(chunk_max_kernel, dim=self._cmax.shape, inputs=[grid, base_pos, base_quat, sensor, c.chunk_m,
                  c.max_range_m, act], outputs=[self._cmax], device=dev)
        wp.launch(prefix_max_kernel, dim=self.num_worlds, inputs=[base_pos, base_quat, sensor, act],
                  outputs=[self._cmax, self._frame], device=dev)
        wp.launch(plane_hits_kernel, dim=(self.num_worlds, c.num_rays), inputs=[grid, base_pos, self.beam_angles,
                  c.chunk_m, c.max_range_m, act, self._cmax, self._frame], outputs=[self.hits, self.ranges], device=dev)

    def launch(self, grid: HeightGrid, base_pos: wp.array, base_quat: wp.array, out: wp.array,
               active: wp.array | None = None) -> None:
        """Scan the worlds where ``active`` [W] (wp.bool, default all) is true; in the raycast modes the
        others keep their rows of ``out``, ``hits`` and ``ranges``, so a reset re-scans only its
        worlds (heightmap mode is cheap and recomputes every row, the same for unmoved worlds)."""
        c = self.cfg
        if tuple(out.shape) != (self.num_worlds, c.num_bins):
            raise ValueError(f"out must have shape ({self.num_worlds}, {c.num_bins}), got {tuple(out.shape)}")
        if c.mode == "heightmap":
            wp.launch(lidar_heightmap_kernel, dim=out.shape, inputs=[grid, base_pos, base_quat, c.bin_start_m,
                      c.bin_step_m], outputs=[out], device=out.device)
            return
        self.cast(grid, base_pos, base_quat, active)
        self.bin(out, active)

    def bin(self, out: wp.array, active: wp.array | None = None) -> None:
        """The profile ``out[W, num_bins]`` from the hits of the last :meth:`cast`."""
        c, dev = self.cfg, self.hits.device
        act = self._all if active is None else active
        if c.mode == "raycast":  # hits are ordered along the heading: one gather per bin
            wp.launch(plane_bins_kernel, dim=out.shape, inputs=[self.hits, c.bin_start_m, c.bin_step_m, c.max_step_m,
                      c.max_gap_m, c.no_return_m, act], outputs=[out], device=dev)
            return
        wp.launch(lidar_bins_clear_kernel, dim=out.shape, inputs=[act], outputs=[out], device=dev)
        wp.launch(lidar_bins_scatter_kernel, dim=self.hits.shape, inputs=[self.hits, c.bin_start_m, c.bin_step_m,
                  c.max_step_m, c.max_gap_m, act], outputs=[out], device=dev)
        wp.launch(lidar_bins_finish_kernel, dim=out.shape, inputs=[c.no_return_m, act], outputs=[out], device=dev)


def lidar_angle_coverage(cfg: LidarConfig, sensor_height_m: float) -> tuple[float, float]:
    """Forward distance from the sensor of the steepest and shallowest downward beams on flat ground [m]."""
    a = cfg.beam_angles_rad()
    down = a[a < 0]
    return sensor_height_m / math.tan(-down.min()), sensor_height_m / math.tan(-down.max())
