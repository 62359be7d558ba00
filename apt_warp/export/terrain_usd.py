"""The course heightfield as a ``UsdGeom.Mesh`` (usd-core): Z up, metres, one colour per terrain type.

The mesh uses the heightfield's own triangulation (cell (r, c) -> triangles p00-p10-p11 and
p00-p11-p01, as Newton and MuJoCo collide with), so what is rendered is what is simulated.
:func:`add_terrain_mesh` writes into an existing stage, for the rollout exporter to reuse.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

TYPE_COLORS: dict[str, tuple[float, float, float]] = {
    "border": (0.55, 0.55, 0.55),
    "flat": (0.72, 0.72, 0.66),
    "stairs": (0.85, 0.55, 0.25),
    "stepping_stones": (0.45, 0.60, 0.85),
    "rough": (0.55, 0.45, 0.35),
    "hurdle": (0.85, 0.30, 0.30),
    "discrete": (0.60, 0.45, 0.75),
    "high_step": (0.30, 0.65, 0.45),
    "gap": (0.25, 0.35, 0.45),
}


def _sample_axis(n: int, stride: int) -> np.ndarray:
    idx = np.arange(0, n, stride)
    return idx if idx[-1] == n - 1 else np.append(idx, n - 1)


def terrain_mesh(terrain, stride: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(points (V, 3) float32 [m], triangles (F, 3) int32, face colours (F, 3) float32).

    ``stride`` > 1 keeps every stride-th grid line (plus the last) to shrink large courses.
    """
    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    h = terrain.heights_np
    rows, cols = _sample_axis(h.shape[0], stride), _sample_axis(h.shape[1], stride)
    res = terrain.resolution_m
    gx, gy = np.meshgrid(terrain.origin_xy[0] + cols * res, terrain.origin_xy[1] + rows * res)
    points = np.stack([gx, gy, h[np.ix_(rows, cols)]], axis=-1).reshape(-1, 3).astype(np.float32)

    nr, nc = len(rows), len(cols)
    v = (np.arange(nr - 1)[:, None] * nc + np.arange(nc - 1)[None, :]).ravel()
    tris = np.concatenate([np.stack([v, v + 1, v + nc + 1], 1), np.stack([v, v + nc + 1, v + nc], 1)]).astype(np.int32)

    # colour of a cell = type of the lane its lower-left vertex belongs to (borders grey)
    lay = terrain.layout
    r0 = rows[:-1][:, None] - lay["border"]
    c0 = cols[:-1][None, :] - lay["border"]
    length = lay["spawn"] + lay["num_sections"] * lay["section"]
    lane = r0 // lay["lane_width"]
    inside = (r0 >= 0) & (lane < terrain.num_lanes) & (c0 >= 0) & (c0 < length)
    names = ["border", *terrain.type_names]
    palette = np.array([TYPE_COLORS[n] for n in names], dtype=np.float32)
    column = np.asarray(terrain.lanes.column)[np.clip(lane, 0, terrain.num_lanes - 1)]
    cell_color = palette[np.where(inside, column + 1, 0)].reshape(-1, 3)
    colors = np.concatenate([cell_color, cell_color])
    return points, tris, colors


def add_terrain_mesh(stage, terrain, prim_path: str = "/World/terrain", stride: int = 1):
    """Define the course mesh at ``prim_path`` in an open ``Usd.Stage``; returns the ``UsdGeom.Mesh``."""
    from pxr import Gf, UsdGeom, Vt

    points, tris, colors = terrain_mesh(terrain, stride)
    mesh = UsdGeom.Mesh.Define(stage, prim_path)
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(points))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(tris), 3, dtype=np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(tris.ravel()))
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateDoubleSidedAttr(True)
    lo, hi = points.min(axis=0), points.max(axis=0)
    mesh.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)), Gf.Vec3f(*map(float, hi))]))
    color = mesh.CreateDisplayColorPrimvar(UsdGeom.Tokens.uniform)
    color.Set(Vt.Vec3fArray.FromNumpy(colors))
    prim = mesh.GetPrim()
    prim.SetCustomDataByKey("apt_warp:resolution_m", float(terrain.resolution_m * stride))
    prim.SetCustomDataByKey("apt_warp:types", ",".join(terrain.type_names))
    return mesh


def write_terrain_usd(terrain, path: str | Path, stride: int = 1) -> Path:
    """Write a new stage (``.usda`` text or ``.usdc`` binary) holding the course under ``/World``."""
    from pxr import Usd, UsdGeom

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    add_terrain_mesh(stage, terrain, "/World/terrain", stride)
    stage.GetRootLayer().Save()
    return path
