"""Throughput of the perception kernels: 210 teacher height samples and the 2D LiDAR per world.

    python -m bench.perception_throughput --device cuda     # 4096 worlds on the paper-sized course
    python -m bench.perception_throughput --device cpu      # 64 worlds on the default course

Worlds stand at random points of random lanes (base 0.48 m above the surface, yaw +-0.3 rad,
pitch +-0.1 rad, roll +-0.1 rad). Rows: height samples (one launch), LiDAR raycast (the scan-plane
cast + bins; the cast alone; the bins alone), the same with the fan rolling with the body
(``raycast_3d``, one grid walk per beam, and how far its profiles are from the default's), LiDAR
heightmap mode, and, for comparison, the body-fixed beams cast with ``wp.mesh_query_ray`` against a
BVH of the same triangles, and coarser beam fans (``--angle-steps``):
their time, and how far their 45-bin profiles are from the default fan's at the same poses. On CUDA
every row is a captured graph.
Each row is the best of 5 timed blocks of ``--iters`` launches.
Each row's share of one policy step (4 physics steps) of the bare simulation on flat ground: on CUDA
that step is timed in the same run (a ``QuadrupedSim`` of the env's configuration on a plane, static
stance); on the CPU, or with ``--no-sim-step``, it comes from the same card's
``bench/results/env_throughput_<card>.json`` ('bare sim, plane' rows) or ``sim_throughput_<card>.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from bench.common import RESULTS_DIR, card_tag, device_name, print_table, time_stance_sim, write_json


POLICY_DT_S = 0.01  # the env's policy step (EnvConfig.policy_dt_s), for the LiDAR's scans per step


def random_poses(terrain, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    lanes = rng.integers(0, terrain.num_lanes, n)
    pos = terrain.lane_origins[lanes].astype(np.float64)
    pos[:, 0] += rng.uniform(0.0, terrain.config.lane_course_length_m - terrain.config.spawn_length_m, n)
    pos[:, 2] = terrain.height_at(pos[:, 0], pos[:, 1]) + 0.48
    yaw, pitch, roll = rng.uniform(-0.3, 0.3, n), rng.uniform(-0.1, 0.1, n), rng.uniform(-0.1, 0.1, n)
    # xyzw of R = Rz(yaw) Ry(pitch) Rx(roll): yaw, then pitch and roll about the body axes
    cy, sy, cp, sp, cr, sr = (f(a / 2) for a in (yaw, pitch, roll) for f in (np.cos, np.sin))
    quat = np.stack([cy * cp * sr - sy * sp * cr, cy * sp * cr + sy * cp * sr, sy * cp * cr - cy * sp * sr,
                     cy * cp * cr + sy * sp * sr], axis=1)
    return pos.astype(np.float32), quat.astype(np.float32)


def time_it(fn, device, iters: int, repeats: int = 5, capture: bool = True) -> float:
    """Seconds per call, best of ``repeats`` timed blocks of ``iters`` calls (robust on a shared
    machine); on CUDA (with ``capture``) the call is captured once and replayed as a graph."""
    import warp as wp

    fn()
    wp.synchronize_device(device)
    if capture and wp.get_device(device).is_cuda:
        with wp.ScopedCapture(device=device) as cap:
            fn()
        fn = lambda: wp.capture_launch(cap.graph)  # noqa: E731
        fn()
    wp.synchronize_device(device)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(iters):
            fn()
        wp.synchronize_device(device)
        best = min(best, (time.perf_counter() - t0) / iters)
    return best


def mesh_of(terrain, device):
    import warp as wp

    from apt_warp.export.terrain_usd import terrain_mesh

    points, tris, _ = terrain_mesh(terrain)
    return wp.Mesh(points=wp.array(points, dtype=wp.vec3, device=device),
                   indices=wp.array(tris.ravel(), dtype=wp.int32, device=device))


def build_mesh_kernel():
    import warp as wp

    @wp.kernel
    def mesh_cast(mesh: wp.uint64, base_pos: wp.array(dtype=wp.vec3), base_quat: wp.array(dtype=wp.quat),
                  sensor_b: wp.vec3, dirs_b: wp.array(dtype=wp.vec3), max_range: float,
                  ranges: wp.array2d(dtype=wp.float32)):
        w, k = wp.tid()
        q = base_quat[w]
        o = base_pos[w] + wp.quat_rotate(q, sensor_b)
        hit = wp.mesh_query_ray(mesh, o, wp.quat_rotate(q, dirs_b[k]), max_range)
        ranges[w, k] = wp.where(hit.result, hit.t, -1.0)

    return mesh_cast


def profile_agreement(ref: np.ndarray, other: np.ndarray, no_return: float) -> dict:
    """How far a LiDAR profile [W, B] is from the reference one: share of bins whose return / no-return
    state matches, and the absolute height difference over the bins with a return in both [m]."""
    ref_hit, hit = ref != no_return, other != no_return
    both = ref_hit & hit
    d = np.abs(ref[both] - other[both])
    return {"state_agreement": float(np.mean(ref_hit == hit)),
            "mean_abs_diff_m": float(d.mean()) if d.size else None,
            "p95_abs_diff_m": float(np.percentile(d, 95)) if d.size else None,
            "max_abs_diff_m": float(d.max()) if d.size else None}


def run(device: str, n: int, preset: str, iters: int, with_mesh: bool,
        blocks: tuple[int, ...] = (), angle_steps: tuple[float, ...] = (),
        chunks: tuple[float, ...] = ()) -> tuple[list[dict], dict]:
    import dataclasses

    import warp as wp

    from kernels.height_samples import HeightSampler, grid_from_terrain
    from kernels.lidar import Lidar2D, LidarConfig
    from kernels.sensor_layout import advance_scan_clocks, scan_phases
    from terrains import TERRAIN_PRESETS, generate_terrain

    t0 = time.perf_counter()
    terrain = generate_terrain(TERRAIN_PRESETS[preset](), device=device)
    wp.synchronize_device(device)
    gen_s = time.perf_counter() - t0
    grid = grid_from_terrain(terrain)
    p, q = random_poses(terrain, n)
    pos = wp.array(p, dtype=wp.vec3, device=device)
    quat = wp.array(q, dtype=wp.quat, device=device)

    sampler = HeightSampler(device=device)
    samples = wp.zeros((n, sampler.num_points), dtype=wp.float32, device=device)
    lidar = Lidar2D(n, device=device)
    body = Lidar2D(n, device=device, cfg=LidarConfig(mode="raycast_3d"))
    hmap = Lidar2D(n, device=device, cfg=LidarConfig(mode="heightmap"))
    c = lidar.cfg
    bins = wp.zeros((n, c.num_bins), dtype=wp.float32, device=device)
    rays = n * c.num_rays

    rows = []

    def row(name, fn, items, unit):
        s = time_it(fn, device, iters)
        rows.append({"kernel": name, "worlds": n, "ms": s * 1e3, "items": items, "unit": unit, "per_s": items / s})

    row("height samples (210/world)", lambda: sampler.launch(grid, pos, quat, samples), n * 210, "samples")
    row(f"lidar raycast: cast + bins ({c.num_rays} beams)", lambda: lidar.launch(grid, pos, quat, bins), rays, "rays")
    row("lidar raycast: cast only", lambda: lidar.cast(grid, pos, quat), rays, "rays")
    row("lidar raycast: bins only (45/world)", lambda: lidar.bin(bins), n * c.num_bins, "bins")
    per_step = c.scans_per_step(POLICY_DT_S)
    due = None
    if per_step is not None:  # the env's schedule: the worlds whose scan clock wraps at one policy step
        due = advance_scan_clocks(scan_phases(n), per_step)
        active = wp.array(due, dtype=wp.bool, device=device)
        row(f"lidar raycast at {c.scan_rate_hz:g} Hz: cast + bins ({int(due.sum())} of {n} worlds due)",
            lambda: lidar.launch(grid, pos, quat, bins, active), int(due.sum()) * c.num_rays, "rays")
    row("lidar raycast_3d (fan rolls with the body): cast + bins", lambda: body.launch(grid, pos, quat, bins), rays,
        "rays")
    row("lidar raycast_3d: cast only", lambda: body.cast(grid, pos, quat), rays, "rays")
    if due is not None:
        row(f"lidar raycast_3d at {c.scan_rate_hz:g} Hz: cast + bins", lambda: body.launch(grid, pos, quat, bins, active),
            int(due.sum()) * c.num_rays, "rays")
    row("lidar heightmap mode (45/world)", lambda: hmap.launch(grid, pos, quat, bins), n * c.num_bins, "bins")
    for block in blocks:  # the 3D grid walk's skip-block size: the best choice depends on the device
        g = grid_from_terrain(terrain, block)
        row(f"lidar raycast_3d: cast only, {block}x{block}-cell blocks", lambda g=g: body.cast(g, pos, quat), rays,
            "rays")
    for chunk in chunks:  # the scan-plane cast's chunk length: speed only, the hits are the same
        fan = Lidar2D(n, device=device, cfg=dataclasses.replace(c, chunk_m=float(chunk)))
        row(f"lidar raycast: cast only, {chunk:g} m chunks", lambda fan=fan: fan.cast(grid, pos, quat), rays, "rays")
    lidar.launch(grid, pos, quat, bins)
    plane_bins = bins.numpy().copy()
    body.launch(grid, pos, quat, bins)
    extra = {"raycast_3d_vs_raycast_profiles": profile_agreement(plane_bins, bins.numpy(), c.no_return_m)}
    extra |= {"terrain_generation_s": gen_s, "grid": [terrain.nrow, terrain.ncol], "lidar_scan_rate_hz": c.scan_rate_hz,
             "lidar_worlds_due_per_step": None if due is None else int(due.sum())}
    if angle_steps:  # coarser beam fans: time, and how far their profiles are from the default fan's
        lidar.launch(grid, pos, quat, bins)
        ref = bins.numpy().copy()
        extra["angle_steps"] = []
        for step in angle_steps:
            cfg = dataclasses.replace(c, angle_step_deg=float(step))
            fan = Lidar2D(n, device=device, cfg=cfg)
            out = wp.zeros((n, cfg.num_bins), dtype=wp.float32, device=device)
            row(f"lidar raycast: cast + bins, {step:g} deg ({cfg.num_rays} beams)",
                lambda fan=fan, out=out: fan.launch(grid, pos, quat, out), n * cfg.num_rays, "rays")
            if due is not None:
                row(f"lidar raycast at {c.scan_rate_hz:g} Hz, {step:g} deg ({cfg.num_rays} beams)",
                    lambda fan=fan, out=out: fan.launch(grid, pos, quat, out, active), int(due.sum()) * cfg.num_rays,
                    "rays")
            fan.launch(grid, pos, quat, out)
            extra["angle_steps"].append({"angle_step_deg": float(step), "beams": cfg.num_rays,
                                         **profile_agreement(ref, out.numpy(), c.no_return_m)})
    if with_mesh:
        t0 = time.perf_counter()
        mesh = mesh_of(terrain, device)
        wp.synchronize_device(device)
        extra["mesh_bvh_build_s"] = time.perf_counter() - t0
        kernel = build_mesh_kernel()
        ranges = wp.zeros((n, c.num_rays), dtype=wp.float32, device=device)
        sensor = wp.vec3(*c.sensor_pos_b)
        row("compare: wp.mesh_query_ray cast only",
            lambda: wp.launch(kernel, dim=ranges.shape, inputs=[mesh.id, pos, quat, sensor, body.ray_dirs_b,
                              c.max_range_m], outputs=[ranges], device=device), rays, "rays")
        body.cast(grid, pos, quat)
        a, b = body.ranges.numpy(), ranges.numpy()
        extra["mesh_vs_grid_hit_agreement"] = float(np.mean((a > 0) == (b > 0)))
        both = (a > 0) & (b > 0)
        extra["mesh_vs_grid_max_range_diff_m"] = float(np.abs(a[both] - b[both]).max()) if both.any() else None
    return rows, extra


def policy_step_ms(device: str, n: int, measure: bool) -> tuple[float | None, str | None]:
    """One policy step of the bare simulation on flat ground at ``n`` worlds [ms], and where it came from:
    measured here (``measure``: a ``QuadrupedSim`` of the env's configuration on a plane, static stance,
    same run and card), else the fastest 'bare sim, plane' row of ``bench/env_throughput.py`` on this
    card, else ``bench/sim_throughput.py``'s row on this card."""
    if measure:
        from apt_warp.sim import QuadrupedSim, SimConfig

        steps = 100
        wall = time_stance_sim(QuadrupedSim(SimConfig(num_worlds=n, device=device)), steps, 20)
        return 1e3 * wall / steps, "measured in this run (QuadrupedSim on a plane, static stance)"
    tag = card_tag(device)
    path = RESULTS_DIR / f"env_throughput_{tag}.json"
    if path.is_file():
        rates = [r["policy_steps_per_s"] for r in json.loads(path.read_text()).get("rows", [])
                 if r.get("variant", "").startswith("bare sim, plane") and r.get("worlds") == n]
        if rates:
            return 1e3 * n / max(rates), path.name
    path = RESULTS_DIR / f"sim_throughput_{tag}.json"
    if path.is_file():
        for r in json.loads(path.read_text()).get("rows", []):
            if r.get("variant") == "ours" and r.get("worlds") == n:
                return 1e3 * n / r["policy_steps_per_s"], path.name
    return None, None


