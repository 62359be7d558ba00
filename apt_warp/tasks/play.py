"""``train.py --task play``: watch a teacher walk, in Newton's OpenGL viewer where there is a display, else
as a USD file or headless (docs/play.md).

    python train.py --task play                                  # the shipped teacher, a window, 4 robots
    python train.py --task play --vx 2 --yaw-rate 0.5 --gait bound
    python train.py --task play --terrain stairs --levels 3 --checkpoint artifacts/teacher
    python train.py --task play --viewer usd --out /tmp/play.usdc --duration 5

The env is the one the checkpoint recorded, built as ``--task eval`` builds it
(:func:`apt_warp.tasks.eval.case_env`: friction 0.85, no added mass, the flat plane or lanes of one
terrain type and level); the loop, the command, the keys and the views are :mod:`apt_warp.eval.play`.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from apt_warp.tasks.registry import register_task

VIEWERS = ("auto", "gl", "usd", "null")
DEFAULT_OUT = Path("artifacts/play/play.usdc")
DEFAULT_ENVS = 4
HEADLESS_S = 10.0  # simulated seconds of a usd / null run without --duration
USD_SUFFIXES = (".usd", ".usda", ".usdc")


def _keys_help() -> str:
    from apt_warp.eval.play import KEYS

    return ("keys in the OpenGL viewer: " + ", ".join(f"{k.upper()} {what}" for k, what in KEYS.items())
            + "; Newton's own: WASD/QE and arrows move the camera, mouse drag looks, space pauses, H hides the "
              "panel, Esc quits")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from apt_warp.eval.rollout import GAIT_MODES
    from apt_warp.tasks.all import SHIPPED_TEACHER
    from apt_warp.tasks.eval import add_policy_arguments

    parser.description = _keys_help()
    add_policy_arguments(parser, checkpoint_default=f"the shipped GPU teacher {SHIPPED_TEACHER}")
    parser.add_argument("--viewer", choices=VIEWERS, default="auto",
                        help="gl: Newton's OpenGL window (needs a display and pyglet); usd: write a USD rollout to "
                             f"--out (default {DEFAULT_OUT}); null: show nothing (a headless smoke run); auto "
                             "(default): gl where it starts, else usd")
    parser.add_argument("--duration", type=float, default=None,
                        help=f"simulated seconds (default: until the window is closed; {HEADLESS_S:g} for usd / null)")
    parser.add_argument("--vx", type=float, default=1.0, help="commanded forward speed [m/s] (default 1)")
    parser.add_argument("--vy", type=float, default=0.0,
                        help="commanded lateral speed [m/s], left positive (default 0)")
    parser.add_argument("--heading", type=float, default=None,
                        help="commanded heading [rad] in the world frame, which the env turns the robots toward "
                             "(default 0; excludes --yaw-rate)")
    parser.add_argument("--yaw-rate", type=float, default=None,
                        help="commanded yaw rate [rad/s], left positive, up to the trained limit (excludes --heading)")
    parser.add_argument("--stand", action="store_true", help="start in the standing mode (zero command)")
    parser.add_argument("--gait", choices=GAIT_MODES, default="auto",
                        help="auto: the policy's choice; trot / bound: force that decoder; random: a coin per robot "
                             "every 2 Hz switch (default auto; G cycles them)")
    parser.add_argument("--terrain", default=None, metavar="TYPE",
                        help="play on lanes of this terrain type (stairs, hurdle, gap, ...) instead of the flat plane")
    parser.add_argument("--level", "--levels", dest="level", type=int, default=None, metavar="L",
                        help="with --terrain: the paper's curriculum level 1..10 (default 3)")
    parser.add_argument("--episode-s", type=float, default=20.0,
                        help="episode length [s]: a robot restarts at the spawn after it (or when it falls); a terrain "
                             "course is as long as the starting command walks in it (default 20)")
    parser.add_argument("--no-realtime", action="store_true",
                        help="in the OpenGL viewer, run as fast as the simulation goes instead of at wall-clock speed")


def _check(args: argparse.Namespace):
    """The starting command and the env's case; a bad option is a UsageError that names it."""
    import dataclasses

    from apt_warp.usage import UsageError
    from apt_warp.eval.play import PlayCommand

    for name in ("vx", "vy", "heading", "yaw_rate", "duration", "episode_s"):
        value = getattr(args, name, None)
        if value is not None and not abs(value) < float("inf"):
            raise UsageError(f"--{name.replace('_', '-')} must be a finite number, got {value}")
    if args.heading is not None and args.yaw_rate is not None:
        raise UsageError("--heading and --yaw-rate exclude each other: give a heading to hold or a yaw rate to turn at")
    if args.duration is not None and not args.duration > 0:
        raise UsageError(f"--duration must be positive, got {args.duration}")
    if not args.episode_s > 0:
        raise UsageError(f"--episode-s must be positive, got {args.episode_s}")
    if args.level is not None and args.terrain is None:
        raise UsageError("--levels needs --terrain TYPE (without it the robots play on the flat plane)")
    if args.viewer == "null" and args.out:
        raise UsageError("--viewer null writes nothing: drop --out, or use --viewer usd --out PATH")
    if args.out and Path(args.out).suffix not in USD_SUFFIXES:
        raise UsageError(f"--out {args.out}: a USD file ends in {', '.join(USD_SUFFIXES)} (.usdc binary, .usda text)")
    command = PlayCommand(vx_m_s=args.vx, vy_m_s=args.vy, heading_rad=args.heading or 0.0,
                          yaw_rate_rad_s=args.yaw_rate, standing=args.stand, gait=args.gait)
    level = None if args.terrain is None else (args.level or 3)
    try:
        case = dataclasses.replace(command.case, terrain=args.terrain, level=level)
    except ValueError as e:
        raise UsageError(f"--terrain / --levels: {e}") from None
    return command, case


