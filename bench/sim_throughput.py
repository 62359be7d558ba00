"""Physics and policy steps/s of the bare HOUND on flat ground, beside raw MuJoCo-Warp (the ceiling).

    python -m bench.sim_throughput --device cuda            # N = 1024, 4096, 8192
    python -m bench.sim_throughput --device cpu             # N = 16, 64

'ours' is QuadrupedSim.step(): PD kernel every substep, SolverMuJoCo, contact sensing and the
base-state kernel, graph-captured. 'raw' is mujoco_warp.step on the same MJCF plus a plane with the
same solver options and the same PD law as MuJoCo position actuators (kp 80, kv 2) plus the same
constant feed-forward, four steps per graph. Both keep the robot standing, so contact counts match.
Every row also counts worlds that went non-finite or fell (base below 0.25 m).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from bench.common import RESULTS_DIR, card_tag, device_name, print_table, time_loop, write_json


def bench_ours(n: int, device: str, steps: int, warmup: int, contact_sensing: bool) -> dict:
    import torch
    import warp as wp

    from apt_warp.sim import QuadrupedSim, SimConfig
    from apt_warp.sim.stance import static_stance_torque

    # all nine collision geoms, as in the raw MuJoCo-Warp model it is compared with
    sim = QuadrupedSim(SimConfig(num_worlds=n, device=device, contact_sensing=contact_sensing,
                                 body_ground_contacts=True, ground_contacts="mujoco"))
    sim.tau_dec[:] = torch.as_tensor(static_stance_torque(sim.spec), dtype=torch.float32)
    wall = time_loop(sim.step, lambda: wp.synchronize_device(sim.device), steps, warmup)
    h = sim.base_pos_w[:, 2]
    finite = torch.isfinite(sim.joint_q).all(dim=1)
    return {
        "variant": "ours" + ("" if contact_sensing else " (no contact sensing)"),
        "worlds": n,
        "physics_steps_per_s": n * steps * sim.cfg.decimation / wall,
        "policy_steps_per_s": n * steps / wall,
        "non_finite_worlds": int((~finite).sum()),
        "fallen_worlds": int((finite & (h < 0.25)).sum()),
        "base_height_mean_m": float(h[finite].mean()) if finite.any() else float("nan"),
    }


def bench_raw(n: int, device: str, steps: int, warmup: int) -> dict:
    import mujoco
    import mujoco_warp as mjw
    import warp as wp

    from apt_warp.sim import SimConfig
    from apt_warp.sim.stance import static_stance_torque
    from robots import load_robot_spec

    cfg = SimConfig()
    spec = load_robot_spec()
    ms = mujoco.MjSpec.from_file(str(spec.mjcf_path))
    g = ms.worldbody.add_geom()
    g.type, g.size, g.contype, g.conaffinity = mujoco.mjtGeom.mjGEOM_PLANE, [0, 0, 1], 1, 1
    for name in (j.name for j in ms.joints if j.name != "root"):
        a = ms.add_actuator()
        a.target, a.trntype = name, mujoco.mjtTrn.mjTRN_JOINT
        a.set_to_position(kp=cfg.kp_Nm_per_rad, kv=cfg.kd_Nms_per_rad)
    mjm = ms.compile()
    mjm.opt.timestep = cfg.physics_dt_s
    mjm.opt.iterations, mjm.opt.ls_iterations = cfg.solver_iterations, cfg.ls_iterations
    mjm.opt.solver, mjm.opt.integrator = mujoco.mjtSolver.mjSOL_NEWTON, mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    mjm.opt.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    mjd = mujoco.MjData(mjm)
    mujoco.mj_resetDataKeyframe(mjm, mjd, mjm.key("stand").id)
    mjd.ctrl[:] = spec.q_default_rad
    mjd.qfrc_applied[6:] = static_stance_torque(spec)
    mujoco.mj_forward(mjm, mjd)
    with wp.ScopedDevice(device):
        m = mjw.put_model(mjm)
        d = mjw.put_data(mjm, mjd, nworld=n, nconmax=cfg.nconmax, njmax=cfg.njmax)

        def four():
            for _ in range(cfg.decimation):
                mjw.step(m, d)

        four()
        with wp.ScopedCapture() as cap:
            four()
        wall = time_loop(lambda: wp.capture_launch(cap.graph), wp.synchronize, steps, warmup)
        qpos = d.qpos.numpy()
    finite = np.isfinite(qpos).all(axis=1)
    h = qpos[:, 2]
    return {
        "variant": "raw mujoco_warp",
        "worlds": n,
        "physics_steps_per_s": n * steps * cfg.decimation / wall,
        "policy_steps_per_s": n * steps / wall,
        "non_finite_worlds": int((~finite).sum()),
        "fallen_worlds": int((finite & (h < 0.25)).sum()),
        "base_height_mean_m": float(h[finite].mean()) if finite.any() else float("nan"),
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cpu")
    p.add_argument("--worlds", type=int, nargs="*", default=None)
    p.add_argument("--steps", type=int, default=None, help="timed policy steps per row")
    p.add_argument("--warmup", type=int, default=10)
    p.add_argument("--sensing-variants", action="store_true", help="also time ours without contact sensing")
    p.add_argument("--out", default=None, help="JSON path (default bench/results/sim_throughput_<card>.json)")
    args = p.parse_args()

    from apt_warp.warp_init import init_warp

    init_warp()
    gpu = args.device.startswith("cuda")
    worlds = args.worlds or ([1024, 4096, 8192] if gpu else [16, 64])
    steps = args.steps or (300 if gpu else 100)
    rows = []
    name = device_name(args.device)
    out = Path(args.out) if args.out else RESULTS_DIR / f"sim_throughput_{card_tag(args.device)}.json"
    for n in worlds:
        ours = []
        for sensing in ((True, False) if args.sensing_variants else (True,)):
            ours.append(bench_ours(n, args.device, steps, args.warmup, sensing))
            print_table(ours[-1:], COLUMNS, flush=True)
        raw = bench_raw(n, args.device, steps, args.warmup)  # after ours: a cut-short run still has ours
        for r in ours:
            r["fraction_of_raw"] = r["physics_steps_per_s"] / raw["physics_steps_per_s"]
        rows += [raw, *ours]
        print_table([raw, *ours], COLUMNS)
        print()
        # written after every world count: a run cut short by a time limit keeps its rows
        write_json(out, {"device": name, "timed_policy_steps": steps, "rows": rows})
    print(f"device: {name}; decimation 4, physics dt 2.5 ms; {steps} timed policy steps per row")
    print_table(rows, COLUMNS)
    return 0


COLUMNS = [
    ("variant", "variant", "s"),
    ("worlds", "worlds", "d"),
    ("physics_steps_per_s", "physics steps/s", ",.0f"),
    ("policy_steps_per_s", "policy steps/s", ",.0f"),
    ("fraction_of_raw", "of raw", ".2f"),
    ("non_finite_worlds", "NaN worlds", "d"),
    ("fallen_worlds", "fallen", "d"),
    ("base_height_mean_m", "height [m]", ".3f"),
]

if __name__ == "__main__":
    sys.exit(main())
