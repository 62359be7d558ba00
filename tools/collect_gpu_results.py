"""Bring a GPU call's results into the repository: the other half of ``tools/gpu_suite.sh``.

    python -m tools.collect_gpu_results FILES_AT [--policy-to pretrained/teacher/teacher_policy.pt]
    python -m tools.collect_gpu_results FILES_AT --lineage NAME [--branch-of PARENT] --start-policy P \
        --flags "..." [--pretrained-dir pretrained/NAME --lineage-note "..."]

FILES_AT is the folder the device tool copied ``$OUT`` to (the last call's, when a warm machine ran
several chunks: its ``res.tgz`` holds every chunk's summary). Steps:
* unpack ``res.tgz`` and copy every card-named bench JSON (``*_h100*.json``, ``*_h200*.json``)
  into ``bench/results/``;
* write ``bench/results/teacher_<card>.json`` from the newest ``teacher_training_summary_*.json``:
  the card, iterations, samples, wall time, samples/s, the last-10-iteration means and every 25th
  iteration row; and ``teacher_<card>.png`` from the newest ``teacher_curves_*.png``;
* copy ``teacher_policy.pt`` (the slim policy file) to ``--policy-to`` when given;
* with ``--lineage``: append a ledger line for every chunk summary not yet in the ledger, in iteration
  order, each dated by when the device wrote it. The first new chunk gets ``--start-policy``, ``--flags``
  and ``--branch-of``; each later one was an exact resume of the one before on the same machine; the
  last gets ``--scorecard`` (``train.py --task scorecard`` of ``FILES_AT/teacher_policy.pt``);
* with ``--pretrained-dir``: the policy file, ``training_summary.json`` (``--lineage-note`` and the
  chunks' summaries without their per-iteration rows) and ``training_curves.png`` (the newest curves).
Prints what it wrote. Nothing is invented: a missing file is reported and skipped.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tarfile
import tempfile
import time
from pathlib import Path

from apt_warp.files import file_sha256
from bench.common import RESULTS_DIR, card_tag_of_name

SUMMARY_KEYS = ("device", "num_envs", "world_size", "num_steps_per_env", "first_iteration", "last_iteration",
                "completed_iterations", "iterations_this_run", "samples_this_run", "wall_time_s", "collect_time_s",
                "learn_time_s", "samples_per_s_end_to_end", "samples_per_s_collection",
                "samples_per_s_end_to_end_after_first", "samples_per_s_wall", "wall_s_per_iteration",
                "outside_loop_timers_s_per_iteration", "log_s_per_iteration", "save_s_per_iteration", "saves")


def teacher_record(summary: dict, source: str) -> dict:
    rec = {k: summary[k] for k in SUMMARY_KEYS if k in summary}
    rec.update({k: v for k, v in summary.items() if k.startswith("last_") and k.endswith("_iterations_mean")})
    rows = summary.get("per_iteration", [])
    rec["every_25_iterations"] = [r for r in rows if r.get("iteration", 0) % 25 == 0] + rows[-1:]
    cfg = summary.get("teacher_cfg", {})
    rec["config"] = {k: cfg[k] for k in ("env_preset", "decoders", "seed", "curriculum", "flat_iterations",
                                          "reward_composition", "exp_temperature_per_s", "penalty_curriculum_init")
                     if k in cfg}  # the reward keys: teacher records from before they moved to the env's config
    rewards = (cfg.get("env_cfg") or {}).get("rewards") or {}
    rec["config"].update({k: rewards[f] for k, f in (("reward_composition", "composition"),
                                                     ("exp_temperature_per_s", "exp_temperature_per_s"),
                                                     ("penalty_curriculum_init", "penalty_curriculum_init")) if f in rewards})
    rec["source"] = source
    return rec


def append_chunks(summaries: list[tuple[dict, str, float, str]], args) -> list:
    """Ledger lines for the chunks (summary, name, the device's write time [epoch s], sha256 of the file)
    the ledger lacks."""
    from apt_warp.rl.ledger import append_chunk, read_ledger, scorecard_entry

    have = {(ln.first_iteration, ln.last_iteration) for ln in read_ledger(args.ledger) if ln.lineage == args.lineage}
    new = [c for c in sorted(summaries, key=lambda c: c[0]["first_iteration"])
           if (c[0]["first_iteration"], c[0]["last_iteration"]) not in have]
    lines = []
    for k, (summary, name, mtime, sha) in enumerate(new):
        first, last = k == 0, k == len(new) - 1
        resumed = f"model_{summary['first_iteration'] - 1}.pt (exact resume on the same machine; not kept)"
        lines.append(append_chunk(
            args.ledger, summary, lineage=args.lineage, branch_of=args.branch_of if first else None,
            start_policy=args.start_policy if first else resumed,
            flags=args.flags if first else "--resume (flags of the chunk before)",
            date_utc=time.strftime("%Y-%m-%dT%H:%MZ", time.gmtime(mtime)), summary_file=f"res.tgz:{name}",
            summary_sha256=sha, scorecard=scorecard_entry(args.scorecard) if last and args.scorecard else None))
        ln = lines[-1]
        print(f"{args.ledger}: lineage {ln.lineage!r} iterations {ln.first_iteration}-{ln.last_iteration}, "
              f"cumulative {ln.cumulative_samples / 1e6:.1f} M samples")
    return lines


def write_pretrained(summaries: list[tuple[dict, str, float, str]], curves: Path | None, policy: Path,
                     args) -> None:
    """The policy file, its chunks' summaries (no per-iteration rows) and the newest curves in one folder."""
    out = args.pretrained_dir
    out.mkdir(parents=True, exist_ok=True)
    if policy.is_file():
        shutil.copy(policy, out / "teacher_policy.pt")
        print(out / "teacher_policy.pt")
    else:
        print(f"no {policy}")
    chunks = [{k: v for k, v in s.items() if k != "per_iteration"}
              for s, *_ in sorted(summaries, key=lambda c: c[0]["first_iteration"])]
    (out / "training_summary.json").write_text(json.dumps({"lineage": args.lineage_note or "", "chunks": chunks},
                                                          indent=1))
    print(out / "training_summary.json", f"({len(chunks)} chunks)")
    if curves is not None:
        shutil.copy(curves, out / "training_curves.png")
        print(out / "training_curves.png")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("files_at", type=Path)
    p.add_argument("--policy-to", type=Path, default=None)
    p.add_argument("--results-dir", type=Path, default=RESULTS_DIR)
    p.add_argument("--lineage", default=None, help="append the chunks to the ledger under this lineage")
    p.add_argument("--branch-of", default=None, help="the lineage the first new chunk forks from")
    p.add_argument("--start-policy", default=None, help="the policy file the first new chunk warm-started from")
    p.add_argument("--flags", default="", help="the first new chunk's --task teacher flags")
    p.add_argument("--ledger", default=None, help="default: bench/results/teacher_ledger.jsonl")
    p.add_argument("--scorecard", default=None, help="the last chunk's scorecard.json (of FILES_AT/teacher_policy.pt)")
    p.add_argument("--pretrained-dir", type=Path, default=None)
    p.add_argument("--lineage-note", default=None, help="how the policy came to be (training_summary.json)")
    args = p.parse_args(argv)
    if args.ledger is None:
        from apt_warp.rl.ledger import DEFAULT_LEDGER

        args.ledger = DEFAULT_LEDGER
    results = args.results_dir
    tgz = args.files_at / "res.tgz"
    if not tgz.is_file():
        print(f"no {tgz}: nothing to collect")
        return 1
    with tempfile.TemporaryDirectory() as tmp:
        with tarfile.open(tgz) as tf:
            tf.extractall(tmp, filter="data")
        tmp = Path(tmp)
        for f in sorted([*tmp.glob("*_h100*.json"), *tmp.glob("*_h200*.json")]):
            shutil.copy(f, results / f.name)
            print(results / f.name)
        summaries = sorted(tmp.glob("teacher_training_summary_*.json"))
        if summaries:
            summary = json.loads(summaries[-1].read_text())
            rec = teacher_record(summary, f"{summaries[-1].name} of a tools/gpu_suite.sh teacher stage")
            dst = results / f"teacher_{card_tag_of_name(rec.get('device', ''))}.json"
            dst.write_text(json.dumps(rec, indent=2))
            print(f"{dst}: {rec.get('completed_iterations')} iterations, "
                  f"{rec.get('samples_per_s_end_to_end', 0):,.0f} samples/s end to end on {rec.get('device')}")
            curves = sorted(tmp.glob("teacher_curves_*.png"))
            if curves:  # the learning curves of the same run, next to its record
                png = dst.with_suffix(".png")
                shutil.copy(curves[-1], png)
                print(png)
            with tarfile.open(tgz) as tf:
                mtimes = {Path(m.name).name: m.mtime for m in tf.getmembers()}
            chunks = [(json.loads(f.read_text()), f.name, mtimes.get(f.name, f.stat().st_mtime), file_sha256(f))
                      for f in summaries]
            if args.lineage:
                try:
                    append_chunks(chunks, args)
                except ValueError as e:  # LedgerError: a gap, an overlap, an unknown parent
                    print(f"error: {e}")
                    return 2
            if args.pretrained_dir is not None:
                write_pretrained(chunks, curves[-1] if curves else None, args.files_at / "teacher_policy.pt", args)
        else:
            print("no teacher_training_summary_*.json in res.tgz")
    policy = args.files_at / "teacher_policy.pt"
    if args.policy_to is not None:
        if policy.is_file():
            args.policy_to.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(policy, args.policy_to)
            print(f"{args.policy_to} ({policy.stat().st_size / 1e6:.1f} MB)")
        else:
            print(f"no {policy}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
