"""``train.py --task export``: the deployable ONNX policy and a USD rollout of a teacher checkpoint.

    python train.py --task export --checkpoint artifacts/teacher --what all --out artifacts/export
    python train.py --task export --stub-policy --what all --out /tmp/export      # smoke test
    python train.py --task export --student artifacts/student/student.pt --what onnx  # + the student graph

Writes under ``--out`` (default ``artifacts/export``): ``policy.onnx`` (see
:mod:`apt_warp.export.onnx_policy`; with ``--student`` also ``student_policy.onnx``, the robot's graph on
depth images and LiDAR, whose teacher is ``--checkpoint`` or else the one the student recorded), ``rollout.usdc`` (or ``.usda``; see
:mod:`apt_warp.export.rollout_usd`; with a student also ``rollout_student.usdc``, the student driving) and ``export_summary.json`` (onnxruntime-vs-torch errors,
rollout statistics). Recording runs here, on demand, never inside training. ``docs/export.md``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from apt_warp.tasks.registry import register_task

DEFAULT_OUT = Path("artifacts/export")
DEFAULT_CHECKPOINT = Path("artifacts/teacher")
DEFAULT_STUDENT = Path("artifacts/student/student.pt")
WHAT = ("usd", "onnx", "all")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--checkpoint", default=None,
                   help=f"teacher checkpoint file or run directory (its newest model_<it>.pt; default {DEFAULT_CHECKPOINT})")
    p.add_argument("--what", choices=WHAT, default="all", help="what to export (default: all)")
    p.add_argument("--stub-policy", action="store_true",
                   help="a freshly initialised actor (from --seed) and random decoders: a smoke test, no checkpoint needed")
    p.add_argument("--decoders", default=None, help="TVAE artefact with the frozen decoders (default artifacts/tvae/apt_module.pt, else the shipped one)")
    p.add_argument("--stub-decoders", action="store_true",
                   help="random frozen decoders from --seed (for a teacher trained with --stub-decoders)")
    p.add_argument("--seconds", type=float, default=5.0, help="USD rollout length [s] (default 5)")
    p.add_argument("--env-preset", default="obstacles",
                   help="EnvConfig preset of the rollout: obstacles (default), default (flat plane), paper")
    p.add_argument("--usd-format", choices=("usdc", "usda"), default="usdc",
                   help="usdc binary (default, small) or usda text")
    p.add_argument("--terrain-stride", type=int, default=None,
                   help="keep every N-th heightfield grid line in the course mesh (default: auto, <= 250k vertices)")
    p.add_argument("--student", default=None,
                   help="a --task student student.pt: also export student_policy.onnx (depth + LiDAR in place of the "
                        "height samples) and rollout_student.usdc; the teacher is --checkpoint, else the one the "
                        "student was distilled from")


def _fail(msg: str):
    from apt_warp.usage import UsageError

    return UsageError(msg)


def _decoders(args: argparse.Namespace):
    """The frozen decoders and where they came from, resolved exactly as the teacher task does."""
    from apt_warp.tvae.source import decoders_source, load_decoders

    if args.stub_policy:
        args.stub_decoders = True
    return load_decoders(args, "cpu"), decoders_source(args)


def _default_student(args: argparse.Namespace):
    """(student, info) of ``artifacts/student/student.pt`` where it was distilled from the teacher being
    exported (as in ``--task all``), else None."""
    from apt_warp.export.policy_io import load_student
    from apt_warp.rl.checkpoint import CheckpointError, resolve_checkpoint_path

    if args.stub_policy or not DEFAULT_STUDENT.is_file():
        return None
    try:
        student, info = load_student(DEFAULT_STUDENT)
        same = resolve_checkpoint_path(info["teacher"]).resolve() == resolve_checkpoint_path(
            args.checkpoint or DEFAULT_CHECKPOINT).resolve()
    except (CheckpointError, TypeError):
        same = False
    if not same:
        print(f"[export] not exporting {DEFAULT_STUDENT}: it was not distilled from this teacher (pass --student to force)")
        return None
    return student, info


def _student(args: argparse.Namespace):
    """(student encoder, info) of ``--student`` (or of :func:`_default_student`), else (None, None);
    without ``--checkpoint``, point it at the student's teacher."""
    from apt_warp.export.policy_io import student_and_teacher
    from apt_warp.files import file_sha256
    from apt_warp.rl.checkpoint import CheckpointError

    if args.student and args.stub_policy:
        raise _fail("--student needs the teacher it was distilled from, not --stub-policy")
    if args.student:
        try:
            student, info, args.checkpoint = student_and_teacher(args.student, args.checkpoint)
        except CheckpointError as e:
            raise _fail(f"--student: {e}") from None
    else:
        found = _default_student(args)
        if found is None:
            return None, None
        student, info = found
    info["checkpoint_sha256"] = file_sha256(info["checkpoint"])
    return student, info


