"""The dataset pipeline: sample the grid, solve every batch, check feasibility, pack 100 Hz frames.

All trajectories of a chunk (one gait) are numpy arrays solved together; chunks run in a small
pool of worker processes (threads were slower: with 512-trajectory chunks the Python part holds
the GIL) and are reassembled in order, so the result does not depend on the number of workers.
"""

from __future__ import annotations

import time
import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from apt_warp.layouts import GAIT_ID, MOTION_STATE, TORQUE_DIM
from apt_warp.physics import GRAVITY_M_S2
from apt_warp.trajopt.config import DatasetConfig, GridConfig, ModelConfig, SolverConfig
from apt_warp.trajopt.gaits import get_schedule
from apt_warp.trajopt.legs import LegParams, swing_overshoot
from apt_warp.trajopt.motion import Motion, evaluate
from apt_warp.trajopt.solver import PeriodicityProblem, Solution, solve_newton
from apt_warp.trajopt.srb import BodyBatch, BodyParams, ForceShapes

REJECT_REASONS = ("stance_too_short", "not_converged", "not_periodic", "friction", "reach", "torque", "joint_speed")


@dataclass
class Robot:
    body: BodyParams
    leg: LegParams

    @classmethod
    def load(cls, gravity_mps2: float = GRAVITY_M_S2) -> "Robot":
        from robots import load_robot_spec

        spec = load_robot_spec()
        return cls(BodyParams.from_robot(spec, gravity_mps2), LegParams.from_robot(spec))

    def max_stroke_m(self, height_m: np.ndarray) -> np.ndarray:
        """Longest horizontal foot travel under the hip at a body height, knee at its extension limit."""
        l1, l2 = self.leg.thigh_m, self.leg.shank_m
        reach = np.sqrt(l1**2 + l2**2 + 2.0 * l1 * l2 * np.cos(self.leg.q_upper_rad[1]))
        drop = np.asarray(height_m) - self.leg.foot_radius_m
        return 2.0 * np.sqrt(np.maximum(reach**2 - drop**2, 0.0))


def sample_grid(grid: GridConfig, robot: Robot, gait: str, rng: np.random.Generator,
                profile_c: float) -> dict[str, np.ndarray]:
    """Uniform samples inside every speed bin: speed, height, stance, swing [N] (float64)."""
    nb, k = grid.num_bins, grid.samples_per_bin
    lo = grid.speed_min_mps + grid.speed_bin_mps * np.repeat(np.arange(nb), k)
    speed = lo + grid.speed_bin_mps * rng.random(nb * k)
    height = rng.uniform(*grid.height_range_m, nb * k)
    stance = rng.uniform(*grid.stance_range_s, nb * k)
    swing = rng.uniform(*grid.swing_range_s, nb * k)
    # Never zero: a grid point that cannot fit is still solved, then rejected as stance_too_short.
    stance = np.maximum(stance * stance_factor(speed, height, stance, swing, grid, robot, profile_c), 1e-3)
    return {"speed": speed, "height": height, "stance": stance, "swing": swing, "bin": np.repeat(np.arange(nb), k)}


def stance_factor(speed, height, stance, swing, grid: GridConfig, robot: Robot, profile_c: float) -> np.ndarray:
    """Factor <= 1 on the sampled stance so the foot's excursion from under the hip, half the stance
    stroke plus the swing overshoot after lift-off, stays within ``max_stance_stroke_frac`` of half
    the reachable stroke at that height (bisection on the monotone excursion)."""
    limit = 0.5 * grid.max_stance_stroke_frac * robot.max_stroke_m(height)
    speed = np.abs(speed)

    def excursion(st):
        return speed * (0.5 * st + swing_overshoot(st + swing, swing, profile_c))

    lo, hi = np.zeros_like(stance), np.ones_like(stance)
    fits = excursion(stance) <= limit
    for _ in range(30):  # factor to 1e-9
        mid = 0.5 * (lo + hi)
        ok = excursion(mid * stance) <= limit
        lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
    return np.where(fits, 1.0, lo)


def solve_batch(gait: str, speed, height, stance, swing, cfg: DatasetConfig, robot: Robot, shapes: ForceShapes):
    """Body model and Newton solution of N trajectories of one gait."""
    body = BodyBatch(speed, height, stance, swing, get_schedule(gait).touchdown_phase, robot.body, shapes)
    lam2 = np.full(body.period.shape, cfg.solver.lambda2_for(gait))
    problem = PeriodicityProblem(body, cfg.solver.lambda1, lam2, cfg.solver)
    return body, solve_newton(problem)


def frame_times(period: np.ndarray, dt: float, hist: int) -> tuple[np.ndarray, np.ndarray]:
    """Times [N, hist + Lmax]: the ``hist`` frames before t = 0 wrapped into the cycle, then k dt;
    and the number of frames L = ceil(T / dt) of each trajectory."""
    length = np.ceil(period / dt - 1e-9).astype(np.int64)
    k = np.arange(-hist, int(length.max()))[None, :]
    t = k * dt + np.where(k < 0, period[:, None], 0.0)
    return np.minimum(t, np.nextafter(period, 0.0)[:, None]), length


