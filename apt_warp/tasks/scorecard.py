"""``train.py --task scorecard``: the fixed scorecard of a teacher policy (issue 33; docs/eval.md, "Scorecard").

Every case of :class:`apt_warp.eval.scorecard.ScorecardConfig` (``--quick``: its CPU card) is one
``--task eval`` run (:func:`apt_warp.tasks.eval.run_case`); the runs are scored
(:func:`apt_warp.eval.scorecard.score_case`), summarised against milestone M1, and written to
``--out`` (default ``artifacts/scorecard``) as ``scorecard.json``, ``scorecard.csv`` and
``scorecard.png``, with the summary line printed.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict, replace
from pathlib import Path

from apt_warp.files import file_sha256
from apt_warp.tasks.eval import add_policy_arguments, eval_threads
from apt_warp.tasks.registry import register_task

DEFAULT_OUT = Path("artifacts/scorecard")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_policy_arguments(parser)
    parser.add_argument("--quick", action="store_true",
                        help="the 2-core CPU card: 8 envs x 5 s, obstacle levels 2/6/10, no 0.5 m/s case, gait "
                             "modes at 1 and 5 m/s (default: the full card, 300 envs x 10 s per case, for the GPU)")
    envs = parser.add_mutually_exclusive_group()
    envs.add_argument("--batched", dest="batched", action="store_true", default=None,
                      help="runs share envs: the flat-plane cases in one, the 2 m/s lanes in another (the full "
                           "card's default: 3 envs instead of 49)")
    envs.add_argument("--per-case", dest="batched", action="store_false",
                      help="one env per run (the quick card's default, as its committed history was made)")
    parser.add_argument("--no-progress", action="store_true", help="no tqdm bar: one line per finished run instead")


def run_scorecard(cfg, ckpt: Path, decoders, *, device: str, seed: int, progress: bool = False,
                  env_changes: dict | None = None, on_partial=None) -> dict:
    """Run every distinct case of ``cfg`` (a :class:`~apt_warp.eval.scorecard.ScorecardConfig`) with the
    policy of ``ckpt`` and return the card (the JSON dict, plain data); ``env_changes``: ``--set env.*``
    ({dotted EnvConfig field: value}), recorded in the card. ``on_partial(card)`` is called after each env
    but the last with the card of the cases run so far (``"partial": true``), so that a run stopped at a
    deadline still leaves what it measured."""
    from apt_warp.usage import UsageError
    from apt_warp.eval.progress import RunProgress
    from apt_warp.eval.rollout import CaseBatch
    from apt_warp.eval.scorecard import distinct_runs, score_case, summarize
    from apt_warp.tasks.eval import _plain, run_batch

    def card_of() -> dict:  # the card of the runs done so far
        _, info, meta = loaded
        done = [c for c in cases if c.case in runs]
        scored = [score_case(c, runs[c.case], cfg.success_distance_share, meta["policy_dt_s"]) for c in done]
        last = info["iteration"] - 1 if info.get("iteration") is not None else None  # model_<last>.pt
        summary, m1 = summarize(scored, last, cfg.success_distance_share)
        card = {
            "checkpoint": str(info["path"]), "policy_sha256": file_sha256(info["path"]),
            "iteration": info["iteration"], "last_iteration": last,
            "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "device": device,
            "num_envs": cfg.num_envs, "duration_s": cfg.duration_s, "seed": seed, **meta,
            "config": asdict(cfg), "env_changes": dict(env_changes or {}), "num_cases": len(scored),
            "num_runs": len(runs), "num_envs_built": len(batches), "partial": len(scored) < len(cases),
            "wall_time_s": time.perf_counter() - started, "summary": summary, "m1": m1, "cases": scored,
        }
        return _plain(card)

    cases = cfg.cases()
    runs, loaded, started = {}, None, time.perf_counter()
    distinct = distinct_runs(cases)
    batches = CaseBatch.groups(distinct, cfg.num_envs) if cfg.batched else \
        [CaseBatch((c,), cfg.num_envs) for c in distinct]
    bar = RunProgress(batches, "scorecard", bar=progress)
    for batch in bar:
        c = batch.first
        bar.start(f"{c.terrain_label} vx {c.vx_m_s:g} {c.gait}" if len(batch.cases) == 1 else
                  f"{len(batch.cases)} runs in one env of {batch.num_envs} "
                  f"({'lanes at ' + format(c.vx_m_s, 'g') + ' m/s' if batch.on_terrain else 'flat plane'})")
        done, loaded = run_batch(batch, decoders, ckpt, duration_s=cfg.duration_s, device=device, seed=seed,
                                 loaded=loaded, env_changes=env_changes)
        runs.update(zip(batch.cases, done))
        if abs(loaded[2]["friction"] - cfg.friction) > 1e-6:  # after the first run, not after the whole card
            raise UsageError(f"the eval env's friction is {loaded[2]['friction']}, the card's {cfg.friction}: "
                             f"EnvConfig.eval_friction changed; fix the card or the env")
        bar.done(success=sum(r["success_rate"] for r in done) / len(done))
        if on_partial is not None and len(runs) < len(distinct):
            on_partial(card_of())
    bar.close()
    return card_of()


@register_task(
    "scorecard",
    "the fixed scorecard of a teacher (flat 0-5 m/s, rough, 7 obstacle types x levels, gait modes; milestone "
    "M1) -> artifacts/scorecard/scorecard.{json,csv,png}",
    add_arguments=add_arguments,
    settable=("env",),
)
def run(args: argparse.Namespace) -> int:
    import torch

    from apt_warp.usage import UsageError, set_changes
    from apt_warp.eval.scorecard import ScorecardConfig
    from apt_warp.eval.scorecard_plot import plot_scorecard
    from apt_warp.tasks.eval import _write_csv, resolve_teacher_checkpoint
    from apt_warp.tasks.teacher import match_checkpoint_file_decoders
    from apt_warp.tvae.source import decoders_source, load_decoders

    cfg = ScorecardConfig()
    cfg = cfg.quick_card() if getattr(args, "quick", False) else cfg
    if getattr(args, "batched", None) is not None:
        cfg = replace(cfg, batched=args.batched)
    if args.num_envs is not None:  # recorded in the JSON; a card is comparable only at the same count
        cfg = replace(cfg, num_envs=args.num_envs)
    ckpt = resolve_teacher_checkpoint(getattr(args, "checkpoint", None))
    torch.manual_seed(args.seed)
    match_checkpoint_file_decoders(args, ckpt)
    decoders = load_decoders(args, args.device)
    out = Path(args.out) if args.out else DEFAULT_OUT
    out.mkdir(parents=True, exist_ok=True)
    print(f"[scorecard] {ckpt}: {len(cfg.cases())} cases ({'quick' if cfg.quick else 'full'} card) of "
          f"{cfg.num_envs} envs x {cfg.duration_s:g} s, device {args.device}"
          + (", runs sharing envs" if cfg.batched else ", one env per run"))
    def write(card: dict) -> Path:
        card["decoders"] = decoders_source(args)  # "stub:<seed>" or the artefact's path
        (out / "scorecard.json").write_text(json.dumps(card, indent=1))
        _write_csv(card["cases"], out / "scorecard.csv")
        return plot_scorecard(card, out / "scorecard.png")

    def write_partial(card: dict) -> None:
        write(card)
        print(f"[scorecard] partial card ({card['num_cases']} of {len(cfg.cases())} cases, "
              f"{card['wall_time_s']:.0f} s): {card['summary']['line']}")

    with eval_threads(args.device):
        card = run_scorecard(cfg, ckpt, decoders, device=args.device, seed=args.seed,
                             progress=not getattr(args, "no_progress", False), env_changes=set_changes(args, "env"),
                             on_partial=write_partial)
    if not card["cases"]:
        raise UsageError("the card has no cases")
    png = write(card)
    for c in card["cases"]:
        print(f"[scorecard] {c['name']:>32} alive {_f(c['alive_share'])} success {_f(c['success'])} speed/cmd "
              f"{_f(c['speed_ratio'])} tracking {_f(c['tracking_score'])} COT {_f(c['cot_mech'])} bound "
              f"{_f(c['bound_fraction'])} p_bound {_f(c['bound_probability'])}")
    print(f"[scorecard] wrote {out / 'scorecard.json'}, {out / 'scorecard.csv'} and {png} "
          f"({card['wall_time_s']:.0f} s)")
    print(card["summary"]["line"])
    return 0


def _f(x) -> str:
    return " n/a" if x is None else f"{x:4.2f}"
