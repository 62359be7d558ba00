"""What the shank check costs: geometric clearance (kernels/body_clearance.py) or physics contacts?

    python -m bench.leg_clearance_cost --device cpu --worlds 64 256

Robots hold the static stance on the lanes of the obstacle course; per world count it times one
policy step (4 substeps) of the bare simulation in four settings:

* 'warp feet + clearance (trunk, thighs)': the foot contacts of kernels/foot_contacts.py and the
  clearance launch over the trunk and thigh points only (the check before the shanks);
* 'warp feet + clearance (trunk, thighs, shanks)': the same with the shank points (the default);
* 'MuJoCo feet': MuJoCo-Warp's own heightfield collision for the feet alone (the Warp foot
  contacts collide spheres only, so physics shank contacts need this path);
* 'MuJoCo feet + shank contacts': the same with the shank capsules as colliding geoms (a copy of
  hound.xml whose shank capsules are in the collision class).

The clearance rows add the timed clearance launch (once per policy step, as in the env) to the
step. The variants are timed in turn, ``--repeats`` rounds, each the best round (the machine is
shared). Writes bench/results/leg_clearance_cost_<card>.json.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from bench.common import RESULTS_DIR, card_tag, device_name, init_bench, print_table, time_loop, write_json


def _clearance_launcher(spec, sim, grid, with_shanks: bool):
    """(a callable that measures the clearance once -- clear + sample launches --, its points per world)."""
    import numpy as np
    import warp as wp

    from kernels.body_clearance import NUM_PARTS, BodyClearance, _clear_kernel, body_clearance_kernel, sample_points

    bc = BodyClearance(spec, sim.part_bodies, device=sim.device)
    capsules = [(spec.thigh_capsule_m, spec.thigh_capsule_radius_m)]
    if with_shanks:
        capsules.append((spec.shank_capsule_m, spec.shank_capsule_radius_m))
    pts, part, radius = sample_points(spec.trunk_box_pos_b_m, spec.trunk_box_half_m, capsules)
    dev = sim.device
    points, parts = wp.array(pts, dtype=wp.vec3, device=dev), wp.array(part, dtype=wp.int32, device=dev)
    radii = wp.array(radius, dtype=wp.float32, device=dev)
    n = sim.num_worlds
    out = wp.zeros((n, NUM_PARTS), dtype=wp.float32, device=dev)
    active = wp.array(np.ones(n, dtype=bool), dtype=wp.bool, device=dev)

    def launch():
        wp.launch(_clear_kernel, dim=out.shape, inputs=[active], outputs=[out], device=dev)
        wp.launch(body_clearance_kernel, dim=(n, len(pts)),
                  inputs=[grid, sim.state_0.body_q, sim.bodies_per_world, bc.part_body, points, parts, radii, active],
                  outputs=[out], device=dev)

    return launch, len(pts)


def _colliding(sim, suffix: str) -> int:
    """How many shapes named ``*suffix`` collide in the sim's model (a check that a variant is what it says)."""
    import newton

    flags = sim.model.shape_flags.numpy()
    return sum(1 for i, lbl in enumerate(sim.model.shape_label)
               if lbl.endswith(suffix) and flags[i] & int(newton.ShapeFlags.COLLIDE_SHAPES))


def _shank_collider_mjcf(spec) -> Path:
    """A copy of hound.xml whose shank capsules collide (class collision instead of clearance)."""
    text = Path(spec.mjcf_path).read_text()
    out = Path(tempfile.mkdtemp()) / "hound_shank_contacts.xml"
    out.write_text(text.replace('class="clearance" type="capsule"', 'class="collision" type="capsule"'))
    return out


