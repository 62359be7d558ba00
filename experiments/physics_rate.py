#!/usr/bin/env python3
"""Does a teacher trained at 400 Hz physics (decimation 4) hold its gait at 200 Hz (decimation 2)?

Issue 34's lever: halving the physics halves the simulation cost per sample. This evaluates one teacher
policy file on flat ground at both rates (same 100 Hz policy), by writing two copies of the file whose
recorded env config differs only in ``sim.physics_dt_s`` / ``sim.decimation`` (``--task eval`` builds
its env from that record), and prints alive share, speed and COT per rate and speed.

    python -m experiments.physics_rate --checkpoint pretrained/teacher_gpu/teacher_policy.pt

Result: ``experiments/results/physics_rate_cpu.json``.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from experiments import RESULTS_DIR

RATES = ((0.0025, 4), (0.005, 2))  # (physics dt [s], decimation): 400 Hz and 200 Hz, both a 100 Hz policy


def with_rate(src: Path, dst: Path, physics_dt_s: float, decimation: int) -> None:
    """A copy of the policy file ``src`` whose env record runs the physics at ``physics_dt_s``."""
    import torch

    from apt_warp.env import EnvConfig
    from apt_warp.rl.checkpoint import read_checkpoint

    ck = read_checkpoint(src)
    teacher = ck.setdefault("teacher_cfg", {}) or {}
    record = teacher.get("env_cfg") or EnvConfig.preset("paper").to_dict()  # older files: today's defaults
    record["sim"].update(physics_dt_s=physics_dt_s, decimation=decimation)
    teacher["env_cfg"] = record
    ck["teacher_cfg"] = teacher
    torch.save(ck, dst)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", default="pretrained/teacher_gpu/teacher_policy.pt")
    p.add_argument("--decoders", default="pretrained/tvae/apt_module.pt")
    p.add_argument("--speeds", type=float, nargs="+", default=[1.0, 2.0, 3.0])
    p.add_argument("--num-envs", type=int, default=8)
    p.add_argument("--duration", type=float, default=10.0)
    p.add_argument("--out", default=str(RESULTS_DIR / "physics_rate_cpu.json"))
    args = p.parse_args()

    from apt_warp.cli import main as train_main

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for dt, dec in RATES:
            policy, out = Path(tmp) / f"policy_{dec}.pt", Path(tmp) / f"eval_{dec}"
            with_rate(Path(args.checkpoint), policy, dt, dec)
            rc = train_main(["--task", "eval", "--checkpoint", str(policy), "--decoders", args.decoders,
                             "--num-envs", str(args.num_envs), "--duration", str(args.duration), "--speeds",
                             *map(str, args.speeds), "--tau-dec-scales", "1", "--no-progress", "--out", str(out)])
            if rc:
                return rc
            for run in json.loads((out / "eval.json").read_text())["runs"]:
                rows.append({"physics_hz": round(1.0 / dt), "decimation": dec, "vx_m_s": run["vx_m_s"],
                             "alive": run["success_rate"], "speed_m_s": run["mean_speed_m_s"],
                             "tracking": run["tracking_score"], "cot": run["cot_mech"],
                             "fall_reasons": run["fall_reasons"]})
    print(f"{'physics':>8} {'vx':>4} {'alive':>6} {'v [m/s]':>8} {'track':>6} {'COT':>6}")
    for r in rows:
        print(f"{r['physics_hz']:>6}Hz {r['vx_m_s']:>4g} {r['alive']:>6.2f} {r['speed_m_s']:>8.2f} "
              f"{r['tracking']:>6.3f} {r['cot']:>6.3f}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps({"checkpoint": args.checkpoint, "num_envs": args.num_envs,
                                          "duration_s": args.duration, "device": "cpu", "rows": rows}, indent=2))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
