"""How long does the CPU take to build the Warp mesh that Newton makes of the course's heightfield?

    python -m experiments.bvh_constructor                 # the paper course: SAH (Warp's CPU default), median

Newton's ``ModelBuilder.finalize`` turns every heightfield shape into a triangle mesh with a BVH
(``Mesh.create_heightfield``, then ``wp.Mesh``). No kernel of this project queries that mesh: the ground
contacts, the height samples and the LiDAR read the heightfield grid, and with MuJoCo's own contacts
MuJoCo-Warp collides against its ``hfield``. So only the build time matters, and on the CPU Warp builds the
BVH with SAH, its slowest constructor. This builds the same mesh as ``finalize`` does and times ``wp.Mesh``
with each constructor on the CPU, then (``--sim-build``) times a whole ``QuadrupedSim`` build on the course
with Newton's full mesh and with the 2 x 2 stand-in that ``SimConfig.heightfield_mesh`` off gives
(``terrains.newton_terrain.coarse_heightfield_meshes``).
"""

from __future__ import annotations

import argparse
import time

from experiments import write_cpu_rows

COLUMNS = [("course", "course", "s"), ("triangles", "triangles", "d"), ("constructor", "BVH", "s"),
           ("build_s", "build [s]", ".2f")]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", choices=("paper", "default"), default="paper", help="terrain preset (default: paper)")
    p.add_argument("--constructors", nargs="+", default=["sah", "median"], choices=("sah", "median"),
                   help="Warp's CPU BVH constructors to time (default: sah median)")
    p.add_argument("--sim-build", action="store_true",
                   help="also time QuadrupedSim builds on the course with heightfield_mesh on and off")
    p.add_argument("--worlds", type=int, default=16, help="worlds of the --sim-build builds (default: 16)")
    p.add_argument("--out", default=None, help="result JSON (default: experiments/results/bvh_constructor_cpu.json)")
    args = p.parse_args()

    import numpy as np
    import warp as wp
    from newton import Mesh

    from terrains.config import TERRAIN_PRESETS
    from terrains.newton_terrain import heightfield_of
    from terrains.terrain import generate_terrain

    wp.init()
    terrain = generate_terrain(TERRAIN_PRESETS[args.preset](), device="cpu")
    hf, _ = heightfield_of(terrain)
    heights = hf.min_z + hf.data * (hf.max_z - hf.min_z)
    # as ModelBuilder.finalize builds it: ij-indexed heights, the bottom cap just below the lowest point
    t0 = time.perf_counter()
    mesh = Mesh.create_heightfield(heightfield=heights.T, extent_x=hf.hx * 2.0, extent_y=hf.hy * 2.0,
                                   ground_z=min(hf.min_z, hf.max_z) - 1e-3 * max(1.0, hf.hx, hf.hy),
                                   compute_inertia=False)
    triangulate_s = time.perf_counter() - t0
    points = wp.array(np.asarray(mesh.vertices, dtype=np.float32), dtype=wp.vec3, device="cpu")
    indices = wp.array(np.asarray(mesh.indices, dtype=np.int32).ravel(), dtype=wp.int32, device="cpu")
    rows = []
    for c in args.constructors:
        t0 = time.perf_counter()
        built = wp.Mesh(points=points, indices=indices, bvh_constructor=c)
        rows.append({"course": args.preset, "triangles": len(indices) // 3, "constructor": c,
                     "build_s": time.perf_counter() - t0})
        del built
    builds = []
    if args.sim_build:
        from apt_warp.sim import QuadrupedSim, SimConfig
        from kernels.height_samples import grid_from_terrain
        from terrains.newton_terrain import add_terrain

        grid = grid_from_terrain(terrain)
        for full in (True, False):
            t0 = time.perf_counter()
            QuadrupedSim(SimConfig(num_worlds=args.worlds, heightfield_mesh=full),
                         terrain_fn=lambda b: add_terrain(b, terrain), ground_grid=grid)
            builds.append({"heightfield_mesh": full, "worlds": args.worlds, "build_s": time.perf_counter() - t0})
            print(f"QuadrupedSim build, heightfield_mesh={full}: {builds[-1]['build_s']:.1f} s")
    out = write_cpu_rows("bvh_constructor", args, rows, COLUMNS, grid=[terrain.nrow, terrain.ncol],
                         create_heightfield_s=triangulate_s, sim_builds=builds)
    print(f"create_heightfield (Newton, numpy): {triangulate_s:.2f} s; wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
