"""Bring a GPU call's results into the repository: the other half of ``tools/gpu_suite.sh``.

    python -m tools.collect_gpu_results FILES_AT [--policy-to pretrained/teacher/teacher_policy.pt]

FILES_AT is the folder the device tool copied ``$OUT`` to. Steps:
* unpack ``res.tgz`` and copy every card-named bench JSON (``*_h100*.json``, ``*_h200*.json``)
  into ``bench/results/``;
* write ``bench/results/teacher_<card>.json`` from the newest ``teacher_training_summary_*.json``:
  the card, iterations, samples, wall time, samples/s, the last-10-iteration means and every 25th
  iteration row; and ``teacher_<card>.png`` from the newest ``teacher_curves_*.png``;
* copy ``teacher_policy.pt`` (the slim policy file) to ``--policy-to`` when given.
Prints what it wrote. Nothing is invented: a missing file is reported and skipped.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tarfile
import tempfile
from pathlib import Path

from bench.common import RESULTS_DIR, card_tag_of_name

SUMMARY_KEYS = ("device", "num_envs", "world_size", "num_steps_per_env", "first_iteration", "last_iteration",
                "completed_iterations", "iterations_this_run", "samples_this_run", "wall_time_s", "collect_time_s",
                "learn_time_s", "samples_per_s_end_to_end", "samples_per_s_collection",
                "samples_per_s_end_to_end_after_first")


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


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("files_at", type=Path)
    p.add_argument("--policy-to", type=Path, default=None)
    args = p.parse_args()
    tgz = args.files_at / "res.tgz"
    if not tgz.is_file():
        print(f"no {tgz}: nothing to collect")
        return 1
    with tempfile.TemporaryDirectory() as tmp:
        with tarfile.open(tgz) as tf:
            tf.extractall(tmp, filter="data")
        tmp = Path(tmp)
        for f in sorted([*tmp.glob("*_h100*.json"), *tmp.glob("*_h200*.json")]):
            shutil.copy(f, RESULTS_DIR / f.name)
            print(f"bench/results/{f.name}")
        summaries = sorted(tmp.glob("teacher_training_summary_*.json"))
        if summaries:
            summary = json.loads(summaries[-1].read_text())
            rec = teacher_record(summary, f"{summaries[-1].name} of a tools/gpu_suite.sh teacher stage")
            dst = RESULTS_DIR / f"teacher_{card_tag_of_name(rec.get('device', ''))}.json"
            dst.write_text(json.dumps(rec, indent=2))
            print(f"{dst.relative_to(RESULTS_DIR.parents[1])}: {rec.get('completed_iterations')} iterations, "
                  f"{rec.get('samples_per_s_end_to_end', 0):,.0f} samples/s end to end on {rec.get('device')}")
            curves = sorted(tmp.glob("teacher_curves_*.png"))
            if curves:  # the learning curves of the same run, next to its record
                png = dst.with_suffix(".png")
                shutil.copy(curves[-1], png)
                print(f"{png.relative_to(RESULTS_DIR.parents[1])}")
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