def _actor(args: argparse.Namespace):
    from apt_warp.files import file_sha256
    from apt_warp.export.policy_io import load_actor, stub_actor
    from apt_warp.rl.checkpoint import CheckpointError

    if args.stub_policy:
        if args.checkpoint:
            raise _fail("--stub-policy and --checkpoint exclude each other")
        return stub_actor(args.seed), {"checkpoint": None, "stub_policy_seed": args.seed}
    path = Path(args.checkpoint) if args.checkpoint else DEFAULT_CHECKPOINT
    if not path.exists():
        raise _fail(f"teacher checkpoint not found: {path}. Train one with `python train.py --task teacher`, pass "
                    f"--checkpoint FILE_OR_RUN_DIR, or --stub-policy for a smoke test")
    try:
        actor, info = load_actor(path)
    except CheckpointError as e:
        raise _fail(str(e)) from None
    info["checkpoint_sha256"] = file_sha256(info["checkpoint"])
    return actor, info


def _export_onnx(args, actor, decoders, info, out: Path, trained=None) -> dict:
    from apt_warp.export.onnx_policy import compare_with_torch, export_policy_onnx, make_deployable, policy_metadata

    module = make_deployable(actor, decoders, trained)
    source = info.get("checkpoint_sha256") or f"stub policy, seed {args.seed}"
    path = export_policy_onnx(module, out / "policy.onnx",
                              policy_metadata(f"{source}; decoders: {info['decoders']}", trained))
    errors = compare_with_torch(module, path)
    print(f"[export] {path} ({path.stat().st_size / 1e6:.2f} MB); onnxruntime vs torch, max |diff| on 64 random "
          f"observations: " + ", ".join(f"{k} {v:.1e}" for k, v in errors.items()))
    return {"path": str(path), "max_abs_error_vs_torch": errors}


def _export_student_onnx(student, actor, decoders, info, out: Path, trained=None) -> dict:
    from apt_warp.export.onnx_policy import (compare_with_torch, export_policy_onnx, make_deployable_student,
                                             student_metadata)
    from kernels.sensor_layout import DepthCameraConfig

    module = make_deployable_student(actor, student.as_onnx(), decoders, trained)
    source = (f"student {info['student']['checkpoint_sha256']} (iteration {info['student']['iteration']}, variant "
              f"{info['student']['variant']}); teacher {info['checkpoint_sha256']}; decoders: {info['decoders']}")
    path = export_policy_onnx(module, out / "student_policy.onnx",
                              student_metadata(student.cfg, DepthCameraConfig(), source, trained))
    errors = compare_with_torch(module, path)
    print(f"[export] {path} ({path.stat().st_size / 1e6:.2f} MB, inputs {', '.join(module.input_names)}); onnxruntime "
          f"vs torch, max |diff| on 64 random inputs: " + ", ".join(f"{k} {v:.1e}" for k, v in errors.items()))
    return {"path": str(path), "inputs": list(module.input_names), "max_abs_error_vs_torch": errors}


