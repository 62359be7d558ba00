#!/usr/bin/env python3
"""Per-call latency of the deployable ONNX policy on the CPU (onnxruntime), as the robot runs it.

The paper ran its actor with ONNXRuntime on the robot's CPU at 100 Hz (a 10 ms budget). This
exports :class:`apt_warp.export.onnx_policy.DeployablePolicy` (paper-sized networks: actor MLP
512-256-128, extero encoder 128-64-32, estimator 256-128, both TVAE decoders) and, for comparison,
the actor alone, then times ``session.run`` one call at a time (batch 1 unless ``--batch``) with 1
and 2 intra-op threads, and the same module in eager PyTorch; of ``--repeats`` blocks of calls the
one with the lowest median is kept (the cores are shared). Prints a table, writes JSON.

    python bench/onnx_latency.py --label "CPU, 2 cores"
    python bench/onnx_latency.py --checkpoint artifacts/teacher --decoders artifacts/tvae/apt_module.pt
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

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.common import RESULTS_DIR, print_table, write_json  # noqa: E402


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
        OUTPUT_NAMES,
        example_inputs,
        export_policy_onnx,
        make_deployable,
        onnx_session,
    )
    from apt_warp.export.policy_io import load_actor, stub_actor
    from apt_warp.tvae.frozen import FrozenDecoders

    actor = load_actor(args.checkpoint)[0] if args.checkpoint else stub_actor(0)
    decoders = FrozenDecoders.from_artifact(args.decoders) if args.decoders else FrozenDecoders.random_init(seed=0)
    full = make_deployable(actor, decoders)
    tmp = Path(tempfile.mkdtemp(prefix="onnx_latency_"))
    graphs = {"policy (actor + decoders + PD target)": (export_policy_onnx(full, tmp / "policy.onnx"), OUTPUT_NAMES)}
    actor_path = tmp / "actor.onnx"
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the legacy (dynamo=False) exporter's deprecation notice
        torch.onnx.export(actor, example_inputs(2), str(actor_path), input_names=["policy", "extero"],
                          output_names=["action_mean"], opset_version=17, dynamo=False,
                          dynamic_axes={"policy": {0: "N"}, "extero": {0: "N"}, "action_mean": {0: "N"}})
    graphs["actor only"] = (actor_path, ("action_mean",))

    load_before = os.getloadavg()[0]
    rows = []
    for batch in args.batch:
        policy, extero = example_inputs(batch, seed=1)
        feed = {"policy": policy.numpy(), "extero": extero.numpy()}
        for name, (path, outputs) in graphs.items():
            for threads in args.threads:
                sess = onnx_session(path, threads=threads)
                r = _time_calls(lambda: sess.run(list(outputs), feed), args.calls, args.warmup, args.repeats)
                rows.append({"graph": name, "runtime": f"onnxruntime {ort.__version__}", "threads": threads,
                             "batch": batch, **r})
        for threads in args.threads[:1]:
            torch.set_num_threads(threads)

            def eager():
                with torch.no_grad():
                    full(policy, extero)

            r = _time_calls(eager, max(args.calls // 4, 100), args.warmup // 4, args.repeats)
            rows.append({"graph": "policy (actor + decoders + PD target)", "runtime": f"torch {torch.__version__} eager",
                         "threads": threads, "batch": batch, **r})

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
        "graph_bytes": {name: Path(path).stat().st_size for name, (path, _) in graphs.items()},
        "note": "one session.run per call, inputs prepared once; the CPU cores are shared with other processes",
        "load_average_1min_before": load_before,
        "load_average_1min_after": os.getloadavg()[0],
        "runs": rows,
    })
    return 0


if __name__ == "__main__":
    sys.exit(main())
