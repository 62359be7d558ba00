"""``train.py --task eval``: the teacher's deterministic policy on flat ground or obstacle lanes, measured as the paper does.

For every commanded speed (``--speeds``, default vx = 1, 2, 3 m/s, vy = 0, heading 0) and every
decoder-torque scale (``--tau-dec-scales``, default 0, 0.5, 1: the Fig. S9 ablation) and every gait
mode (``--gaits``, default auto: the policy's choice; trot / bound force that decoder, random switches
at random on the 2 Hz grid: the paper's Auto vs fixed gait comparison), one run of
``--num-envs`` agents for ``--duration`` seconds at friction 0.85: success rate, distance tracking,
mechanical COT, bound fraction (docs/eval.md). Reads ``--checkpoint`` (a ``model_<it>.pt`` of
``--task teacher`` or its run directory; default the newest in ``artifacts/teacher``) and the same
decoders the teacher used (``--decoders`` / ``--stub-decoders``, as for the teacher). Writes
``eval.json``, ``eval.csv`` (one row per run, no per-agent arrays) and ``eval.png`` under ``--out``
(default ``artifacts/eval``).

``--terrain TYPE ... --levels L ...`` runs every case on lanes of each (type, paper level 1..10) instead
of the flat plane (:func:`apt_warp.eval.rollout.eval_terrain`).

``--student PATH`` (a ``--task student`` ``student.pt``) puts the student in the loop: the env renders
the head depth camera, and the teacher's actor acts on the student's latent instead of the height-map
encoder's; the teacher is ``--checkpoint`` or else the one the student recorded; default ``--out``
``artifacts/eval/student``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
from pathlib import Path

from apt_warp.tasks.registry import register_task

DEFAULT_OUT = Path("artifacts/eval")
PRESETS = {  # num_envs, duration [s]
    "default": (4, 5.0),  # a CPU smoke run
    "paper": (300, 10.0),  # paper: 300 agents per seed (Fig. S9), 10 s episodes (Fig. 3C)
}


def add_policy_arguments(parser: argparse.ArgumentParser,
                         checkpoint_default: str = "the newest model_<it>.pt in artifacts/teacher") -> None:
    """--checkpoint, --decoders, --stub-decoders: the teacher to evaluate and its decoders;
    ``checkpoint_default`` says in the help what a missing --checkpoint means to the task."""
    parser.add_argument("--checkpoint", default=None,
                        help=f"teacher policy file or checkpoint model_<it>.pt, or its run directory (default: "
                             f"{checkpoint_default})")
    parser.add_argument("--decoders", default=None,
                        help="TVAE artefact with the frozen decoders the teacher was trained with "
                             "(default: the one the checkpoint records)")
    parser.add_argument("--stub-decoders", action="store_true",
                        help="random frozen decoders of --seed (for a teacher trained with --stub-decoders)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_policy_arguments(parser)
    parser.add_argument("--duration", type=float, default=None, help="seconds per run (default 5; paper preset 10)")
    parser.add_argument("--speeds", type=float, nargs="+", default=[1.0, 2.0, 3.0],
                        help="commanded forward speeds vx [m/s] (default 1 2 3)")
    parser.add_argument("--tau-dec-scales", type=float, nargs="+", default=[0.0, 0.5, 1.0],
                        help="decoder torque scales before the PD law (default 0 0.5 1)")
    parser.add_argument("--gaits", nargs="+", default=["auto"], metavar="MODE",
                        help="gait modes: auto (the policy's choice), trot, bound (forced), random (a coin per "
                             "agent at every 2 Hz switch instant) (default auto)")
    parser.add_argument("--terrain", nargs="+", default=None, metavar="TYPE",
                        help="evaluate on lanes of these terrain types (terrains.config.TERRAIN_TYPES: stairs, "
                             "hurdle, high_step, gap, ...) instead of the flat plane")
    parser.add_argument("--levels", type=int, nargs="+", default=[3], metavar="L",
                        help="with --terrain: the paper's curriculum levels 1..10 to run (default 3)")
    parser.add_argument("--student", default=None,
                        help="a --task student student.pt: evaluate with the student's latent (depth + LiDAR) in "
                             "place of the height samples (teacher: --checkpoint, else the one it was distilled from)")
    parser.add_argument("--no-motor-envelope", action="store_true",
                        help="peak motor torque at any joint speed (SimConfig.motor_speed_envelope off; default: "
                             "the checkpoint's recorded setting, on for checkpoints without one: the torque-speed "
                             "envelope of docs/robot.md)")
    parser.add_argument("--no-progress", action="store_true", help="no tqdm bar: one line per finished run instead")


def default_checkpoint() -> Path:
    from apt_warp.tasks.teacher import DEFAULT_OUT as TEACHER_OUT

    return TEACHER_OUT


def _plain(x):
    """JSON-ready: nan -> None, numpy -> python."""
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if hasattr(x, "tolist"):
        return _plain(x.tolist())
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _write_csv(runs: list[dict], path: Path) -> None:
    """One row per run: every scalar of the run (command, case, numbers), in the JSON's key order; a
    dict of scalars (``fall_reasons``) as one column per entry, ``name.entry``."""
    import csv

    def flat(run: dict) -> dict:
        row = {}
        for k, v in run.items():
            if isinstance(v, dict) and not any(isinstance(x, (dict, list)) for x in v.values()):
                row.update({f"{k}.{sub}": x for sub, x in v.items()})
            elif not isinstance(v, (dict, list)):
                row[k] = v
        return row

    rows = [flat(r) for r in runs]
    cols = list(dict.fromkeys(k for r in rows for k in r))  # a run's limit_joints names only its own joints
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        w.writerows({k: ("" if r.get(k) is None else r.get(k)) for k in cols} for r in rows)


def _fmt(x, spec: str = ".3f") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        width = "".join(c for c in spec.split(".")[0] if c.isdigit())
        return "n/a".rjust(int(width or 0))
    return format(x, spec)


@register_task(
    "eval",
    "teacher on flat ground: success, distance tracking, mechanical COT, bound fraction vs speed, tau_dec "
    "scale and gait mode -> artifacts/eval/eval.{json,png}",
    add_arguments=add_arguments,
    presets=tuple(PRESETS),
    order=40,
    settable=("env",),
)
def run(args: argparse.Namespace) -> int:
    from apt_warp.usage import UsageError
    from apt_warp.rl.checkpoint import CheckpointError

    env_default, duration_default = PRESETS[args.preset]
    num_envs = args.num_envs or env_default
    duration = getattr(args, "duration", None) or duration_default
    speeds = list(getattr(args, "speeds", None) or [1.0, 2.0, 3.0])
    scales = list(getattr(args, "tau_dec_scales", None) or [0.0, 0.5, 1.0])
    if not duration > 0:
        raise UsageError(f"--duration must be positive, got {duration}")
    if any(not v > 0 for v in speeds):
        raise UsageError(f"--speeds must be positive (a zero command has no distance to track), got {speeds}")
    if any(not s >= 0 for s in scales):
        raise UsageError(f"--tau-dec-scales must be >= 0, got {scales}")
    from apt_warp.eval.rollout import GAIT_MODES

    gaits = list(getattr(args, "gaits", None) or ["auto"])
    if any(g not in GAIT_MODES for g in gaits) or len(set(gaits)) != len(gaits):
        raise UsageError(f"--gaits takes distinct modes from {', '.join(GAIT_MODES)}, got {gaits}")

    terrains = list(getattr(args, "terrain", None) or [])
    levels = list(getattr(args, "levels", None) or [3])
    if len(set(terrains)) != len(terrains) or len(set(levels)) != len(levels):
        raise UsageError(f"--terrain and --levels take distinct values, got {terrains} and {levels}")
    lanes = [(t, lv) for t in terrains for lv in levels] or [(None, None)]
    from apt_warp.eval.rollout import EvalCase

    for t, lv in lanes:  # the case checks type and level
        try:
            EvalCase(vx_m_s=1.0, tau_dec_scale=1.0, terrain=t, level=lv)
        except ValueError as e:
            raise UsageError(f"--terrain / --levels: {e}") from None

    given = getattr(args, "checkpoint", None)
    student, student_info = None, None
    if getattr(args, "student", None):
        from apt_warp.export.policy_io import student_and_teacher

        try:
            student, student_info, given = student_and_teacher(args.student, given)
        except CheckpointError as e:
            raise UsageError(f"--student: {e}") from None
    ckpt = resolve_teacher_checkpoint(given)

    device = args.device
    with eval_threads(device):
        return _evaluate(args, ckpt, device, num_envs, duration, speeds, scales, gaits, lanes, student, student_info)


@contextlib.contextmanager
def eval_threads(device: str):
    """One torch intra-op thread on the CPU while evaluating: the env's tensors are tiny ([N, 12]), so
    several threads only contend (on a loaded 2-core machine 200 steps of 4 envs took 14 s with 2
    threads, 1.2 s with 1)."""
    import torch

    threads = torch.get_num_threads()
    if device == "cpu":
        torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def resolve_teacher_checkpoint(given: str | Path | None) -> Path:
    """``--checkpoint`` (a file or run directory; ``None``: the newest in artifacts/teacher) as a file;
    a missing one is a UsageError that says how to get one."""
    from apt_warp.usage import UsageError
    from apt_warp.rl.checkpoint import CheckpointError, resolve_checkpoint_path

    try:
        return resolve_checkpoint_path(given if given else default_checkpoint())
    except CheckpointError as e:
        hint = "" if given else (f" (no --checkpoint given: looked for the newest model_<it>.pt in "
                                 f"{default_checkpoint()})")
        raise UsageError(f"{e}{hint}. Train a teacher with `python train.py --task teacher` or pass "
                         f"--checkpoint PATH") from None


def case_env(case, decoders, ckpt: Path, *, num_envs: int, duration_s: float, device: str, seed: int,
             loaded: tuple | None = None, student=None, camera: dict | None = None,
             motor_speed_envelope: bool | None = None, tag: str = "eval",
             env_changes: dict | None = None) -> tuple:
    """The env of one run of ``case`` (an :class:`~apt_warp.eval.rollout.EvalCase`, or the runs of a
    :class:`~apt_warp.eval.rollout.CaseBatch`) and the policy in it.
    The policy is loaded from ``ckpt`` on the first call; pass the returned ``loaded`` (policy,
    checkpoint info, env meta) back to reuse it. The env is the one the checkpoint recorded
    (:func:`~apt_warp.eval.rollout.make_eval_env` says which settings the evaluation sets itself);
    ``motor_speed_envelope`` (not None: ``--no-motor-envelope``) replaces its recorded value, with a
    warning where they differ; ``env_changes`` ({dotted EnvConfig field: value}: ``--set env.*``) come
    last; ``tag`` prefixes what is printed. Returns (env, ``loaded``); an unloadable checkpoint or a bad
    change is a UsageError."""
    from apt_warp.usage import UsageError
    from apt_warp.config_set import SetError
    from apt_warp.eval.rollout import load_policy, make_eval_env
    from apt_warp.rl.checkpoint import CheckpointError
    from apt_warp.tasks.env_record import checkpoint_env_config
    from apt_warp.tasks.teacher import checkpoint_teacher_cfg

    if loaded is None:
        trained = checkpoint_env_config(checkpoint_teacher_cfg(ckpt), ckpt, tag)
        if trained is not None and motor_speed_envelope is not None \
                and motor_speed_envelope != trained.sim.motor_speed_envelope:
            print(f"[{tag}] warning: {ckpt} was trained with sim.motor_speed_envelope={trained.sim.motor_speed_envelope}; "
                  f"this evaluation replaces it with {motor_speed_envelope} (--no-motor-envelope)")
    else:
        trained = loaded[1].get("env_cfg")
    try:
        env = make_eval_env(case, decoders, num_envs=num_envs, duration_s=duration_s, device=device, seed=seed,
                            motor_speed_envelope=motor_speed_envelope, trained=trained, env_changes=env_changes,
                            **(camera or {}))
    except SetError as e:
        raise UsageError(str(e)) from None
    if loaded is None:
        try:
            policy, info = load_policy(ckpt, env, device, student=student)
        except CheckpointError as e:
            raise UsageError(str(e)) from None
        mass = float(env.spec.total_mass_kg + env.b.added_mass.mean().item())
        meta = {"policy_dt_s": env.cfg.policy_dt_s, "friction": round(float(env.b.friction.mean().item()), 6),
                "mass_kg": mass, "motor_speed_envelope": bool(env.cfg.sim.motor_speed_envelope),
                "env_cfg_from": "checkpoint" if trained is not None else "today's defaults (older checkpoint)"}
        loaded = (policy, {**info, "env_cfg": trained, "first_env_cfg": env.cfg}, meta)
    return env, loaded


def run_case(case, decoders, ckpt: Path, *, num_envs: int, duration_s: float, device: str, seed: int,
             loaded: tuple | None = None, student=None, camera: dict | None = None,
             motor_speed_envelope: bool | None = None, env_changes: dict | None = None) -> tuple[dict, tuple]:
    """One run of ``case`` (an :class:`~apt_warp.eval.rollout.EvalCase`): a fresh env
    (:func:`case_env`, which says what ``loaded``, ``student``, ``camera``, ``motor_speed_envelope`` and
    ``env_changes`` do), the rollout, its numbers. Returns (the run's dict with its per-agent ``agents``
    arrays, ``loaded``); an unloadable checkpoint is a UsageError."""
    from apt_warp.eval.rollout import CaseBatch

    runs, loaded = run_batch(CaseBatch((case,), num_envs), decoders, ckpt, duration_s=duration_s, device=device,
                             seed=seed, loaded=loaded, student=student, camera=camera,
                             motor_speed_envelope=motor_speed_envelope, env_changes=env_changes)
    return runs[0], loaded


def run_batch(batch, decoders, ckpt: Path, *, duration_s: float, device: str, seed: int,
              loaded: tuple | None = None, student=None, camera: dict | None = None,
              motor_speed_envelope: bool | None = None, env_changes: dict | None = None) -> tuple[list[dict], tuple]:
    """The runs of a :class:`~apt_warp.eval.rollout.CaseBatch` in one env of ``batch.num_envs`` agents (as
    :func:`run_case`): one run dict per case, in the batch's order, each from its own agents."""
    from apt_warp.eval.metrics import clearance_parts, fall_reasons, limit_joints, pooled_ratio, summarize_run
    from apt_warp.eval.rollout import rollout

    env, loaded = case_env(batch, decoders, ckpt, num_envs=batch.num_envs, duration_s=duration_s, device=device,
                           seed=seed, loaded=loaded, student=student, camera=camera,
                           motor_speed_envelope=motor_speed_envelope, env_changes=env_changes)
    policy, _, meta = loaded
    num_steps = int(round(duration_s / env.cfg.policy_dt_s))
    every = rollout(env, policy, batch, num_steps, seed=seed)
    env_case = every.pop("env_case")
    runs = []
    for k, case in enumerate(batch.cases):
        agents = {key: v[env_case == k] for key, v in every.items()}
        numbers = summarize_run(**{key: agents[key] for key in ("survived", "time_survived_s", "distance_m",
                                                               "energy_J", "bound_steps", "alive_steps")},
                                speed_cmd_m_s=case.speed_m_s, mass_kg=meta["mass_kg"])
        numbers["tau_dec_abs_mean_Nm"] = float(agents["tau_dec_abs_Nm"].mean())
        numbers["fall_reasons"] = fall_reasons(agents["survived"], agents["end_reason"])
        numbers["limit_joints"] = limit_joints(agents["survived"], agents["end_joint"])
        numbers["clearance_parts"] = clearance_parts(agents["survived"], agents["end_part"])
        # bound_fraction over the policy's bound probability instead of its choice
        numbers["bound_probability"] = pooled_ratio(agents["bound_prob_steps"], agents["alive_steps"])
        numbers["gait_changes_per_switch"] = pooled_ratio(agents["gait_changes"], agents["gait_switches"])
        numbers["bound_probability_at_switch"] = pooled_ratio(agents["bound_prob_read"], agents["gait_reads"])
        runs.append({"speed_m_s": case.speed_m_s, "vx_m_s": case.vx_m_s, "vy_m_s": case.vy_m_s,
                     "heading_rad": case.heading_rad, "tau_dec_scale": case.tau_dec_scale, "gait": case.gait,
                     "terrain": case.terrain_label, "terrain_type": case.terrain, "level": case.level,
                     "num_steps": num_steps, **numbers, "agents": agents})
    return runs, loaded