def _has_display() -> bool:
    return sys.platform in ("darwin", "win32") or bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def open_view(kind: str, env, out: str | None, duration_s: float | None):
    """(view, kind, duration [s]) for ``--viewer kind``: auto tries the OpenGL viewer and falls back to a
    USD; an OpenGL viewer asked for by name that does not start is a UsageError."""
    from apt_warp.usage import UsageError
    from apt_warp.eval.play import GlView, NullView, UsdView
    from apt_warp.export.rollout_usd import FLAT_SPACING_M

    if kind in ("auto", "gl"):
        reason = None if _has_display() else "no display: DISPLAY is not set"
        if reason is None:
            try:
                return GlView(env, FLAT_SPACING_M), "gl", duration_s
            except Exception as e:  # pyglet missing, no OpenGL context, ...
                reason = f"{type(e).__name__}: {e}"
        if kind == "gl":
            raise UsageError(f"--viewer gl: Newton's OpenGL viewer does not start here ({reason}); it needs a display "
                             f"and pyglet (pip install pyglet). Use --viewer usd --out PATH or --viewer null")
        print(f"[play] no OpenGL viewer ({reason}): writing a USD instead (--viewer usd)")
        kind = "usd"
    duration_s = duration_s or HEADLESS_S
    frames = int(round(duration_s / env.cfg.policy_dt_s)) + 1  # frame 0 is the state after the reset
    if kind == "null":
        return NullView(env, frames), kind, duration_s
    return UsdView(env, Path(out) if out else DEFAULT_OUT, frames), kind, duration_s


@register_task("play", "watch a teacher (default: the shipped one) in Newton's OpenGL viewer, keys or flags for the "
               "command; headless: a USD -> artifacts/play/play.usdc", add_arguments=add_arguments)
def run(args: argparse.Namespace) -> int:
    from apt_warp.env import EnvConfig
    from apt_warp.eval.play import play
    from apt_warp.tasks.all import SHIPPED_TEACHER
    from apt_warp.tasks.eval import case_env, eval_threads, resolve_teacher_checkpoint
    from apt_warp.tasks.teacher import match_checkpoint_file_decoders
    from apt_warp.tvae.source import load_decoders

    command, case = _check(args)
    ckpt = resolve_teacher_checkpoint(args.checkpoint or SHIPPED_TEACHER)
    num_envs = args.num_envs or DEFAULT_ENVS
    with eval_threads(args.device):
        match_checkpoint_file_decoders(args, ckpt)
        decoders = load_decoders(args, args.device)
        env, (policy, info, _) = case_env(case, decoders, ckpt, num_envs=num_envs, duration_s=args.episode_s,
                                          device=args.device, seed=args.seed, tag="play")
        trained = (info.get("env_cfg") or EnvConfig()).commands  # the ranges the keys may reach
        command.vx_range_m_s, command.vy_range_m_s = trained.vx_range_m_s, trained.vy_range_m_s
        command.max_yaw_rate_rad_s = trained.max_yaw_rate_rad_s
        view, kind, duration = open_view(args.viewer, env, args.out, args.duration)
        print(f"[play] {ckpt} (iteration {info['iteration']}): {num_envs} robots on {case.terrain_label}, device "
              f"{args.device}, viewer {kind}" + ("" if duration is None else f", {duration:g} s")
              + f"; command {command.describe()}")
        if view.keyboard:
            print("[play] " + _keys_help())
        summary = play(env, policy, command, view, duration_s=duration,
                       realtime=kind == "gl" and not args.no_realtime, seed=args.seed)
    moved = summary["end_pos_m"][:, :2] - summary["start_pos_m"][:, :2]
    print(f"[play] {summary['steps']} steps ({summary['sim_s']:.1f} s), {summary['resets']} resets, robots "
          f"{', '.join(f'({x:+.2f}, {y:+.2f})' for x, y in moved)} m from their start; {summary['wrote']}")
    return 0
