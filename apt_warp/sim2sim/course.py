"""The Newton eval's obstacle lanes in plain MuJoCo: the same generated course
(:func:`apt_warp.eval.rollout.eval_terrain`) as one MuJoCo ``hfield`` geom, laid out as Newton's
SolverMuJoCo lays out the env's heightfield (so both simulators collide with the same triangles), and
the lane each robot starts on, dealt as the env's curriculum deals them (robot i: replica i mod replicas)."""

from __future__ import annotations

import mujoco
import numpy as np

from terrains.terrain import Terrain

HFIELD_BASE_M = 1e-4  # the slab under the surface: Newton's value for a heightfield without one


def lane_terrain(terrain_type: str, level: int, num_robots: int, duration_s: float, speed_m_s: float,
                 seed: int = 0) -> Terrain:
    """The course of a ``--task eval`` terrain run (paper level 1..10), generated on the CPU: the same
    config (lanes, replicas, length, seed) and hence the same heights as the Newton env's."""
    from apt_warp.eval.rollout import EvalCase, eval_terrain
    from terrains.terrain import generate_terrain

    case = EvalCase(vx_m_s=speed_m_s, tau_dec_scale=1.0, terrain=terrain_type, level=level)
    tc, _ = eval_terrain(case, num_robots, duration_s, seed)
    return generate_terrain(tc, device="cpu")


def add_hfield(spec: mujoco.MjSpec, terrain: Terrain, name: str = "floor"):
    """Add the course to ``spec`` as an ``hfield`` asset and its geom (returned). MuJoCo stores the
    elevation normalised to [0, 1] over ``size[2]`` above the geom's z, row 0 at the geom's -y edge:
    the geom sits at the grid's centre, lowered to the lowest vertex (newton's SolverMuJoCo does the same)."""
    h = terrain.heights_np.astype(np.float64)
    lo, hi = float(h.min()), float(h.max())
    span = max(hi - lo, 1e-4)  # a flat course still needs a positive elevation range
    hx, hy = 0.5 * terrain.size_xy[0], 0.5 * terrain.size_xy[1]
    field = spec.add_hfield()
    field.name, field.nrow, field.ncol = f"{name}_hfield", terrain.nrow, terrain.ncol
    field.size = [hx, hy, span, HFIELD_BASE_M]
    field.userdata = ((h - lo) / span).ravel().tolist()
    geom = spec.worldbody.add_geom()
    geom.name, geom.type, geom.hfieldname = name, mujoco.mjtGeom.mjGEOM_HFIELD, field.name
    geom.pos = [terrain.origin_xy[0] + hx, terrain.origin_xy[1] + hy, lo]
    return geom


def lane_origins(terrain: Terrain, num_robots: int) -> np.ndarray:
    """[N, 3] spawn points [m] on the surface: robot i on replica ``i % replicas`` of the course's only
    (type, level), at the centre of its flat spawn zone (``Terrain.lane_origins``)."""
    cfg = terrain.config
    if len(cfg.types) != 1 or len(cfg.level_indices) != 1:
        raise ValueError(f"a sim2sim course has one type and one level, got {cfg.types} x {cfg.level_indices}")
    lanes = [terrain.lane_index(cfg.types[0], cfg.level_indices[0], i % cfg.replicas) for i in range(num_robots)]
    return terrain.lane_origins[np.asarray(lanes)].astype(np.float64)
