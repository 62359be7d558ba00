"""``train.py --task sim2sim``: an exported graph in plain MuJoCo on the CPU, beside the Newton eval.

    python train.py --task sim2sim --checkpoint pretrained/teacher_gpu/teacher_policy.pt   # exports, then runs
    python train.py --task sim2sim --onnx artifacts/export/policy.onnx --no-newton          # a graph alone

    python train.py --task sim2sim --checkpoint pretrained/teacher_gpu/teacher_policy.pt --terrain stairs --levels 3

For every ``--speeds`` vx (heading 0), ``--num-envs`` robots run ``--duration`` seconds in MuJoCo
(apt_warp/sim2sim), driven only through :mod:`apt_warp.deploy`, and, with a checkpoint, the same
command in the Newton env (:func:`apt_warp.tasks.eval.run_case`, ``tau_dec`` x 1, auto gait): on the
flat plane, or with ``--terrain TYPE ... --levels L ...`` on the lanes of every (type, level) that
``--task eval`` builds (the same generated course, a MuJoCo heightfield on that side). The
metrics are ``--task eval``'s. ``--latency-steps``, ``--noise`` and ``--torque-delay-ticks`` degrade
the MuJoCo loop. ``--student S`` runs the student's graph (depth and LiDAR rendered in MuJoCo) beside
``--task eval --student S``. Writes ``sim2sim.json`` and ``sim2sim.png`` under ``--out`` (default
``artifacts/sim2sim``), with ``--usd`` a USD stage of every MuJoCo run. docs/deploy.md.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from apt_warp.tasks.registry import register_task

DEFAULT_OUT = Path("artifacts/sim2sim")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from apt_warp.tasks.eval import add_policy_arguments

    add_policy_arguments(parser)
    parser.add_argument("--onnx", default=None, help="an exported policy.onnx / student_policy.onnx to run "
                        "(default: export --checkpoint first)")
    parser.add_argument("--student", default=None, help="a --task student student.pt: export and run its graph "
                        "(depth images and LiDAR rendered in MuJoCo); the Newton side runs --task eval --student")
    parser.add_argument("--duration", type=float, default=5.0, help="seconds per run (default 5)")
    parser.add_argument("--speeds", type=float, nargs="+", default=[1.0], help="commanded vx [m/s] (default 1)")
    parser.add_argument("--latency-steps", type=int, default=0, help="the graph sees readings this many policy steps old")
    parser.add_argument("--noise", type=float, default=0.0,
                        help="sensor noise in units of apt_warp.sim2sim.rollout.NOISE_STD (default 0)")
    parser.add_argument("--torque-delay-ticks", type=int, default=0, help="400 Hz ticks between torque and motor")
    parser.add_argument("--terrain", nargs="+", default=None, metavar="TYPE",
                        help="run on the --task eval lanes of these terrain types (terrains.config.TERRAIN_TYPES) "
                             "instead of the flat plane")
    parser.add_argument("--levels", type=int, nargs="+", default=None, metavar="L",
                        help="with --terrain: the paper's curriculum levels 1..10 (default 3)")
    parser.add_argument("--no-newton", action="store_true", help="skip the Newton eval beside it")
    parser.add_argument("--usd", action="store_true", help="also write every MuJoCo run as a USD stage "
                        "(rollout_mujoco_<terrain>_vx<v>.usdc under --out)")


def _export(args, ckpt: Path, out: Path) -> Path:
    """``--task export --what onnx`` of the checkpoint (with ``--student``, of the student too) into
    ``out``; returns policy.onnx, or student_policy.onnx with a student."""
    from apt_warp.tasks.command import run_argv
    from apt_warp.usage import UsageError

    argv = ["--task", "export", "--what", "onnx", "--checkpoint", str(ckpt), "--out", str(out), "--seed", str(args.seed)]
    if args.decoders:
        argv += ["--decoders", args.decoders]
    if args.stub_decoders:
        argv += ["--stub-decoders"]
    if args.student:
        argv += ["--student", str(args.student)]
    if run_argv(argv) != 0:
        raise UsageError(f"exporting {ckpt} failed (see above)")
    return out / ("student_policy.onnx" if args.student else "policy.onnx")


def _numbers(agents: dict, speed: float, mass_kg: float) -> dict:
    from apt_warp.eval.metrics import summarize_run

    keys = ("survived", "time_survived_s", "distance_m", "energy_J", "bound_steps", "alive_steps")
    return summarize_run(**{k: agents[k] for k in keys}, speed_cmd_m_s=speed, mass_kg=mass_kg)


@register_task("sim2sim", "an exported graph in plain MuJoCo through apt_warp.deploy, beside the Newton eval -> "
               "artifacts/sim2sim/sim2sim.{json,png}", add_arguments=add_arguments)
def run(args: argparse.Namespace) -> int:
    from apt_warp.usage import UsageError

    lanes = _lanes(args)
    if args.latency_steps < 0 or args.torque_delay_ticks < 0 or args.noise < 0 or not args.duration > 0:
        raise UsageError("--latency-steps, --torque-delay-ticks and --noise must be >= 0, --duration > 0")
    out = Path(args.out) if args.out else DEFAULT_OUT
    out.mkdir(parents=True, exist_ok=True)
    ckpt, student = None, None
    given = args.checkpoint
    if args.student:
        from apt_warp.export.policy_io import student_and_teacher
        from apt_warp.rl.checkpoint import CheckpointError

        try:
            student, _, given = student_and_teacher(args.student, given)
        except CheckpointError as e:
            raise UsageError(f"--student: {e}") from None
    if given or not args.onnx:
        from apt_warp.tasks.eval import resolve_teacher_checkpoint

        ckpt = resolve_teacher_checkpoint(given)
    onnx = Path(args.onnx) if args.onnx else _export(args, ckpt, out / "export")
    if not onnx.is_file():
        raise UsageError(f"--onnx {onnx}: no such file (export one with `python train.py --task export --what onnx`)")
    runs = _mujoco_runs(args, onnx, lanes)
    if ckpt is not None and not args.no_newton:
        runs += _newton_runs(args, ckpt, lanes, student)
    result = {"onnx": str(onnx), "checkpoint": None if ckpt is None else str(ckpt), "student": args.student,
              "num_envs": _num_envs(args),
              "duration_s": args.duration, "seed": args.seed, "latency_steps": args.latency_steps,
              "noise": args.noise, "torque_delay_ticks": args.torque_delay_ticks,
              "terrain": ", ".join(_label(t, lv) for t, lv in lanes),
              "title": f"{onnx.name}: MuJoCo (deploy kit) vs Newton, {_label(*lanes[0]) if len(lanes) == 1 else 'terrain lanes'}"
                       f", friction 0.85", "runs": runs}
    from apt_warp.sim2sim.plot import plot_sim2sim
    from apt_warp.tasks.eval import _plain

    result = _plain(result)
    (out / "sim2sim.json").write_text(json.dumps(result, indent=1))
    png = plot_sim2sim(result, out / "sim2sim.png")
    for r in result["runs"]:
        print(f"[sim2sim] {r['simulator']:>7} {r['terrain']} vx {r['vx_m_s']:g}: success {r['success_rate']:.2f}, speed "
              f"{r['mean_speed_m_s']:.2f} m/s, tracking {r['tracking_score']:.2f}, COT {r['cot_mech']:.3f}, "
              f"bound {r['bound_fraction']:.2f}")
    print(f"[sim2sim] wrote {out / 'sim2sim.json'} and {png}")
    return 0


def _num_envs(args) -> int:
    return args.num_envs or 4


def _lanes(args) -> list[tuple]:
    """(terrain type, paper level) pairs of ``--terrain`` x ``--levels``, checked as ``--task eval``
    checks them; [(None, None)]: the flat plane."""
    from apt_warp.usage import UsageError
    from apt_warp.eval.rollout import EvalCase

    if args.levels and not args.terrain:
        raise UsageError("--levels needs --terrain TYPE")
    lanes = [(t, lv) for t in (args.terrain or []) for lv in (args.levels or [3])] or [(None, None)]
    for t, lv in lanes:
        try:
            EvalCase(vx_m_s=1.0, tau_dec_scale=1.0, terrain=t, level=lv)
        except ValueError as e:
            raise UsageError(f"--terrain / --levels: {e}") from None
    return lanes


def _label(terrain: str | None, level: int | None) -> str:
    from apt_warp.eval.rollout import EvalCase

    return EvalCase(vx_m_s=1.0, tau_dec_scale=1.0, terrain=terrain, level=level).terrain_label


def _mujoco_runs(args, onnx: Path, lanes: list[tuple]) -> list[dict]:
    from apt_warp.sim2sim.course import lane_terrain
    from apt_warp.sim2sim.rollout import Sim2SimCase, run_sim2sim
    from robots import load_robot_spec

    mass = load_robot_spec().total_mass_kg
    steps = int(round(args.duration / 0.01))
    n, runs = _num_envs(args), []
    for t, lv in lanes:
        for v in args.speeds:
            case = Sim2SimCase(vx_m_s=v, latency_steps=args.latency_steps, noise=args.noise,
                               torque_delay_ticks=args.torque_delay_ticks)
            course = None if t is None else lane_terrain(t, lv, n, args.duration, case.speed_m_s, args.seed)
            usd = Path(args.out or DEFAULT_OUT) / f"rollout_mujoco_{t or 'flat'}{lv or ''}_vx{v:g}.usdc" if args.usd else None
            agents = run_sim2sim(onnx, case, n, steps, seed=args.seed, terrain=course, usd_path=usd)
            runs.append({"simulator": "mujoco", "vx_m_s": v, "terrain": _label(t, lv), "terrain_type": t, "level": lv,
                         "usd": None if usd is None else str(usd),
                         **_numbers(agents, case.speed_m_s, mass),
                         "latent_clipped_steps": int(agents.pop("latent_clipped_steps")), "agents": agents})
    return runs


def _newton_runs(args, ckpt: Path, lanes: list[tuple], student=None) -> list[dict]:
    """``--task eval``'s run of every (lane, speed), with ``student`` in the loop as ``--task eval --student``."""
    from apt_warp.eval.rollout import EvalCase
    from apt_warp.tasks.eval import eval_threads, run_case
    from apt_warp.tasks.teacher import match_checkpoint_file_decoders
    from apt_warp.tvae.source import load_decoders

    match_checkpoint_file_decoders(args, ckpt)
    decoders = load_decoders(args, "cpu")
    runs, loaded, camera = [], None, {}
    if student is not None and student.cfg.use_depth:
        from kernels.sensor_layout import DepthCameraConfig

        camera = {"depth_camera": DepthCameraConfig(), "depth_frames": student.cfg.depth_frames}
    with eval_threads("cpu"):
        for t, lv in lanes:
            for v in args.speeds:
                case = EvalCase(vx_m_s=v, tau_dec_scale=1.0, terrain=t, level=lv)
                run, loaded = run_case(case, decoders, ckpt, num_envs=_num_envs(args), duration_s=args.duration,
                                       device="cpu", seed=args.seed, loaded=loaded, student=student, camera=camera)
                runs.append({"simulator": "newton", **run})
    return runs