def _export_usd(args, actor, decoders, out: Path, student=None, trained=None) -> dict:
    """``rollout.<fmt>`` of the teacher's actor; with ``student``, ``rollout_student.<fmt>`` of the student
    driving that actor instead (the env then renders the depth camera). ``trained``: the env config the
    teacher checkpoint recorded, which the rollout's env takes but for its scene (the --env-preset terrain,
    :data:`apt_warp.tasks.env_record.SCENE_FIELDS`); None: today's defaults."""
    import copy
    import dataclasses

    import torch

    from apt_warp.env import AptEnv, EnvConfig
    from apt_warp.export.rollout_usd import actor_policy, record_rollout

    if args.seconds <= 0:
        raise _fail(f"--seconds must be positive, got {args.seconds}")
    if args.terrain_stride is not None and args.terrain_stride < 1:
        raise _fail("--terrain-stride must be >= 1")
    num_envs = args.num_envs or 4
    try:
        cfg = EnvConfig.preset(args.env_preset, num_envs=num_envs, device=args.device, seed=args.seed, evaluation=True)
    except ValueError as e:
        raise _fail(f"--env-preset: {e}") from None
    from apt_warp.tasks.env_record import with_scene

    cfg = with_scene(trained, cfg)
    from apt_warp.usage import apply_sets

    cfg = apply_sets(cfg, args, "env", fixed={"num_envs": "--num-envs", "device": "--device", "seed": "--seed"})
    from apt_warp.config_set import write_resolved_config

    write_resolved_config(out, {"env": cfg}, getattr(args, "set", []), "export")
    name, who = "rollout", "teacher"
    if student is not None:
        from apt_warp.rl.distill import StudentPolicy
        from kernels.sensor_layout import DepthCameraConfig

        if student.cfg.use_depth:
            cfg = dataclasses.replace(cfg, depth_camera=DepthCameraConfig(), depth_frames=student.cfg.depth_frames)
        name, who = "rollout_student", "student"
    # the env moves its decoders to its device in place: give it copies, keep the caller's on the CPU
    env = AptEnv(cfg, decoders=copy.deepcopy(decoders))
    actor = copy.deepcopy(actor).to(env.device)
    policy = actor_policy(actor) if student is None else StudentPolicy(actor, copy.deepcopy(student).to(env.device))
    path = out / f"{name}.{args.usd_format}"
    torch.manual_seed(args.seed)
    summary = record_rollout(env, policy, args.seconds, path, terrain_stride=args.terrain_stride)
    print(f"[export] {path} ({path.stat().st_size / 1e6:.2f} MB): {who}, {num_envs} robots x {summary['frames']} "
          f"frames at {summary['fps']:.0f} Hz on '{args.env_preset}', {summary['resets']} resets, bound "
          f"{100 * summary['bound_fraction']:.0f} % of robot-steps, terrain stride {summary['terrain_stride']}")
    return summary


@register_task("export", "ONNX policy (actor + estimator + decoders + PD target) and a USD rollout -> artifacts/export",
               add_arguments=add_arguments, presets=("default", "paper"), order=60, settable=("env",))
def run(args: argparse.Namespace) -> int:
    import torch

    torch.manual_seed(args.seed)
    student, student_info = _student(args)
    actor, info = _actor(args)
    trained = None  # the env config the checkpoint recorded: the ONNX metadata's PD law and timing, the rollout's env
    if info.get("checkpoint"):
        from apt_warp.tasks.env_record import checkpoint_env_config
        from apt_warp.tasks.teacher import checkpoint_teacher_cfg, match_checkpoint_file_decoders

        match_checkpoint_file_decoders(args, info["checkpoint"])
        trained = checkpoint_env_config(checkpoint_teacher_cfg(info["checkpoint"]), info["checkpoint"], "export")
    info["env_cfg_from"] = "checkpoint" if trained is not None else "today's defaults"
    decoders, info["decoders"] = _decoders(args)
    out = Path(args.out) if args.out else DEFAULT_OUT
    out.mkdir(parents=True, exist_ok=True)
    summary = {"what": args.what, "seed": args.seed, "policy": info}
    if student is not None:
        summary["student"] = student_info
    if args.what in ("onnx", "all"):
        summary["onnx"] = _export_onnx(args, actor, decoders, info, out, trained)
        if student is not None:
            summary["student_onnx"] = _export_student_onnx(student, actor, decoders, {**info, "student": student_info},
                                                           out, trained)
    if args.what in ("usd", "all"):
        summary["usd"] = _export_usd(args, actor, decoders, out, trained=trained)
        if student is not None:
            summary["usd_student"] = _export_usd(args, actor, decoders, out, student, trained=trained)
    (out / "export_summary.json").write_text(json.dumps(summary, indent=2))
    return 0
