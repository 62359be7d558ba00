"""``train.py --task student``: distil the teacher's exteroceptive latent onto depth images + 2D LiDAR
(SPEC 8; paper, "Distillation of exteroception latent using teacher-student framework").

Reads ``--checkpoint`` (a teacher ``model_<it>.pt``, its run directory or a policy file; default the
newest in ``artifacts/teacher``) and the decoders it was trained with (``--decoders`` /
``--stub-decoders``, as for ``eval``). Builds the env with the head depth camera, the table-S5
student (``--variant``: depth_lidar, lidar or depth, the paper's sensor ablation) and runs
:class:`apt_warp.rl.distill.LatentDistillation` for ``--max-iterations`` windows of
``--gradient-length`` policy steps. Writes ``student.pt`` (student weights, optimiser, iteration,
configs), ``summary.json`` and tensorboard scalars under ``--out`` (default ``artifacts/student``);
``--resume`` continues from a ``student.pt`` (the env starts afresh: its state is not saved).
In ``--task all`` it runs after ``eval``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

from apt_warp.tasks.registry import register_task

DEFAULT_OUT = Path("artifacts/student")
VARIANTS = {"depth_lidar": (True, True), "lidar": (False, True), "depth": (True, False)}
PRESETS = {  # env preset, num_envs, windows
    "default": ("default", 4, 10),  # a CPU smoke run on the flat plane
    "obstacles": ("obstacles", 4, 60),  # the small obstacle course, on a CPU in minutes
    "paper": ("paper", 1024, 2000),  # our choice: the paper gives no distillation batch or length
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--checkpoint", default=None,
                        help="teacher checkpoint model_<it>.pt, its run directory or a policy file (default: the "
                             "newest model_<it>.pt in artifacts/teacher)")
    parser.add_argument("--decoders", default=None, help="TVAE artefact the teacher was trained with")
    parser.add_argument("--stub-decoders", action="store_true", help="random frozen decoders of --seed")
    parser.add_argument("--variant", default="depth_lidar", choices=tuple(VARIANTS),
                        help="the student's sensors (default depth_lidar)")
    parser.add_argument("--gradient-length", type=int, default=None,
                        help="policy steps per BPTT window (default: DistillConfig's, 24)")
    parser.add_argument("--learning-rate", type=float, default=None, help="Adam step size (default: DistillConfig's, 1e-3)")
    parser.add_argument("--time-budget-min", type=float, default=None,
                        help="stop after the window that passes this many minutes of distillation")
    parser.add_argument("--no-progress", action="store_true", help="no tqdm bar")


@register_task(
    "student",
    "distil the teacher's extero latent onto depth + 2D LiDAR (DAgger, CNN-GRU) -> artifacts/student/student.pt",
    add_arguments=add_arguments,
    presets=tuple(PRESETS),
    order=50,
    settable=("env", "distill"),
)
def run(args: argparse.Namespace) -> int:
    import torch
    from tqdm import tqdm

    from apt_warp.usage import UsageError, apply_sets
    from apt_warp.env import AptEnv, EnvConfig
    from apt_warp.files import save_atomic
    from apt_warp.rl.checkpoint import CheckpointError, resolve_checkpoint_path
    from apt_warp.rl.distill import DistillConfig, LatentDistillation
    from apt_warp.rl.runner import runner_from_checkpoint
    from apt_warp.rl.student import StudentEncoder, StudentEncoderConfig
    from apt_warp.tasks.eval import default_checkpoint
    from apt_warp.tasks.env_record import checkpoint_env_config, with_scene
    from apt_warp.tasks.teacher import checkpoint_teacher_cfg, match_checkpoint_file_decoders
    from apt_warp.tvae.source import load_decoders
    from kernels.sensor_layout import DepthCameraConfig

    env_preset, env_default, windows_default = PRESETS[args.preset]
    budget_min = getattr(args, "time_budget_min", None)
    if budget_min is not None and not budget_min > 0:
        raise UsageError(f"--time-budget-min must be > 0, got {budget_min}")
    try:
        flags = {"learning_rate": args.learning_rate, "gradient_length": args.gradient_length}
        dcfg = apply_sets(DistillConfig(), args, "distill", extra={k: v for k, v in flags.items() if v is not None})
        use_depth, use_lidar = VARIANTS[args.variant]
        scfg = StudentEncoderConfig(use_depth=use_depth, use_lidar=use_lidar)
    except ValueError as e:
        raise UsageError(str(e)) from None
    given = getattr(args, "checkpoint", None)
    try:
        ckpt = resolve_checkpoint_path(given if given else default_checkpoint())
    except CheckpointError as e:
        raise UsageError(f"{e}. Train a teacher with `python train.py --task teacher` or pass --checkpoint PATH") from None
    torch.manual_seed(args.seed)
    match_checkpoint_file_decoders(args, ckpt)
    decoders = load_decoders(args, args.device)
    cfg = EnvConfig.preset(env_preset, num_envs=args.num_envs or env_default, device=args.device, seed=args.seed)
    if use_depth:
        cfg = dataclasses.replace(cfg, depth_camera=DepthCameraConfig(), depth_frames=scfg.depth_frames)
    # the teacher's env (its record), on this preset's terrain and scale
    cfg = with_scene(checkpoint_env_config(checkpoint_teacher_cfg(ckpt), ckpt, "student"), cfg)
    cfg = apply_sets(cfg, args, "env", fixed={"num_envs": "--num-envs", "device": "--device", "seed": "--seed"})
    env = AptEnv(cfg, decoders=decoders)
    try:
        runner, info = runner_from_checkpoint(ckpt, env, args.device)
    except CheckpointError as e:
        raise UsageError(str(e)) from None
    student = StudentEncoder(scfg).to(env.device)
    alg = LatentDistillation(runner.alg.actor, student, dcfg)
    out = Path(args.out) if args.out else DEFAULT_OUT
    out.mkdir(parents=True, exist_ok=True)
    from apt_warp.config_set import write_resolved_config

    write_resolved_config(out, {"env": cfg, "distill": dcfg, "student": scfg}, getattr(args, "set", []), "student")
    start, history = 0, []
    if args.resume:
        if not Path(args.resume).is_file():
            raise UsageError(f"--resume {args.resume}: no such student.pt")
        state = torch.load(args.resume, map_location=env.device, weights_only=False)
        if state.get("student_cfg") != dataclasses.asdict(scfg):
            raise UsageError(f"--resume {args.resume}: its student is {state.get('student_cfg')}, this run's {dataclasses.asdict(scfg)}")
        student.load_state_dict(state["student"])
        alg.optimizer.load_state_dict(state["optimizer"])
        start, history = int(state["iteration"]), list(state.get("losses", []))
    start_losses = len(history)
    windows = args.max_iterations or windows_default
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(str(out / "tb"))
    print(f"[student] teacher {info['path']} (iteration {info['iteration']}), variant {args.variant}, "
          f"{env.num_envs} envs on '{env_preset}', {windows} windows of {dcfg.gradient_length} steps, device {args.device}")
    obs = env.get_observations()
    t0 = time.perf_counter()
    bar = tqdm(range(start, start + windows), desc="student", unit="window", disable=args.no_progress, dynamic_ncols=True)
    for it in bar:
        loss = None
        while loss is None:
            obs, _, dones, _ = env.step(alg.act(obs))
            loss = alg.process_env_step(dones)
        history.append(loss)
        writer.add_scalar("Loss/latent_mse", loss, it)
        bar.set_postfix(mse=f"{loss:.4f}")
        if budget_min is not None and time.perf_counter() - t0 > 60.0 * budget_min:
            break
    bar.close()
    wall = time.perf_counter() - t0
    windows = len(history) - start_losses
    steps = windows * dcfg.gradient_length * env.num_envs
    writer.add_scalar("Perf/steps_per_s", steps / wall, start + windows)
    writer.close()
    save_atomic({"student": student.state_dict(), "optimizer": alg.optimizer.state_dict(), "iteration": start + windows,
                 "student_cfg": dataclasses.asdict(scfg), "distill_cfg": dataclasses.asdict(dcfg), "losses": history,
                 "teacher": info["path"], "variant": args.variant}, out / "student.pt")
    summary = {"teacher": info["path"], "variant": args.variant, "device": args.device, "num_envs": env.num_envs,
               "iterations": start + windows, "env_steps_this_run": steps, "wall_time_s": wall,
               "env_steps_per_s": steps / wall, "first_window_mse": history[start_losses], "last_window_mse": history[-1]}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    print(f"[student] latent MSE {history[start_losses]:.4f} (first window of this run) -> {history[-1]:.4f} (last); "
          f"{steps / wall:,.0f} env steps/s; wrote {out / 'student.pt'}")
    return 0
