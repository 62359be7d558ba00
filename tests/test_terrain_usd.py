"""USD export of the course: the file opens with pxr, is Z-up in metres, and its mesh is the heightfield."""

import numpy as np
import pytest
import warp as wp

from apt_warp.export.terrain_usd import TYPE_COLORS, write_terrain_usd
from terrains import TerrainConfig, generate_terrain

wp.config.quiet = True


@pytest.fixture(scope="module")
def terrain():
    cfg = TerrainConfig(types=("flat", "hurdle", "gap"), levels=(0, 11), lane_width_m=1.0, num_sections=1, border_m=0.5)
    return generate_terrain(cfg, device="cpu")


def read_mesh(path):
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(path))
    assert stage is not None
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/terrain"))
    return stage, {
        "points": np.array(mesh.GetPointsAttr().Get()),
        "counts": np.array(mesh.GetFaceVertexCountsAttr().Get()),
        "indices": np.array(mesh.GetFaceVertexIndicesAttr().Get()).reshape(-1, 3),
        "extent": np.array(mesh.GetExtentAttr().Get()),
        "colors": np.array(mesh.GetDisplayColorPrimvar().Get()),
        "interp": mesh.GetDisplayColorPrimvar().GetInterpolation(),
    }


def test_usd_round_trip(tmp_path, terrain):
    from pxr import UsdGeom

    path = write_terrain_usd(terrain, tmp_path / "terrain.usda")
    stage, m = read_mesh(path)
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    nrow, ncol = terrain.heights_np.shape
    assert m["points"].shape == (nrow * ncol, 3)
    assert np.all(m["counts"] == 3) and m["indices"].shape == (2 * (nrow - 1) * (ncol - 1), 3)
    lo, hi = terrain.bounds
    np.testing.assert_allclose(m["extent"], [lo, hi], atol=1e-5)
    # vertex (r, c) sits at origin + (c, r) * res with the grid height
    grid = m["points"].reshape(nrow, ncol, 3)
    np.testing.assert_allclose(grid[..., 2], terrain.heights_np, atol=1e-6)
    np.testing.assert_allclose(grid[0, :, 0], terrain.origin_xy[0] + np.arange(ncol) * terrain.resolution_m, atol=1e-5)
    np.testing.assert_allclose(grid[:, 0, 1], terrain.origin_xy[1] + np.arange(nrow) * terrain.resolution_m, atol=1e-5)


def test_usd_colours_follow_lane_types(tmp_path, terrain):
    _, m = read_mesh(write_terrain_usd(terrain, tmp_path / "terrain.usdc"))
    assert m["interp"] == "uniform" and len(m["colors"]) == len(m["indices"])
    centre = m["points"][m["indices"]].mean(axis=1)
    lane = np.floor(centre[:, 1] / terrain.config.lane_width_m).astype(int)
    on_course = (centre[:, 0] > 0) & (centre[:, 0] < terrain.config.lane_course_length_m) & (centre[:, 1] > 0) \
        & (lane < terrain.num_lanes)
    for k in range(terrain.num_lanes):
        name = terrain.type_names[terrain.lanes.column[k]]
        sel = on_course & (lane == k)
        np.testing.assert_allclose(m["colors"][sel], np.tile(TYPE_COLORS[name], (sel.sum(), 1)), atol=1e-6)
    outside = (centre[:, 0] < -0.1) | (centre[:, 1] < -0.1)
    np.testing.assert_allclose(m["colors"][outside], np.tile(TYPE_COLORS["border"], (outside.sum(), 1)), atol=1e-6)


def test_export_terrain_task_writes_the_default_course(tmp_path):
    from apt_warp.cli import main

    out = tmp_path / "course.usda"
    assert main(["--task", "export-terrain", "--out", str(out), "--stride", "8"]) == 0
    stage, m = read_mesh(out)
    lo, hi = generate_terrain(TerrainConfig(), device="cpu").bounds
    np.testing.assert_allclose(m["extent"][:, :2], [lo[:2], hi[:2]], atol=1e-5)
