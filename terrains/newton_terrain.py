"""Put a :class:`~terrains.terrain.Terrain` into a Newton model as one static heightfield shape.

The shape is added outside any world (``body=-1``, world -1), so every replicated world collides
with the same course. Why a heightfield and not a mesh: with SolverMuJoCo's own contacts
(``use_mujoco_contacts=True``) a Newton heightfield becomes a MuJoCo ``hfield`` and collides
prism by prism, while a triangle mesh is reduced to its convex hull (SPEC section 11).

Contact budget: MuJoCo-Warp writes up to 4 contacts per geom-hfield pair (4 feet, more when a shank
or the base touches); ``nconmax``/``njmax`` are per world. :func:`contact_budget` gives a safe size.
"""

from __future__ import annotations

from contextlib import contextmanager
from unittest.mock import patch

import numpy as np
import warp as wp

from terrains.terrain import Terrain


def heightfield_of(terrain: Terrain):
    """The course as a ``newton.Heightfield`` and the world transform of its centre."""
    import newton

    hx, hy = 0.5 * terrain.size_xy[0], 0.5 * terrain.size_xy[1]
    data = terrain.heights_np
    z_lo, z_hi = float(data.min()), float(data.max())
    if z_hi - z_lo < 1e-6:  # a flat course: uniform data sits at min_z, keep a positive range
        z_hi = z_lo + 1e-3
    hf = newton.Heightfield(data=data, nrow=terrain.nrow, ncol=terrain.ncol, hx=hx, hy=hy, min_z=z_lo, max_z=z_hi)
    center = wp.vec3(terrain.origin_xy[0] + hx, terrain.origin_xy[1] + hy, 0.0)
    return hf, wp.transform(center, wp.quat_identity())


@contextmanager
def coarse_heightfield_meshes():
    """Inside it, ``ModelBuilder.finalize`` gives each heightfield a 2 x 2 stand-in of its triangle mesh.

    Newton turns every heightfield shape into a watertight triangle mesh with a BVH, for its own
    collision pipeline, ray casts and picking. Nothing here queries it (the ground contacts, height
    samples and LiDAR read the grid; MuJoCo's own contacts use its ``hfield``), and for the paper course
    it is 99 M triangles: about a minute of the CPU's env build and gigabytes of the model
    (experiments/bvh_constructor.py). The heightfield itself, which the MuJoCo solver converts and Newton's
    viewer meshes for drawing, is untouched."""
    import newton

    real = newton.Mesh.create_heightfield

    def coarse(heightfield, *args, **kwargs):
        # at the lowest point, so that a viewer's pick ray meets the robots before the stand-in
        return real(np.full((2, 2), float(np.min(heightfield)), dtype=np.float32), *args, **kwargs)

    with patch.object(newton.Mesh, "create_heightfield", staticmethod(coarse)):
        yield


def add_terrain(builder, terrain: Terrain, cfg=None, label: str = "terrain") -> int:
    """Add the course to ``builder`` (a ``newton.ModelBuilder``) as a shared static heightfield.

    Call it outside any world context (after ``builder.replicate``). ``cfg`` is an optional
    ``ModelBuilder.ShapeConfig`` (friction, contact gap); the builder default is used otherwise.
    Returns the shape index.
    """
    if builder.current_world != -1:
        raise RuntimeError(
            f"add_terrain: builder is inside world {builder.current_world}; add the terrain after "
            "replicate()/end_world() so all worlds share it"
        )
    hf, xform = heightfield_of(terrain)
    return builder.add_shape_heightfield(heightfield=hf, xform=xform, cfg=cfg, label=label)


def spawn_origins(terrain: Terrain, lanes: np.ndarray) -> np.ndarray:
    """(n, 3) spawn points [m] on the terrain surface for an array of lane indices."""
    return terrain.lane_origins[np.asarray(lanes, dtype=np.int64)]


def contact_budget(num_collision_geoms: int = 9, per_pair: int = 4) -> tuple[int, int]:
    """(nconmax, njmax) per world for a robot on the heightfield (MuJoCo contacts, condim 3)."""
    nconmax = max(32, num_collision_geoms * per_pair)
    return nconmax, 4 * nconmax