def run(n: int, args, rows: list) -> None:
    """Build the three simulations, then time every variant in turn, ``--repeats`` rounds (the best
    round counts), so that drifting load on a shared machine hits all variants alike."""
    import dataclasses

    import torch
    import warp as wp

    from apt_warp.sim import QuadrupedSim, SimConfig
    from apt_warp.sim.stance import static_stance_torque
    from kernels.height_samples import grid_from_terrain
    from robots import load_robot_spec
    from terrains import TerrainConfig, generate_terrain
    from terrains.newton_terrain import add_terrain, contact_budget

    terrain = generate_terrain(TerrainConfig(), device=args.device)
    grid = grid_from_terrain(terrain)
    ncon, nj = contact_budget()
    base = SimConfig(num_worlds=n, device=args.device, nconmax=max(32, ncon), njmax=max(96, nj))
    spec = load_robot_spec()
    shank_spec = load_robot_spec(_shank_collider_mjcf(spec))

    def build(contacts, s):
        sim = QuadrupedSim(dataclasses.replace(base, ground_contacts=contacts), terrain_fn=lambda b: add_terrain(b, terrain),
                           spec=s, ground_grid=grid)
        q = sim.joint_q.clone()
        origins = torch.as_tensor(terrain.lane_origins, dtype=torch.float32, device=q.device)
        q[:, :3] = origins[torch.arange(n, device=q.device) % origins.shape[0]]
        q[:, 2] += s.nominal_base_height_m
        sim.reset_worlds(torch.ones(n, dtype=torch.bool, device=q.device), q, torch.zeros_like(sim.joint_qd))
        sim.tau_dec[:] = torch.as_tensor(static_stance_torque(s), dtype=torch.float32)
        return sim

    warp_sim, mj_sim, mj_shank_sim = build("warp", spec), build("mujoco", spec), build("mujoco", shank_spec)
    old, old_pts = _clearance_launcher(spec, warp_sim, grid, with_shanks=False)
    new, new_pts = _clearance_launcher(spec, warp_sim, grid, with_shanks=True)
    timed = {"warp step": warp_sim.step, "clearance old": old, "clearance new": new,
             "mujoco step": mj_sim.step, "mujoco shank step": mj_shank_sim.step}
    best = dict.fromkeys(timed, float("inf"))
    sync = lambda: wp.synchronize_device(args.device)  # noqa: E731
    for _ in range(args.repeats):
        for k, fn in timed.items():
            reps = args.steps * (4 if k.startswith("clearance") else 1)
            best[k] = min(best[k], 1e3 * time_loop(fn, sync, reps, 2) / reps)
    shanks = {"warp": _colliding(warp_sim, "_shank_collision"), "mujoco": _colliding(mj_sim, "_shank_collision"),
              "mujoco shank": _colliding(mj_shank_sim, "_shank_collision")}
    mine = [
        {"variant": "warp feet + clearance (trunk, thighs)", "sim_step_ms": best["warp step"],
         "clearance_ms": best["clearance old"], "clearance_points": old_pts, "colliding_shanks": shanks["warp"]},
        {"variant": "warp feet + clearance (trunk, thighs, shanks)", "sim_step_ms": best["warp step"],
         "clearance_ms": best["clearance new"], "clearance_points": new_pts, "colliding_shanks": shanks["warp"]},
        {"variant": "MuJoCo feet", "sim_step_ms": best["mujoco step"], "clearance_ms": 0.0, "clearance_points": 0,
         "colliding_shanks": shanks["mujoco"]},
        {"variant": "MuJoCo feet + shank contacts", "sim_step_ms": best["mujoco shank step"], "clearance_ms": 0.0,
         "clearance_points": 0, "colliding_shanks": shanks["mujoco shank"]},
    ]
    for r in mine:
        r["worlds"] = n
        r["total_ms"] = r["sim_step_ms"] + r["clearance_ms"]
    for r in mine:
        r["relative_to_default"] = r["total_ms"] / mine[1]["total_ms"]  # the default: warp feet, clearance with shanks
    rows.extend(mine)
    print_table(mine, COLUMNS, flush=True)


COLUMNS = [("variant", "variant", "s"), ("worlds", "worlds", "d"), ("sim_step_ms", "sim step [ms]", ".2f"),
           ("clearance_points", "points/world", "d"), ("clearance_ms", "clearance [ms]", ".3f"),
           ("total_ms", "total [ms]", ".2f"), ("relative_to_default", "vs default", ".2f"),
           ("colliding_shanks", "colliding shanks", "d")]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cpu")
    p.add_argument("--worlds", type=int, nargs="+", default=[64, 256])
    p.add_argument("--steps", type=int, default=10, help="timed policy steps per repeat")
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args()
    init_bench(args.device)
    rows: list[dict] = []
    for n in args.worlds:
        run(n, args, rows)
    print()
    print_table(rows, COLUMNS)
    write_json(RESULTS_DIR / f"leg_clearance_cost_{card_tag(args.device)}.json",
               {"device": device_name(args.device), "steps": args.steps, "repeats": args.repeats,
                "what": "one policy step (4 substeps) of the bare sim on the obstacle course, robots in the static "
                        "stance on the lanes; clearance rows add one clearance launch (best of repeats)",
                "rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
