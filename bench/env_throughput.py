"""Policy steps/s of the full APT env (random actions, obstacle course) beside the bare simulation.

    python -m bench.env_throughput --device cuda     # N = 1024, 4096, 8192 on the paper course
    python -m bench.env_throughput --device cpu      # N = 16 on the small course

Rows: 'env' = AptEnv.step (decoders, PD law, physics on the heightfield, sensors, rewards, resets,
observations); on a GPU also 'env, CUDA graphs' = the same env with ``EnvConfig.cuda_graphs`` on (the
torch parts of the step replayed as graphs); 'bare sim, plane' = QuadrupedSim.step on a ground plane (the foundation bench);
'bare sim, course' = QuadrupedSim.step on the same heightfield, so the terrain's own cost shows.
--env-contacts warp mujoco adds an env row with MuJoCo's collider. Each
bare-sim row also runs with MuJoCo-Warp's own ground contacts (SimConfig.ground_contacts "mujoco")
beside ours ("warp", kernels/foot_contacts.py, the default); 'of bare plane' divides by the faster plane.
--depth-camera adds an env row with the student's depth images (EnvConfig.depth_camera);
--solver-caps N ... adds env rows with MuJoCo-Warp's Newton iterations capped at N (SimConfig.solver_iterations).
'solver its' is MuJoCo-Warp's Newton iterations on the last substep, mean over worlds, and 'max over
worlds' the largest in any world, averaged over 8 untimed steps after the timed ones: in a CUDA graph
every substep runs the largest count (bench.common.solver_iterations), so flailing robots with random
actions cost more physics than standing ones even at the same contact count.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

from bench.common import (RESULTS_DIR, card_tag, device_name, device_sync, init_bench, print_table,
                          solver_iterations, time_loop, time_stance_sim, write_json)


class Rows(list):
    """The rows so far; ``add`` appends one, prints it and calls ``save`` (a run cut short by a time
    limit keeps what it measured)."""

    def __init__(self, save):
        super().__init__()
        self.save = save

    def add(self, row: dict) -> None:
        self.append(row)
        print(f"  {row['variant']}, {row['worlds']} worlds: {row['policy_steps_per_s']:,.0f} policy steps/s", flush=True)
        self.save(self)


def run_row(rows: Rows, n, device, preset, steps, warmup, env_contacts=("warp",), depth_camera=False, bare="all",
            solver_caps=()):
    """Add the rows of one world count to ``rows``; their 'of bare plane' is filled in at the end. ``bare``:
    which bare-simulation rows follow ('all'; 'plane': the plane with our contacts only; 'none');
    ``solver_caps``: extra env rows (plain and, on a GPU, graphed) with ``SimConfig.solver_iterations``
    capped at each count."""
    import torch

    from apt_warp.env import AptEnv, EnvConfig
    from apt_warp.tvae.frozen import FrozenDecoders
    from apt_warp.sim import QuadrupedSim
    from terrains.newton_terrain import add_terrain

    sync = device_sync(device)

    def timed_env(contacts, depth=False, solver_cap=None):
        """An env with that ground-contact path (and the student's depth camera, or the solver's iterations
        capped), its random actions, and a row of its plain step."""
        cfg = EnvConfig.preset(preset, num_envs=n, device=device)
        cfg.sim = dataclasses.replace(cfg.sim, ground_contacts=contacts)
        if solver_cap is not None:
            cfg.sim = dataclasses.replace(cfg.sim, solver_iterations=solver_cap)
        if depth:
            from kernels.sensor_layout import DepthCameraConfig

            cfg.depth_camera = DepthCameraConfig()
        t0 = time.perf_counter()
        # random decoders: the step costs the same whatever their weights
        env = AptEnv(cfg, decoders=FrozenDecoders.random_init(seed=0))
        build_s = time.perf_counter() - t0
        g = torch.Generator(device=env.device).manual_seed(0)
        actions = 0.3 * torch.randn(n, env.num_actions, device=env.device, generator=g)
        wall = time_loop(lambda: env.step(actions), sync, steps, warmup)
        return env, actions, {"worlds": n, "policy_steps_per_s": n * steps / wall,
                              "nonfinite_resets": int(env.b.nonfinite_count), "build_s": build_s,
                              "ground_contacts": contacts,
                              **solver_iterations(lambda: env.step(actions), env.sim.solver)}

    def graphed_row(env, actions, label):
        """The same worlds, continuing, with the step's torch parts graphed (CUDA only)."""
        from apt_warp.graphs import StepGraphs

        env.graphs = StepGraphs(True, env.device)
        before = int(env.b.nonfinite_count)
        try:
            wall = time_loop(lambda: env.step(actions), sync, steps, warmup)
            rows.add({"variant": f"{label}, CUDA graphs", "worlds": n, "policy_steps_per_s": n * steps / wall,
                      "nonfinite_resets": int(env.b.nonfinite_count) - before, "graphs": env.graphs.captured,
                      "capture_failure": env.graphs.failure})
        except Exception as exc:  # report and go on with the other rows
            print(f"CUDA-graph row failed: {type(exc).__name__}: {exc}")
            rows.add({"variant": f"{label}, CUDA graphs", "worlds": n, "policy_steps_per_s": 0.0,
                      "nonfinite_resets": -1, "error": f"{type(exc).__name__}: {exc}"[:500]})

    first = len(rows)
    for cap in solver_caps:  # built and freed before the main env
        label = f"env ({preset} course), solver <= {cap} its"
        capped, capped_actions, row = timed_env(env_contacts[0], solver_cap=cap)
        rows.add({"variant": label, "solver_iterations_cap": cap, **row})
        if capped.device.type == "cuda":
            graphed_row(capped, capped_actions, label)
        capped = None
    for contacts in env_contacts[1:]:  # extra env rows with another ground-contact path, built and freed first
        rows.add({"variant": f"env ({preset} course), {contacts} contacts", **timed_env(contacts)[2]})
    if depth_camera:  # the student's env: depth images rendered and stacked at every step
        rows.add({"variant": f"env ({preset} course), depth camera", **timed_env(env_contacts[0], True)[2]})
    env, actions, row = timed_env(env_contacts[0])
    rows.add({"variant": f"env ({preset} course)", **row})
    if env.device.type == "cuda":
        graphed_row(env, actions, f"env ({preset} course)")
    terrain, grid = env.terrain, env.grid
    sim_cfg = env.cfg.sim
    env = None  # free the worlds before the bare-sim rows
    course = lambda b: add_terrain(b, terrain)  # noqa: E731
    for label, fn, contacts in (("bare sim, plane", None, "warp"), ("bare sim, plane, MuJoCo contacts", None, "mujoco"),
                                ("bare sim, course", course, "warp"),
                                ("bare sim, course, MuJoCo contacts", course, "mujoco")):
        if (fn is not None and terrain is None) or bare == "none" or (bare == "plane" and label != "bare sim, plane"):
            continue
        sim = QuadrupedSim(dataclasses.replace(sim_cfg, ground_contacts=contacts), terrain_fn=fn,
                           ground_grid=grid if fn is not None else None)
        if terrain is not None and fn is not None:  # stand each robot on its lane
            q = sim.joint_q.clone()
            origins = torch.as_tensor(terrain.lane_origins, dtype=torch.float32, device=q.device)
            q[:, :3] = origins[torch.arange(n, device=q.device) % origins.shape[0]]
            q[:, 2] += sim.spec.nominal_base_height_m
            sim.reset_worlds(torch.ones(n, dtype=torch.bool, device=q.device), q, torch.zeros_like(sim.joint_qd))
        wall = time_stance_sim(sim, steps, warmup)
        nonfinite = int((~torch.isfinite(sim.joint_q).all(dim=1)).sum())
        rows.add({"variant": label, "worlds": n, "policy_steps_per_s": n * steps / wall,
                  "nonfinite_resets": nonfinite, **solver_iterations(sim.step, sim.solver)})
        sim = None
    # The reference is the faster of the two bare-plane rows (either contact path).
    mine = rows[first:]
    planes = [r["policy_steps_per_s"] for r in mine if r["variant"].startswith("bare sim, plane")]
    for r in mine:
        r["physics_steps_per_s"] = 4 * r["policy_steps_per_s"]
        if planes:
            r["fraction_of_bare_plane"] = r["policy_steps_per_s"] / max(planes)


