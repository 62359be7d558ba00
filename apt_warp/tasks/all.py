"""``--task all``: every pipeline stage in order, each reusing the previous stage's artefacts, then the
showcase: the shipped GPU teacher beside the teacher this run trained.

The showcase (:func:`showcase`) evaluates both teachers on the same case (flat ground, 1 m/s forward,
decoder torque x1, :data:`SHOWCASE_ENVS` robots for :data:`SHOWCASE_S`; the eval task's
:func:`~apt_warp.tasks.eval.run_case`) and records a USD rollout of the shipped teacher on that case
(the export task's :func:`~apt_warp.export.rollout_usd.record_rollout`), then prints a table that says
which is which. Without ``pretrained/teacher_gpu/teacher_policy.pt`` it says so and shows the fresh
teacher alone. When the output is not a terminal (a log file, CI), the stages run with
``--no-progress`` where they have it (dataset, tvae, eval, student), so no tqdm bar interleaves with their per-epoch lines.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from apt_warp.tasks.registry import all_tasks, register_task

COMMON = ("--device", "--num-envs", "--seed", "--max-iterations", "--preset")
SHIPPED_TEACHER = Path("pretrained/teacher_gpu/teacher_policy.pt")
"""The teacher the repository ships (GPU-trained; pretrained/README.md, docs/teacher.md)."""
SHOWCASE_OUT = Path("artifacts/showcase")
SHOWCASE_VX_M_S = 1.0  # commanded forward speed of the showcase [m/s]
SHOWCASE_ENVS, SHOWCASE_S = 4, 5.0  # robots and seconds per evaluation
USD_ROBOTS, USD_S = 2, 3.0  # robots and seconds of the shipped teacher's USD rollout


def _common_argv(args: argparse.Namespace) -> list[str]:
    argv = ["--device", args.device, "--seed", str(args.seed), "--preset", args.preset]
    if args.num_envs is not None:
        argv += ["--num-envs", str(args.num_envs)]
    if args.max_iterations is not None:
        argv += ["--max-iterations", str(args.max_iterations)]
    return argv


def stages() -> list:
    return sorted((t for t in all_tasks().values() if t.order < 100 and t.name != "all"), key=lambda t: t.order)


def _interactive() -> bool:
    """True when both output streams are a terminal (tqdm bars then redraw in place)."""
    return sys.stdout.isatty() and sys.stderr.isatty()


def stage_args(task, args: argparse.Namespace, progress: bool) -> tuple[list[str], argparse.Namespace]:
    """The command line of one stage and its parsed namespace; without ``progress``, ``--no-progress``
    is added where the stage has that flag."""
    from apt_warp.tasks.command import build_parser

    argv = ["--task", task.name, *_common_argv(args)]
    parser = build_parser(task)
    if not progress:
        _, unknown = parser.parse_known_args([*argv, "--no-progress"])
        if not unknown:
            argv.append("--no-progress")
    return argv, parser.parse_args(argv)


def run_stages(args: argparse.Namespace) -> int:
    """Every stage of :func:`stages` that knows ``args.preset``, in order; the first failure's exit code."""
    progress = _interactive()
    for task in stages():
        if args.preset not in task.presets:
            print(f"== skipping {task.name}: it has no preset {args.preset!r}")
            continue
        argv, sub = stage_args(task, args, progress)
        print(f"== {task.name}: python train.py {' '.join(argv)}", flush=True)
        rc = int(task.run(sub) or 0)
        if rc != 0:
            print(f"== {task.name} failed with exit code {rc}; stopping", file=sys.stderr)
            return rc
    return 0


def _teacher_decoders(ckpt: Path, device: str, seed: int):
    """The frozen decoders ``ckpt`` records (the teacher task's resolution and sha256 check)."""
    from apt_warp.tasks.teacher import match_checkpoint_file_decoders
    from apt_warp.tvae.source import load_decoders

    dec_args = argparse.Namespace(decoders=None, stub_decoders=False, seed=seed)
    match_checkpoint_file_decoders(dec_args, ckpt)
    return load_decoders(dec_args, device)


def _case():
    from apt_warp.eval.rollout import EvalCase

    return EvalCase(vx_m_s=SHOWCASE_VX_M_S, tau_dec_scale=1.0)


def evaluate_teacher(label: str, checkpoint: str | Path, *, device: str, seed: int, num_envs: int,
                     duration_s: float) -> dict:
    """One eval run of a teacher on the showcase case; the summary row (policy, checkpoint, iteration,
    alive share, mean speed [m/s], tracking) and, under ``run``, the eval's run dict."""
    from apt_warp.tasks.eval import resolve_teacher_checkpoint, run_case

    ckpt = resolve_teacher_checkpoint(checkpoint)
    decoders = _teacher_decoders(ckpt, device, seed)
    run, (_, info, _) = run_case(_case(), decoders, ckpt, num_envs=num_envs, duration_s=duration_s,
                                 device=device, seed=seed)
    return {"policy": label, "checkpoint": str(ckpt), "iteration": info["iteration"],
            "alive": run["success_rate"], "speed_m_s": run["mean_speed_m_s"],
            "tracking": run["tracking_score"], "run": run}


