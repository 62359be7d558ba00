"""Throughput of the student's depth images: our heightfield ray cast (kernels/depth_camera.py) against
Newton's SensorCamera rendering the same terrain, at the same camera poses.

    python -m bench.depth_camera_throughput --device cuda     # 4096 worlds on the paper-sized course
    python -m bench.depth_camera_throughput --device cpu      # 64 worlds on the default course

Poses as in bench/perception_throughput.py (random points of random lanes, base 0.48 m up, yaw
+-0.3, pitch and roll +-0.1 rad); camera of ``DepthCameraConfig`` (106 x 60 px). The SensorCamera
model holds the terrain and one shapeless body per world (it renders view i in world i), so both
see the terrain alone. Rows: our render of every world, the same with only a third of the worlds
due (a 30 Hz camera at the 100 Hz policy rate), SensorCamera's forward depth of every world (with
``--no-sensor-camera``, not run). Agreement: the share of pixels within 1 cm and 5 cm of each other,
after mapping SensorCamera's 0 (no hit) and depths beyond ``far_m`` to ``far_m``; SensorCamera meshes
the heightfield with the other diagonal split per cell than MuJoCo's collision surface (which ours
casts against), so rough ground differs by up to the roughness. Each row is the best of 5 timed
blocks of ``--iters`` calls; on CUDA ours is a captured graph, SensorCamera plain.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from bench.common import RESULTS_DIR, card_tag, device_name, print_table, write_json
from bench.perception_throughput import add_course_args, random_poses, time_it

TO_SENSOR_CAMERA = ((0.0, 0.0, -1.0), (-1.0, 0.0, 0.0), (0.0, 1.0, 0.0))
"""Our camera frame (x optical axis, y left, z up) to SensorCamera's (looks along -z, y up, x right)."""


def camera_transforms(cfg, pos: np.ndarray, quat: np.ndarray) -> list:
    """SensorCamera's world transform of every world's camera (wp.transformf): base pose, then the
    mount (:func:`kernels.depth_camera.camera_quat_b`), then the change of camera convention."""
    import warp as wp

    from kernels.depth_camera import camera_quat_b

    mount = camera_quat_b(cfg) * wp.quat_from_matrix(wp.mat33(*[v for row in TO_SENSOR_CAMERA for v in row]))
    out = []
    for p, q in zip(pos, quat):
        base = wp.quat(*[float(v) for v in q])
        centre = wp.vec3(*[float(v) for v in p]) + wp.quat_rotate(base, wp.vec3(*cfg.pos_b))
        out.append(wp.transform(centre, base * mount))
    return out


def sensor_camera_model(terrain, n: int, device: str):
    import newton
    import warp as wp

    from terrains.newton_terrain import heightfield_of

    b = newton.ModelBuilder()
    for _ in range(n):
        b.begin_world()
        b.add_body(xform=wp.transform((0.0, 0.0, -50.0), wp.quat_identity()), mass=1.0)
        b.end_world()
    hf, xf = heightfield_of(terrain)
    b.add_shape_heightfield(heightfield=hf, xform=xf)
    return b.finalize(device=device)