def check(body: BodyBatch, sol: Solution, mo: Motion, valid: np.ndarray, model: ModelConfig,
          solver: SolverConfig, leg: LegParams) -> np.ndarray:
    """First failing rule per trajectory as an index into REJECT_REASONS, or -1 if feasible."""
    u_c = body.shapes.u_c
    slip = np.abs(body.speed) * body.stance * max(u_c, 1.0 - u_c) / body.height  # max |Fx / Fz| in a stance
    lo, hi = leg.q_lower_rad + model.knee_margin_rad, leg.q_upper_rad - model.knee_margin_rad
    v = valid[:, :, None, None]
    q_bad = (~np.isfinite(mo.q) | (mo.q < lo) | (mo.q > hi)) & v
    tau_bad = (np.abs(mo.tau) > leg.torque_limit_Nm) & v
    qd_bad = (np.abs(mo.qd) > leg.speed_limit_rad_s) & v
    fails = [
        body.stance < model.min_stance_s,
        ~sol.converged,
        ~(sol.residual <= solver.residual_tol),
        slip > model.friction_coef,
        q_bad.any((1, 2, 3)),
        tau_bad.any((1, 2, 3)),
        qd_bad.any((1, 2, 3)),
    ]
    reason = np.full(body.speed.shape, -1)
    for i in range(len(fails) - 1, -1, -1):
        reason = np.where(fails[i], i, reason)
    return reason


def pack_states(body: BodyBatch, mo: Motion, hist: int, foot_radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """MOTION_STATE rows [N, Lmax, 69] and torques [N, Lmax, 12] (float32) of every frame."""
    n, k_all = mo.t.shape
    k = k_all - hist
    cur = slice(hist, None)
    th = mo.base_pos[:, cur, 2]
    c, s = np.cos(th), np.sin(th)
    out = np.zeros((n, k, MOTION_STATE.dim), dtype=np.float32)
    xd, zd = mo.base_vel[:, cur, 0], mo.base_vel[:, cur, 1]
    out[..., MOTION_STATE["base_lin_vel_b"]] = np.stack([c * xd - s * zd, np.zeros_like(xd), s * xd + c * zd], -1)
    out[..., MOTION_STATE["base_ang_vel_b"].start + 1] = mo.base_vel[:, cur, 2]
    out[..., MOTION_STATE["base_height"]] = mo.base_pos[:, cur, 1:2]
    out[..., MOTION_STATE["foot_height"]] = mo.foot_pos[:, cur, :, 1] - foot_radius_m
    out[..., MOTION_STATE["foot_contact"]] = mo.contact[:, cur]
    out[..., MOTION_STATE["command_vel"].start] = body.speed[:, None]
    out[..., MOTION_STATE["projected_gravity"]] = np.stack([s, np.zeros_like(s), -c], -1)

    def joints(a):  # [N, K, 4, 2] (HFE, KFE) -> [N, K, 12] with HAA = 0
        full = np.zeros(a.shape[:2] + (4, 3))
        full[..., 1:] = a
        return full.reshape(a.shape[:2] + (12,))

    out[..., MOTION_STATE["joint_pos"]] = joints(mo.q[:, cur])
    out[..., MOTION_STATE["joint_vel"]] = joints(mo.qd[:, cur])
    out[..., MOTION_STATE["joint_pos_hist2"]] = joints(mo.q[:, : k_all - hist])
    out[..., MOTION_STATE["joint_vel_hist2"]] = joints(mo.qd[:, : k_all - hist])
    torques = joints(mo.tau[:, cur]).astype(np.float32)
    assert torques.shape[-1] == TORQUE_DIM
    return out, torques


@dataclass
class ChunkResult:
    gait: str
    params: dict[str, np.ndarray]  # kept trajectories: speed, height, stance, swing, residual, bin
    states: np.ndarray  # [rows, 69]
    torques: np.ndarray  # [rows, 12]
    length: np.ndarray
    reasons: np.ndarray  # [N] of every trajectory of the chunk
    bins: np.ndarray  # [N]
    solve_s: float  # wall time of the body model + Newton
    total_s: float
    iterations: np.ndarray = field(default_factory=lambda: np.zeros(0))


def run_chunk(gait: str, sample: dict[str, np.ndarray], cfg: DatasetConfig, robot: Robot, shapes: ForceShapes) -> ChunkResult:
    t0 = time.perf_counter()
    body, sol = solve_batch(gait, sample["speed"], sample["height"], sample["stance"], sample["swing"], cfg, robot, shapes)
    t1 = time.perf_counter()
    m = cfg.model
    t, length = frame_times(body.period, m.dt_s, m.hist_steps)
    mo = evaluate(body, sol.u, t, robot.leg, m.swing_height_m, m.swing_profile_c, m.swing_lift_power)
    valid = np.arange(t.shape[1])[None, :] < (length + m.hist_steps)[:, None]
    reasons = check(body, sol, mo, valid, m, cfg.solver, robot.leg)
    keep = reasons < 0
    states, torques = pack_states(body, mo, m.hist_steps, robot.leg.foot_radius_m)
    rows = (np.arange(states.shape[1])[None, :] < length[:, None]) & keep[:, None]
    params = {k: sample[k][keep] for k in ("speed", "height", "stance", "swing", "bin")}
    params["residual"] = sol.residual[keep]
    return ChunkResult(gait, params, states[rows], torques[rows], length[keep], reasons, sample["bin"],
                       t1 - t0, time.perf_counter() - t0, sol.iterations)


def _run_job(job) -> ChunkResult:
    return run_chunk(*job)


def build_dataset(cfg: DatasetConfig, workers: int = 2, progress: bool = True):
    """Solve the whole grid; returns (arrays for save_motion_dataset, summary dict)."""
    from tqdm import tqdm

    t_start = time.perf_counter()
    robot = Robot.load(cfg.model.gravity_mps2)
    shapes = ForceShapes(cfg.model.grf_bezier)
    rng = np.random.default_rng(cfg.grid.seed)
    jobs = []
    for gait in cfg.grid.gaits:
        get_schedule(gait)
        sample = sample_grid(cfg.grid, robot, gait, rng, cfg.model.swing_profile_c)
        # Chunks of similar cycle length pad less (frames are evaluated up to the chunk's longest).
        order = np.argsort(sample["stance"] + sample["swing"], kind="stable")
        sample = {k: v[order] for k, v in sample.items()}
        n = sample["speed"].shape[0]
        for a in range(0, n, cfg.chunk_size):
            jobs.append((gait, {k: v[a:a + cfg.chunk_size] for k, v in sample.items()}, cfg, robot, shapes))
    total = sum(j[1]["speed"].shape[0] for j in jobs)
    results: list[ChunkResult] = []
    bar = tqdm(total=total, unit="traj", desc="trajopt", disable=not progress)
    if workers <= 1:
        results_iter = map(_run_job, jobs)
        pool = None
    else:
        # fork (as torch's DataLoader does): the children only run numpy, never torch or warp, and
        # spawn would need every calling script to guard its main module.
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("fork"))
        results_iter = pool.map(_run_job, jobs, chunksize=4)
    try:
        for res in results_iter:
            results.append(res)
            bar.update(res.reasons.shape[0])
    finally:
        if pool is not None:
            pool.shutdown()
    bar.close()
    arrays = _assemble(results)
    summary = _summary(results, arrays, cfg, time.perf_counter() - t_start, total)
    return arrays, summary