def record_teacher_usd(checkpoint: str | Path, path: Path, *, device: str, seed: int, robots: int,
                       seconds: float) -> dict:
    """A USD rollout of a teacher on the showcase case (the env it recorded, as the eval builds it, its
    command held): the export task's recorder; returns its summary (path, frames, resets, ...)."""
    import torch

    from apt_warp.export.rollout_usd import record_rollout
    from apt_warp.tasks.eval import case_env, resolve_teacher_checkpoint

    ckpt = resolve_teacher_checkpoint(checkpoint)
    env, (policy, _, _) = case_env(_case(), _teacher_decoders(ckpt, device, seed), ckpt, num_envs=robots,
                                   duration_s=seconds, device=device, seed=seed, tag="all")
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(seed)
    return record_rollout(env, policy, seconds, path)


def showcase(*, device: str = "cpu", seed: int = 0, fresh: str | Path | None = None,
             shipped: str | Path = SHIPPED_TEACHER, out: str | Path = SHOWCASE_OUT, num_envs: int = SHOWCASE_ENVS,
             duration_s: float = SHOWCASE_S, usd_robots: int = USD_ROBOTS, usd_s: float = USD_S) -> dict:
    """Evaluate the shipped teacher beside ``fresh`` (a teacher checkpoint or run directory, e.g. this
    run's ``artifacts/teacher``; None: none) and write ``rollout.usdc`` of the shipped teacher under
    ``out``. Returns {"rows": summary rows, "usd": the USD summary or None, "note": why the shipped
    steps were skipped or None, and the case}; prints the table (:func:`format_summary`)."""
    from apt_warp.tasks.eval import eval_threads

    rows, usd, note = [], None, None
    with eval_threads(device):
        if fresh is not None:
            rows.append(evaluate_teacher("trained by this run", fresh, device=device, seed=seed,
                                         num_envs=num_envs, duration_s=duration_s))
        shipped = Path(shipped)
        if shipped.is_file():
            rows.append(evaluate_teacher("shipped GPU teacher", shipped, device=device, seed=seed,
                                         num_envs=num_envs, duration_s=duration_s))
            usd = record_teacher_usd(shipped, Path(out) / "rollout.usdc", device=device, seed=seed,
                                     robots=usd_robots, seconds=usd_s)
        else:
            note = f"{shipped} not found: the shipped teacher is not evaluated and no USD is written"
    result = {"rows": rows, "usd": usd, "note": note, "vx_m_s": SHOWCASE_VX_M_S, "num_envs": num_envs,
              "duration_s": duration_s, "usd_robots": usd_robots, "usd_s": usd_s}
    print(format_summary(result), flush=True)
    return result


def _num(x, spec: str) -> str:
    return "n/a" if x is None or not math.isfinite(x) else format(x, spec)


def format_summary(result: dict) -> str:
    """The showcase table: which policy is which, how many iterations, alive share, mean speed, USD."""
    lines = [f"== summary: flat ground, command {result['vx_m_s']:g} m/s forward, {result['num_envs']} robots x "
             f"{result['duration_s']:g} s (alive: share that never fell; speed: mean along the command)",
             f"{'policy':<20} {'iterations':>10} {'alive':>5} {'speed [m/s]':>11}  checkpoint"]
    for r in result["rows"]:
        lines.append(f"{r['policy']:<20} {r['iteration']:>10} {_num(r['alive'], '5.2f')} "
                     f"{_num(r['speed_m_s'], '11.2f')}  {r['checkpoint']}")
    if result["usd"] is not None:
        u = result["usd"]
        lines.append(f"USD rollout of the shipped GPU teacher ({u['num_envs']} robots x {result['usd_s']:g} s, "
                     f"{u['resets']} falls): {u['path']}  (usdview or Omniverse: docs/export.md, \"Viewing\")")
    if result["note"]:
        lines.append(f"note: {result['note']}")
    return "\n".join(lines)


@register_task("all", "every stage in order (dataset, tvae, teacher, ...) on the chosen preset, then the shipped "
               "teacher beside the fresh one and its USD rollout -> artifacts/showcase", order=1000,
               presets=("default", "paper"))
def run(args: argparse.Namespace) -> int:
    from apt_warp.tasks.eval import default_checkpoint

    rc = run_stages(args)
    if rc != 0:
        return rc
    print("== showcase: the shipped teacher beside the one this run trained", flush=True)
    showcase(device=args.device, seed=args.seed, fresh=default_checkpoint())
    return 0
