"""The generated course: one heightfield plus the lane table and spawn origins.

World frame: lane ``j`` covers ``y in [j * lane_width, (j + 1) * lane_width)`` and starts at
``x = 0``; its spawn origin is the centre of its flat spawn zone; obstacle section ``k`` starts
at ``x = spawn_length + k * section_length`` and its obstacle ``run_up`` later. The grid vertex
``[0, 0]`` is at ``(-border, -border)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from terrains.config import TerrainConfig, LaneTable, build_lane_table, cells
from terrains.generators import CourseLayout, obstacle_kernel, roughness_kernel


@dataclass
class Terrain:
    """A course heightfield and its lanes. Heights are vertex samples, row <-> y, column <-> x."""

    config: TerrainConfig
    heights_np: np.ndarray
    """(nrow, ncol) float32 surface height [m]; ``heights_np[r, c]`` is at ``origin + (c, r) * res``."""
    heights: wp.array
    """The same grid as a ``wp.array2d(dtype=float32)`` on ``device`` (what the kernels read)."""
    origin_xy: tuple[float, float]
    """World (x, y) of vertex [0, 0] [m]."""
    lanes: LaneTable
    lane_origins: np.ndarray
    """(num_lanes, 3) spawn point of every lane on the terrain surface [m]."""
    layout: dict
    """The ``CourseLayout`` fields in cells (plain ints)."""
    device: str

    @property
    def resolution_m(self) -> float:
        return self.config.resolution_m

    @property
    def nrow(self) -> int:
        return int(self.heights_np.shape[0])

    @property
    def ncol(self) -> int:
        return int(self.heights_np.shape[1])

    @property
    def size_xy(self) -> tuple[float, float]:
        """Extent of the grid along x and y [m]."""
        return ((self.ncol - 1) * self.resolution_m, (self.nrow - 1) * self.resolution_m)

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned box (lower, upper) of the surface [m]."""
        lo = np.array([self.origin_xy[0], self.origin_xy[1], float(self.heights_np.min())])
        hi = lo + np.array([*self.size_xy, 0.0])
        hi[2] = float(self.heights_np.max())
        return lo, hi

    @property
    def num_lanes(self) -> int:
        return self.lanes.num_lanes

    @property
    def type_names(self) -> tuple[str, ...]:
        return self.config.types

    def lane_index(self, type_name: str, level: int, replica: int = 0) -> int:
        """Lane of a (type, level, replica); the inverse of the table's (column, level, replica)."""
        cfg = self.config
        col = cfg.types.index(type_name)
        pos = cfg.level_indices.index(level)
        return (col * len(cfg.level_indices) + pos) * cfg.replicas + replica

    def lane_of(self) -> np.ndarray:
        """(num_types, num_levels, replicas) lane index table; -1 for levels not built."""
        cfg = self.config
        out = -np.ones((len(cfg.types), cfg.num_levels, cfg.replicas), dtype=np.int64)
        out[self.lanes.column, self.lanes.level, self.lanes.replica] = np.arange(self.num_lanes)
        return out

    def lane_center_y(self, lane: int | np.ndarray) -> np.ndarray:
        return (np.asarray(lane) + 0.5) * self.config.lane_width_m

    def obstacle_x(self, section: int) -> float:
        """World x where the obstacle of a section starts (first riser, hurdle, gap edge...) [m]."""
        cfg = self.config
        return cfg.spawn_length_m + section * cfg.section_length_m + cfg.run_up_m

    def height_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Bilinear surface height at world points [m] (numpy; clamps to the grid)."""
        return bilinear_np(self.heights_np, self.origin_xy, self.resolution_m, x, y)


def bilinear_np(heights: np.ndarray, origin_xy, res: float, x, y) -> np.ndarray:
    """Bilinear interpolation of a vertex grid at world (x, y), clamped to the grid (numpy)."""
    nrow, ncol = heights.shape
    gx = np.clip((np.asarray(x, dtype=np.float64) - origin_xy[0]) / res, 0.0, ncol - 1)
    gy = np.clip((np.asarray(y, dtype=np.float64) - origin_xy[1]) / res, 0.0, nrow - 1)
    c0 = np.minimum(np.floor(gx).astype(np.int64), ncol - 2)
    r0 = np.minimum(np.floor(gy).astype(np.int64), nrow - 2)
    fx, fy = gx - c0, gy - r0
    h = heights.astype(np.float64)
    return (1 - fy) * ((1 - fx) * h[r0, c0] + fx * h[r0, c0 + 1]) + fy * ((1 - fx) * h[r0 + 1, c0] + fx * h[r0 + 1, c0 + 1])


def course_layout(cfg: TerrainConfig, num_lanes: int) -> dict:
    """Layout in cells, validated against the resolution."""
    if not 0.05 - 1e-9 <= cfg.resolution_m <= 0.1 + 1e-9:
        raise ValueError(f"resolution_m = {cfg.resolution_m}; use 0.05 .. 0.1 m (see docs/terrain.md)")
    stride = cells(cfg, cfg.rough_downsample_m, "rough_downsample_m", exact=False)
    return {
        "border": cells(cfg, cfg.border_m, "border_m"),
        "lane_width": cells(cfg, cfg.lane_width_m, "lane_width_m"),
        "spawn": cells(cfg, cfg.spawn_length_m, "spawn_length_m"),
        "section": cells(cfg, cfg.section_length_m, "section_length_m"),
        "run_up": cells(cfg, cfg.run_up_m, "run_up_m"),
        "num_sections": int(cfg.num_sections),
        "num_lanes": int(num_lanes),
        "rough_stride": max(1, stride),
    }


def seeds(cfg: TerrainConfig) -> tuple[int, int]:
    """(obstacle seed, roughness seed) as uint32 values."""
    return (2 * cfg.seed) & 0xFFFFFFFF, (2 * cfg.seed + 1) & 0xFFFFFFFF


def generate_terrain(cfg: TerrainConfig | None = None, device: str | None = None) -> Terrain:
    """Build the course on ``device`` with the Warp generators (two launches, one thread per vertex)."""
    cfg = TerrainConfig() if cfg is None else cfg
    device = str(wp.get_device(device))
    table = build_lane_table(cfg)
    lay = course_layout(cfg, table.num_lanes)
    nrow = 2 * lay["border"] + lay["num_lanes"] * lay["lane_width"] + 1
    ncol = 2 * lay["border"] + lay["spawn"] + lay["num_sections"] * lay["section"] + 1
    layout = CourseLayout()
    for key, value in lay.items():
        setattr(layout, key, value)
    seed_obs, seed_rough = seeds(cfg)

    heights = wp.zeros((nrow, ncol), dtype=wp.float32, device=device)
    kind = wp.array(table.kind, dtype=wp.int32, device=device)
    fpar = wp.array(table.fparams, dtype=wp.vec4, device=device)
    ipar = wp.array(table.iparams, dtype=wp.vec4i, device=device)
    rough = wp.array(table.rough, dtype=wp.vec2, device=device)
    wp.launch(obstacle_kernel, dim=(nrow, ncol), inputs=[layout, kind, fpar, ipar, wp.uint32(seed_obs)],
              outputs=[heights], device=device)
    if cfg.roughness:
        wp.launch(roughness_kernel, dim=(nrow, ncol), inputs=[layout, rough, wp.uint32(seed_rough)],
                  outputs=[heights], device=device)
    heights_np = heights.numpy()

    origin = (-cfg.border_m, -cfg.border_m)
    lane_ids = np.arange(table.num_lanes)
    sx = np.full(table.num_lanes, 0.5 * cfg.spawn_length_m)
    sy = (lane_ids + 0.5) * cfg.lane_width_m
    sz = bilinear_np(heights_np, origin, cfg.resolution_m, sx, sy)
    return Terrain(
        config=cfg,
        heights_np=heights_np,
        heights=heights,
        origin_xy=origin,
        lanes=table,
        lane_origins=np.stack([sx, sy, sz], axis=1).astype(np.float32),
        layout=lay,
        device=device,
    )