def _assemble(results: list[ChunkResult]) -> dict[str, np.ndarray]:
    length = np.concatenate([r.length for r in results]).astype(np.int64)
    start = np.concatenate([[0], np.cumsum(length)[:-1]]).astype(np.int64)
    cat = lambda key: np.concatenate([r.params[key] for r in results])  # noqa: E731
    return {
        "states": np.concatenate([r.states for r in results]),
        "torques": np.concatenate([r.torques for r in results]),
        "start": start,
        "length": length,
        "gait": np.concatenate([np.full(r.length.shape, GAIT_ID[r.gait], dtype=np.int8) for r in results]),
        "speed": cat("speed").astype(np.float32),
        "height": cat("height").astype(np.float32),
        "stance": cat("stance").astype(np.float32),
        "swing": cat("swing").astype(np.float32),
        "residual": cat("residual").astype(np.float32),
        "bin": cat("bin"),
    }


def _summary(results, arrays, cfg: DatasetConfig, wall_s: float, total: int) -> dict:
    reasons = np.concatenate([r.reasons for r in results])
    bins = np.concatenate([r.bins for r in results])
    gaits = np.concatenate([np.full(r.reasons.shape, r.gait, dtype=object) for r in results])
    dt = cfg.model.dt_s
    kept = int((reasons < 0).sum())
    steps = int(arrays["length"].sum())
    per_gait_bin = {
        g: [int(((gaits == g) & (bins == b) & (reasons < 0)).sum()) for b in range(cfg.grid.num_bins)]
        for g in cfg.grid.gaits
    }
    period = arrays["stance"].astype(np.float64) + arrays["swing"]
    iters = np.concatenate([r.iterations for r in results])
    return {
        "trajectories_attempted": total,
        "trajectories_kept": kept,
        "trajectories_rejected": total - kept,
        "rejected_by_reason": {name: int((reasons == i).sum()) for i, name in enumerate(REJECT_REASONS)},
        "kept_per_gait_and_speed_bin": per_gait_bin,
        "steps": steps,
        "hours": steps * dt / 3600.0,
        "mean_cycle_s": float(period.mean()) if kept else 0.0,
        "mean_duration_s": steps * dt / max(kept, 1),
        "mean_solve_us": 1e6 * sum(r.solve_s for r in results) / max(total, 1),
        "mean_total_us_per_traj": 1e6 * sum(r.total_s for r in results) / max(total, 1),
        "mean_newton_iterations": float(iters.mean()) if iters.size else 0.0,
        "max_newton_iterations": int(iters.max()) if iters.size else 0,
        "max_residual": float(arrays["residual"].max()) if kept else 0.0,
        "wall_s": wall_s,
    }
