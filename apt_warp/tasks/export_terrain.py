"""``--task export-terrain``: generate the course and write it as a USD mesh (Z up, metres)."""

from __future__ import annotations

import argparse
from pathlib import Path

from apt_warp.tasks.registry import register_task


def _add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--stride", type=int, default=1,
                   help="keep every N-th grid line of the heightfield in the mesh (default 1: full resolution)")
    p.add_argument("--terrain-seed", type=int, default=None, help="course seed (default: --seed)")


@register_task("export-terrain", "write the training course as a USD mesh (per-type colours) to --out",
               add_arguments=_add_arguments, presets=("default", "paper"))
def run(args: argparse.Namespace) -> int:
    import time

    from apt_warp.export.terrain_usd import write_terrain_usd
    from apt_warp.warp_init import init_warp
    from terrains import TERRAIN_PRESETS, generate_terrain

    if args.stride < 1:
        raise SystemExit("--stride must be >= 1")
    init_warp()
    seed = args.seed if args.terrain_seed is None else args.terrain_seed
    cfg = TERRAIN_PRESETS[args.preset]().replace(seed=seed)
    t0 = time.perf_counter()
    terrain = generate_terrain(cfg, device=args.device)
    gen_s = time.perf_counter() - t0
    out = Path(args.out or "artifacts/terrain.usda")
    t0 = time.perf_counter()
    write_terrain_usd(terrain, out, stride=args.stride)
    lo, hi = terrain.bounds
    print(f"export-terrain ({args.preset}): {terrain.num_lanes} lanes, grid {terrain.nrow} x {terrain.ncol} "
          f"at {terrain.resolution_m} m, extent {lo.round(3).tolist()} .. {hi.round(3).tolist()} m")
    print(f"  generated in {gen_s:.2f} s, wrote {out} ({out.stat().st_size / 1e6:.1f} MB, stride {args.stride}) "
          f"in {time.perf_counter() - t0:.2f} s")
    if out.stat().st_size > 100e6:
        print("  hint: a .usdc path writes binary (about 3x smaller); --stride 2 keeps a quarter of the vertices")
    return 0