def _evaluate(args, ckpt: Path, device: str, num_envs: int, duration: float, speeds: list, scales: list,
              gaits: list, lanes: list, student=None, student_info: dict | None = None) -> int:
    """The runs of every (lane, gait, scale, speed); ``lanes``: (terrain type, level) pairs, or
    [(None, None)] for the flat plane; ``student``: the student in the loop, with its ``student_info``."""
    import torch
    from apt_warp.eval.progress import RunProgress

    from apt_warp.eval.metrics import G_M_S2
    from apt_warp.eval.plots import plot_eval
    from apt_warp.eval.rollout import EvalCase
    from apt_warp.tasks.teacher import match_checkpoint_file_decoders
    from apt_warp.tvae.source import load_decoders

    torch.manual_seed(args.seed)
    match_checkpoint_file_decoders(args, ckpt)
    decoders = load_decoders(args, device)
    out = Path(args.out) if getattr(args, "out", None) else (DEFAULT_OUT / "student" if student else DEFAULT_OUT)
    out.mkdir(parents=True, exist_ok=True)
    camera = {}
    if student is not None and student.cfg.use_depth:
        from kernels.sensor_layout import DepthCameraConfig

        camera = {"depth_camera": DepthCameraConfig(), "depth_frames": student.cfg.depth_frames}
    cases = [EvalCase(vx_m_s=v, tau_dec_scale=s, gait=g, terrain=t, level=lv)
             for t, lv in lanes for g in gaits for s in scales for v in speeds]
    envelope = False if getattr(args, "no_motor_envelope", False) else None  # None: the checkpoint's
    from apt_warp.usage import set_changes

    env_changes = set_changes(args, "env")
    where = "flat ground" if lanes[0][0] is None else f"{len(lanes)} terrain lanes"
    print(f"[eval] {ckpt}: {len(cases)} runs ({len(speeds)} speeds x {len(scales)} tau_dec scales x "
          f"{len(gaits)} gait modes{'' if lanes[0][0] is None else f' x {len(lanes)} (terrain, level)'}) of "
          f"{num_envs} envs x {duration:g} s on {where}, device {device}"
          + (f"; student {args.student} in the loop" if student is not None else "")
          + ("" if envelope is None else "; motor torque-speed envelope off"))

    loaded, runs = None, []
    bar = RunProgress(cases, "eval", bar=not getattr(args, "no_progress", False))
    for case in bar:
        bar.start(f"vx {case.vx_m_s:g} tau_dec x{case.tau_dec_scale:g} {case.gait}"
                  + ("" if case.terrain is None else f" {case.terrain_label}"))
        run, loaded = run_case(case, decoders, ckpt, num_envs=num_envs, duration_s=duration, device=device,
                               seed=args.seed, loaded=loaded, student=student, camera=camera,
                               motor_speed_envelope=envelope, env_changes=env_changes)
        if not runs:
            from apt_warp.config_set import write_resolved_config

            write_resolved_config(out, {"env": loaded[1]["first_env_cfg"]}, getattr(args, "set", []), "eval")
        runs.append(run)
        bar.done(success=run["success_rate"], tracking=run["tracking_score"])
    bar.close()
    _, info, meta = loaded

    result = {
        "checkpoint": info["path"], "iteration": info["iteration"], "device": device, "seed": args.seed,
        "decoders": "stub (random, seed %d)" % args.seed if getattr(args, "stub_decoders", False)
        else str(getattr(args, "decoders", None) or "artifacts/tvae/apt_module.pt"),
        "terrain": "flat plane" if lanes[0][0] is None else ", ".join(f"{t} level {lv}" for t, lv in lanes),
        "num_envs": num_envs, "duration_s": duration, **meta, "g_m_s2": G_M_S2,
        "speeds_m_s": speeds, "tau_dec_scales": scales, "gaits": gaits,
        "extero": "student (depth camera + LiDAR)" if student is not None else "teacher (height samples + LiDAR)",
        **({"student": student_info} if student is not None else {}), "runs": runs,
    }
    result = _plain(result)
    (out / "eval.json").write_text(json.dumps(result, indent=1))
    _write_csv(result["runs"], out / "eval.csv")
    png = plot_eval(result, out / "eval.png")
    terrain_col = lanes[0][0] is not None
    print(f"[eval] {'terrain':>18} " * terrain_col + f"{'vx':>4} {'tau_dec':>7} {'gait':>6} {'success':>7} {'tracking':>8} {'COT':>7} {'1/COT':>7} {'bound':>6} "
          f"{'p_bound':>7} {'v [m/s]':>7}")
    for r in result["runs"]:
        print(f"[eval] {r['terrain']:>18} " * terrain_col + f"{r['vx_m_s']:4g} {r['tau_dec_scale']:7g} {r['gait']:>6} {_fmt(r['success_rate'], '7.2f')} "
              f"{_fmt(r['tracking_score'], '8.3f')} {_fmt(r['cot_mech'], '7.3f')} {_fmt(r['inv_cot_mech'], '7.3f')} "
              f"{_fmt(r['bound_fraction'], '6.2f')} {_fmt(r['bound_probability'], '7.3f')} {_fmt(r['mean_speed_m_s'], '7.2f')}")
    print(f"[eval] wrote {out / 'eval.json'}, {out / 'eval.csv'} and {png}")
    return 0
