"""Numpy reference of the course generator (tests only; the simulator uses the Warp kernels).

Written independently of :mod:`terrains.generators` from the same description: whole-array
operations per lane and section instead of one thread per vertex.
"""

from __future__ import annotations

import numpy as np

from terrains.config import DISCRETE, GAP, HIGH_STEP, HURDLE, STAIRS, STEPPING_STONES, LaneTable
from terrains.hashing import np_hash4, np_hash_int, np_hash_unit


def reference_heights(layout: dict, table: LaneTable, seed_obstacles: int, seed_rough: int) -> np.ndarray:
    """Heights ``(nrow, ncol)`` float32 for a layout dict with the fields of ``CourseLayout``."""
    B, W, SP, S = layout["border"], layout["lane_width"], layout["spawn"], layout["section"]
    R, ns, nl = layout["run_up"], layout["num_sections"], layout["num_lanes"]
    nrow = 2 * B + nl * W + 1
    ncol = 2 * B + SP + ns * S + 1
    h = np.zeros((nrow, ncol), dtype=np.float32)
    s = np.arange(S)[None, :]  # cells from the section start
    y = np.arange(W)[:, None]  # cells from the lane's first row
    t = s - R
    for lane in range(nl):
        kind, f, i = int(table.kind[lane]), table.fparams[lane], table.iparams[lane]
        for sec in range(ns):
            block = np.zeros((W, S), dtype=np.float32)
            if kind == STAIRS:
                up = i[1] * i[0]
                step = np.where(t < up, t // i[0] + 1, np.where(t < up + i[2], i[1], i[1] - 1 - (t - up - i[2]) // i[0]))
                inside = (t >= 0) & (t < 2 * up + i[2])
                block[:] = np.where(inside, step.astype(np.float32) * f[0], 0.0)
            elif kind == STEPPING_STONES:
                block[:] = _stones(t, y, W, f, i, seed_obstacles, lane, sec)
            elif kind == HURDLE:
                thick = i[0] if int(np_hash4(seed_obstacles, lane, sec, 0)) % 2 == 0 else i[1]
                block[:] = np.where((t >= 0) & (t < thick), f[0], 0.0)
            elif kind == HIGH_STEP:
                thick = int(np_hash_int(np_hash4(seed_obstacles, lane, sec, 0), i[0], i[1]))
                block[:] = np.where((t >= 0) & (t < thick), f[0], 0.0)
            elif kind == GAP:
                block[:] = np.where((t >= 0) & (t < i[0]), -f[0], 0.0)
            elif kind == DISCRETE:
                for b in range(int(i[2])):
                    hb = [np_hash4(seed_obstacles, lane, sec, 8 * b + k) for k in range(5)]
                    bx, by = int(np_hash_int(hb[0], 0, S - 1)), int(np_hash_int(hb[1], 0, W - 1))
                    sx, sy = int(np_hash_int(hb[2], i[0], i[1])), int(np_hash_int(hb[3], i[0], i[1]))
                    scale = (-1.0, -0.5, 0.5, 1.0)[int(np_hash_int(hb[4], 0, 3))]
                    block[by : by + sy, bx : bx + sx] = np.float32(scale) * f[0]
            r0, c0 = B + lane * W, B + SP + sec * S
            h[r0 : r0 + W, c0 : c0 + S] = block
    if np.any(table.rough != 0.0):
        h += _roughness(layout, table, nrow, ncol, seed_rough)
    return h


def _stones(t, y, W, f, i, seed, lane, sec) -> np.ndarray:
    pitch, size, rows = int(i[0]), int(i[1]), int(i[2])
    n_y = W // pitch
    ty = y - (W - n_y * pitch) // 2
    margin = (pitch - size) // 2
    in_patch = (t >= 0) & (t < rows * pitch)
    tt = np.clip(t, 0, None)
    ix, iy = tt // pitch, np.clip(ty, 0, None) // pitch
    on_x = ((tt - ix * pitch - margin) >= 0) & ((tt - ix * pitch - margin) < size)
    on_y = (ty >= 0) & (ty < n_y * pitch) & ((ty - iy * pitch - margin) >= 0) & ((ty - iy * pitch - margin) < size)
    top = f[0] * np_hash_unit(np_hash4(seed, lane, sec, 1024 * ix + iy))
    out = np.where(on_x & on_y, top, -f[1])
    return np.where(in_patch, out, 0.0).astype(np.float32)


def _roughness(layout, table, nrow, ncol, seed) -> np.ndarray:
    B, W, k = layout["border"], layout["lane_width"], layout["rough_stride"]
    length = layout["spawn"] + layout["num_sections"] * layout["section"]
    rows, cols = np.arange(nrow)[:, None], np.arange(ncol)[None, :]
    ci, cj = cols // k, rows // k
    fx = ((cols - ci * k) / np.float32(k)).astype(np.float32)
    fy = ((rows - cj * k) / np.float32(k)).astype(np.float32)

    def u(a, b):
        return np_hash_unit(np_hash4(seed, a, b, 0))

    noise = (1 - fy) * ((1 - fx) * u(ci, cj) + fx * u(ci + 1, cj)) + fy * ((1 - fx) * u(ci, cj + 1) + fx * u(ci + 1, cj + 1))
    lane = np.clip((rows - B) // W, 0, table.num_lanes - 1)
    lo, hi = table.rough[lane, 0], table.rough[lane, 1]
    in_lanes = (rows >= B) & (rows < B + table.num_lanes * W) & (cols >= B) & (cols < B + length)
    return np.where(in_lanes, lo + (hi - lo) * noise, 0.0).astype(np.float32)