def run(device: str, n: int, preset: str, iters: int, sensor_camera: bool) -> tuple[list[dict], dict]:
    import warp as wp

    from kernels.depth_camera import DepthCamera
    from kernels.height_samples import grid_from_terrain
    from kernels.sensor_layout import DepthCameraConfig
    from terrains import TERRAIN_PRESETS, generate_terrain

    cfg = DepthCameraConfig()
    terrain = generate_terrain(TERRAIN_PRESETS[preset](), device=device)
    grid = grid_from_terrain(terrain)
    p, q = random_poses(terrain, n)
    pos = wp.array(p, dtype=wp.vec3, device=device)
    quat = wp.array(q, dtype=wp.quat, device=device)
    cam = DepthCamera(cfg, device=device)
    img = wp.zeros((n, cfg.height, cfg.width), dtype=wp.float32, device=device)
    px = n * cfg.height * cfg.width
    rows = []

    def row(name, fn, frames, capture=True):
        s = time_it(fn, device, iters, capture=capture)
        rows.append({"renderer": name, "worlds": n, "ms": 1e3 * s, "frames": frames, "frames_per_s": frames / s,
                     "pixels_per_s": frames * cfg.height * cfg.width / s})

    row("ours (heightfield ray cast), every world", lambda: cam.launch(grid, pos, quat, img), n)
    due = np.arange(n) % 3 == 0
    active = wp.array(due, dtype=wp.bool, device=device)
    row("ours, a third of the worlds due (30 Hz camera, 100 Hz policy)", lambda: cam.launch(grid, pos, quat, img, active),
        int(due.sum()))
    cam.launch(grid, pos, quat, img)
    ours = img.numpy()
    extra = {"camera": {"width": cfg.width, "height": cfg.height, "vfov_deg": cfg.vfov_deg,
                        "pitch_down_deg": cfg.pitch_down_deg, "far_m": cfg.far_m},
             "grid": [terrain.nrow, terrain.ncol], "pixels_per_frame": cfg.height * cfg.width,
             "ours_far_share": float(np.mean(ours >= cfg.far_m))}
    if sensor_camera:
        from newton.sensors import SensorCamera

        t0 = time.perf_counter()
        model = sensor_camera_model(terrain, n, device)
        sc = SensorCamera(model, load_textures=False)
        state = model.state()
        rays = SensorCamera.compute_camera_rays_pinhole(cfg.width, cfg.height, camera_fov=math.radians(cfg.vfov_deg),
                                                        device=device)
        xforms = wp.array(camera_transforms(cfg, p, q), dtype=wp.transformf, device=device)
        depth = sc.allocate_image_depth_forward(n, cfg.width, cfg.height)
        wp.synchronize_device(device)
        extra["sensor_camera_build_s"] = time.perf_counter() - t0
        row("Newton SensorCamera, forward depth, every world",
            lambda: sc.update(state, xforms, rays, forward_depth_image=depth), n, capture=False)
        theirs = depth.numpy()
        theirs = np.where((theirs <= 0) | (theirs > cfg.far_m), cfg.far_m, theirs)
        d = np.abs(ours - theirs)
        extra["agreement"] = {"within_1cm": float(np.mean(d < 0.01)), "within_5cm": float(np.mean(d < 0.05)),
                              "mean_abs_diff_m": float(d.mean()), "p99_abs_diff_m": float(np.percentile(d, 99))}
    extra["pixels_total"] = px
    return rows, extra


COLUMNS = [("renderer", "renderer", "s"), ("worlds", "worlds", "d"), ("ms", "ms/call", ".3f"),
           ("frames_per_s", "frames/s", ",.0f"), ("pixels_per_s", "pixels/s", ",.0f")]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_course_args(p)
    p.add_argument("--no-sensor-camera", action="store_true", help="skip Newton's SensorCamera")
    p.add_argument("--out", default=None, help="JSON path (default bench/results/depth_camera_<card>.json)")
    args = p.parse_args()

    from apt_warp.warp_init import init_warp

    init_warp()
    gpu = args.device.startswith("cuda")
    n = args.worlds or (4096 if gpu else 64)
    if n <= 0:
        p.error(f"--worlds must be positive, got {n}")
    preset = args.preset or ("paper" if gpu else "default")
    iters = args.iters or (20 if gpu else 3)
    rows, extra = run(args.device, n, preset, iters, not args.no_sensor_camera)
    name = device_name(args.device)
    print(f"device: {name}; course '{preset}' {extra['grid'][0]} x {extra['grid'][1]} vertices; "
          f"{extra['camera']['width']} x {extra['camera']['height']} px; best of 5 x {iters} timed calls")
    print_table(rows, COLUMNS)
    if "agreement" in extra:
        a = extra["agreement"]
        print(f"ours against SensorCamera: {a['within_1cm']:.1%} of pixels within 1 cm, {a['within_5cm']:.1%} within "
              f"5 cm; mean |diff| {a['mean_abs_diff_m']:.4f} m, p99 {a['p99_abs_diff_m']:.3f} m")
    out = Path(args.out) if args.out else RESULTS_DIR / f"depth_camera_{card_tag(args.device)}.json"
    write_json(out, {"device": name, "preset": preset, "worlds": n, "timed_calls": iters, **extra, "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