COLUMNS = [("variant", "variant", "s"), ("worlds", "worlds", "d"), ("policy_steps_per_s", "policy steps/s", ",.0f"),
           ("physics_steps_per_s", "physics steps/s", ",.0f"), ("fraction_of_bare_plane", "of bare plane", ".2f"),
           ("nonfinite_resets", "NaN worlds", "d"), ("solver_iters_mean", "solver its", ".2f"),
           ("solver_iters_max", "max over worlds", ".1f")]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cpu")
    p.add_argument("--worlds", type=int, nargs="*", default=None)
    p.add_argument("--preset", default=None, help="env preset (default: paper on GPU, obstacles on CPU)")
    p.add_argument("--steps", type=int, default=None)
    p.add_argument("--warmup", type=int, default=20)
    p.add_argument("--out", default=None)
    p.add_argument("--env-contacts", nargs="+", default=["warp"], choices=["warp", "mujoco"],
                   help="ground contacts of the env rows (SimConfig.ground_contacts); the first also gets the "
                        "CUDA-graph row (default: warp)")
    p.add_argument("--depth-camera", action="store_true",
                   help="add a row of the env with the student's depth camera (EnvConfig.depth_camera)")
    p.add_argument("--bare", choices=("all", "plane", "none"), default="all",
                   help="bare-simulation rows: all four, the plane with our contacts only, or none (then no "
                        "'of bare plane'); the quick GPU stage trims them")
    p.add_argument("--solver-caps", type=int, nargs="+", default=[], metavar="N",
                   help="extra env rows with MuJoCo-Warp's Newton iterations capped at N (SimConfig.solver_iterations; "
                        "the default is 20, and inside a CUDA graph every world pays the slowest world's count)")
    args = p.parse_args()
    if any(c < 1 for c in args.solver_caps):
        p.error(f"--solver-caps must be >= 1, got {args.solver_caps}")
    gpu = init_bench(args.device)
    worlds = args.worlds or ([1024, 4096, 8192] if gpu else [16])
    preset = args.preset or ("paper" if gpu else "obstacles")
    steps = args.steps or (200 if gpu else 100)
    name = device_name(args.device)
    out = Path(args.out) if args.out else RESULTS_DIR / f"env_throughput_{card_tag(args.device)}.json"
    save = lambda rows: write_json(out, {"device": name, "preset": preset, "timed_policy_steps": steps,  # noqa: E731
                                         "rows": list(rows)})
    rows = Rows(save)
    for n in worlds:
        run_row(rows, n, args.device, preset, steps, args.warmup, tuple(args.env_contacts), args.depth_camera,
                args.bare, tuple(args.solver_caps))
        print_table([r for r in rows if r["worlds"] == n], COLUMNS)
        save(rows)
    print(f"device: {name}; {steps} timed policy steps per row, random actions")
    print_table(rows, COLUMNS)
    return 0


if __name__ == "__main__":
    sys.exit(main())
