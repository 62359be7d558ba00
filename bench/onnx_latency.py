#!/usr/bin/env python3
"""Per-call latency of the deployable ONNX policy on the CPU (onnxruntime), as the robot runs it.

The paper ran its actor with ONNXRuntime on the robot's CPU at 100 Hz (a 10 ms budget). This
exports :class:`apt_warp.export.onnx_policy.DeployablePolicy` (paper-sized networks: actor MLP
512-256-128, extero encoder 128-64-32, estimator 256-128, both TVAE decoders) and, for comparison,
the actor alone, and the student's graph (:class:`~apt_warp.export.onnx_policy.DeployableStudentPolicy`:
table-S5 encoder on a 10-image depth stack, LiDAR and the GRU state, then the same actor and decoders),
then times ``session.run`` one call at a time (batch 1 unless ``--batch``) with 1
and 2 intra-op threads, and the same module in eager PyTorch; of ``--repeats`` blocks of calls the
one with the lowest median is kept (the cores are shared). Prints a table, writes JSON.

    python -m bench.onnx_latency --label "CPU, 2 cores"
    python -m bench.onnx_latency --checkpoint artifacts/teacher --decoders artifacts/tvae/apt_module.pt \
        --student artifacts/student/student.pt
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path

from bench.common import RESULTS_DIR, print_table, write_json


def _stats(times_s: list[float]) -> dict:
    us = sorted(t * 1e6 for t in times_s)
    q = lambda p: us[min(len(us) - 1, int(round(p * (len(us) - 1))))]  # noqa: E731
    return {"median_us": statistics.median(us), "p90_us": q(0.90), "p99_us": q(0.99), "min_us": us[0],
            "mean_us": statistics.fmean(us), "calls": len(us)}


def _time_calls(fn, calls: int, warmup: int, repeats: int) -> dict:
    """Stats of ``calls`` single calls; of ``repeats`` such blocks the one with the lowest median
    (the cores are shared: the quietest block is the closest to the robot's own CPU)."""
    for _ in range(warmup):
        fn()
    blocks = []
    for _ in range(repeats):
        times = []
        for _ in range(calls):
            t = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t)
        blocks.append(_stats(times))
    best = min(blocks, key=lambda b: b["median_us"])
    return {**best, "repeats": repeats, "block_medians_us": [b["median_us"] for b in blocks]}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--label", default="CPU, 2 cores", help="device label written to the JSON")
    p.add_argument("--checkpoint", default=None, help="teacher checkpoint (default: a freshly initialised actor)")
    p.add_argument("--decoders", default=None, help="TVAE artefact (default: random decoders of the same size)")
    p.add_argument("--student", default=None, help="student.pt (default: a freshly initialised depth + LiDAR student)")
    p.add_argument("--calls", type=int, default=2000)
    p.add_argument("--warmup", type=int, default=200)
    p.add_argument("--repeats", type=int, default=3, help="blocks of --calls; the quietest block is reported")
    p.add_argument("--batch", type=int, nargs="+", default=[1])
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--out", default=str(RESULTS_DIR / "onnx_latency_cpu.json"))
    args = p.parse_args()

    import onnxruntime as ort
    import torch

    from apt_warp.export.onnx_policy import (
        example_inputs,
        export_policy_onnx,
        make_deployable,
        make_deployable_student,
        onnx_session,
    )
    from apt_warp.export.policy_io import load_actor, load_student, stub_actor
    from apt_warp.rl.student import StudentEncoder
    from apt_warp.tvae.frozen import FrozenDecoders

    actor = load_actor(args.checkpoint)[0] if args.checkpoint else stub_actor(0)
    decoders = FrozenDecoders.from_artifact(args.decoders) if args.decoders else FrozenDecoders.random_init(seed=0)
    torch.manual_seed(0)
    student = load_student(args.student)[0] if args.student else StudentEncoder().eval()
    full = make_deployable(actor, decoders)
    tmp = Path(tempfile.mkdtemp(prefix="onnx_latency_"))
    graphs = {"policy (actor + decoders + PD target)": (full, export_policy_onnx(full, tmp / "policy.onnx"))}
    actor_path = tmp / "actor.onnx"
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the legacy (dynamo=False) exporter's deprecation notice
        torch.onnx.export(actor, example_inputs(2), str(actor_path), input_names=["policy", "extero"],
                          output_names=["action_mean"], opset_version=17, dynamo=False,
                          dynamic_axes={"policy": {0: "N"}, "extero": {0: "N"}, "action_mean": {0: "N"}})
    graphs["actor only"] = (None, actor_path)
    variant = "depth + LiDAR" if student.cfg.use_depth and student.cfg.use_lidar else (
        "depth" if student.cfg.use_depth else "LiDAR")
    deploy_student = make_deployable_student(actor, student.as_onnx(), decoders)
    graphs[f"student ({variant} encoder + actor + decoders)"] = (
        deploy_student, export_policy_onnx(deploy_student, tmp / "student_policy.onnx"))

    def feed_of(module, batch):
        """(input names, tensors, output names) of a graph at ``batch``."""
        if module is None:
            return ("policy", "extero"), example_inputs(batch, seed=1), ("action_mean",)
        return module.input_names, module.example_inputs(batch, seed=1), module.output_names

    load_before = os.getloadavg()[0]
    rows = []
    for batch in args.batch:
        for name, (module, path) in graphs.items():
            names, tensors, outputs = feed_of(module, batch)
            feed = {k: v.numpy() for k, v in zip(names, tensors)}
            for threads in args.threads:
                sess = onnx_session(path, threads=threads)
                r = _time_calls(lambda: sess.run(list(outputs), feed), args.calls, args.warmup, args.repeats)
                rows.append({"graph": name, "runtime": f"onnxruntime {ort.__version__}", "threads": threads,
                             "batch": batch, **r})
            if module is None:
                continue
            torch.set_num_threads(args.threads[0])

            def eager():
                with torch.no_grad():
                    module(*tensors)

            r = _time_calls(eager, max(args.calls // 4, 100), args.warmup // 4, args.repeats)
            rows.append({"graph": name, "runtime": f"torch {torch.__version__} eager",
                         "threads": args.threads[0], "batch": batch, **r})

    print(f"ONNX policy latency per call on {args.label} ({platform.processor() or platform.machine()}); "
          f"budget at 100 Hz: 10,000 us")
    print_table(rows, [("graph", "graph", "s"), ("runtime", "runtime", "s"), ("threads", "threads", "d"),
                       ("batch", "batch", "d"), ("median_us", "median us", ".0f"), ("p90_us", "p90 us", ".0f"),
                       ("p99_us", "p99 us", ".0f"), ("min_us", "min us", ".0f")])
    write_json(Path(args.out), {
        "device": args.label,
        "machine": platform.machine(),
        "policy": args.checkpoint or "freshly initialised actor (paper-sized networks)",
        "decoders": args.decoders or "random decoders (TVAENetConfig sizes)",
        "student": args.student or "freshly initialised student (table S5 sizes)",
        "graph_bytes": {name: Path(path).stat().st_size for name, (_, path) in graphs.items()},
        "note": "one session.run per call, inputs prepared once; the CPU cores are shared with other processes",
        "load_average_1min_before": load_before,
        "load_average_1min_after": os.getloadavg()[0],
        "runs": rows,
    })
    return 0


if __name__ == "__main__":
    sys.exit(main())