COLUMNS = [
    ("kernel", "kernel", "s"),
    ("worlds", "worlds", "d"),
    ("ms", "ms/launch", ".3f"),
    ("per_s", "items/s", ",.0f"),
    ("unit", "item", "s"),
    ("share_of_policy_step", "of policy step", ".2%"),
]


def add_course_args(p: argparse.ArgumentParser) -> None:
    """The arguments the perception benches share: device, world count, course, timed launches."""
    p.add_argument("--device", default="cpu")
    p.add_argument("--worlds", type=int, default=None, help="default: 4096 on CUDA, 64 on CPU")
    p.add_argument("--preset", default=None, choices=["default", "paper"], help="course (default: paper on CUDA)")
    p.add_argument("--iters", type=int, default=None)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_course_args(p)
    p.add_argument("--no-mesh", action="store_true", help="skip the wp.mesh_query_ray comparison")
    p.add_argument("--no-sim-step", action="store_true",
                   help="on CUDA, take the policy step from the card's committed bench JSONs instead of timing "
                        "a bare simulation on a plane in this run")
    p.add_argument("--chunks", type=float, nargs="*", default=[0.05, 0.2],
                   help="also time the scan-plane cast alone with these chunk lengths [m] (default: "
                        "LidarConfig.chunk_m)")
    p.add_argument("--blocks", type=int, nargs="*", default=[8, 32, 64],
                   help="also time the cast alone with these skip-block sizes [cells] "
                        "(the default grid uses kernels.height_samples.DEFAULT_BLOCK)")
    p.add_argument("--angle-steps", type=float, nargs="*", default=[0.5, 1.0],
                   help="also time fans with these beam spacings [deg] (default fan: LidarConfig.angle_step_deg) and "
                        "compare their profiles with the default fan's")
    p.add_argument("--out", default=None, help="JSON path (default bench/results/perception_<card>.json)")
    args = p.parse_args()

    from apt_warp.warp_init import init_warp

    init_warp()
    gpu = args.device.startswith("cuda")
    n = args.worlds or (4096 if gpu else 64)
    preset = args.preset or ("paper" if gpu else "default")
    iters = args.iters or (100 if gpu else 6)
    if any(not a > 0 for a in args.angle_steps):
        p.error(f"--angle-steps must be > 0 degrees, got {args.angle_steps}")
    if any(not c > 0 for c in args.chunks):
        p.error(f"--chunks must be > 0 m, got {args.chunks}")
    rows, extra = run(args.device, n, preset, iters, not args.no_mesh, tuple(args.blocks), tuple(args.angle_steps),
                      tuple(args.chunks))
    step_ms, step_source = policy_step_ms(args.device, n, gpu and not args.no_sim_step)
    for r in rows:
        r["share_of_policy_step"] = r["ms"] / step_ms if step_ms else None
    name = device_name(args.device)
    print(f"device: {name}; course '{preset}' {extra['grid'][0]} x {extra['grid'][1]} vertices; best of 5 x {iters} timed launches")
    print_table(rows, COLUMNS)
    by_name = {r["kernel"]: r["ms"] for r in rows}
    every = rows[0]["ms"] + rows[1]["ms"]
    scheduled = rows[0]["ms"] + next((v for k, v in by_name.items() if " Hz: " in k), rows[1]["ms"])
    for label, ms in (("every policy step", every), (f"at the env's LiDAR rate ({extra['lidar_scan_rate_hz']} Hz)", scheduled)):
        line = f"height samples + lidar raycast, {label}: {ms:.3f} ms per policy step"
        if step_ms:
            line += f" = {ms / step_ms:.2%} of one policy step ({step_ms:.3f} ms, {step_source}, flat ground)"
        print(line)
    for a in extra.get("angle_steps", []):
        print(f"{a['angle_step_deg']:g} deg fan ({a['beams']} beams) against the default: return/no-return agrees in "
              f"{a['state_agreement']:.1%} of bins; where both return, |diff| mean {a['mean_abs_diff_m']:.4f} m, "
              f"p95 {a['p95_abs_diff_m']:.4f} m, max {a['max_abs_diff_m']:.3f} m")
    a = extra["raycast_3d_vs_raycast_profiles"]
    print(f"raycast_3d (fan rolls with the body) against raycast (roll taken out), roll +-0.1 rad: return/no-return "
          f"agrees in {a['state_agreement']:.1%} of bins; where both return, |diff| mean {a['mean_abs_diff_m']:.4f} m, "
          f"p95 {a['p95_abs_diff_m']:.4f} m, max {a['max_abs_diff_m']:.3f} m")
    print({k: v for k, v in extra.items() if k not in ("angle_steps", "raycast_3d_vs_raycast_profiles")})
    out = Path(args.out) if args.out else RESULTS_DIR / f"perception_{card_tag(args.device)}.json"
    write_json(out, {"device": name, "preset": preset, "worlds": n, "timed_launches": iters,
                     "height_samples_plus_lidar_ms": every, "height_samples_plus_lidar_at_scan_rate_ms": scheduled,
                     "policy_step_ms": step_ms, "policy_step_source": step_source, **extra, "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
