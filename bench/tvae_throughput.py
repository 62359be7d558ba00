#!/usr/bin/env python3
"""TVAE training throughput: samples/s of an encoder step and of a decoder step on ``--device``.

Times the real training functions (:func:`encoder_epoch`, :func:`decoder_epoch`) on a synthetic
dataset held on the device, and extrapolates to the paper dataset (5,560,286 windows per encoder
epoch, the same number split over the two decoders). Prints a table, writes JSON.

    python -m bench.tvae_throughput --device cpu --label "CPU, 2 cores"
    python -m bench.tvae_throughput --device cuda --label "H100" --steps 300
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from dataclasses import replace
from pathlib import Path

PAPER_WINDOWS = 5_560_286  # paper: 5,560,286 steps at 100 Hz; with wrap, one window per row


def _sync(device):
    import torch

    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _best(args, batch_size: int, device, fn) -> float:
    """Best samples/s over ``args.repeats`` timed runs of ``fn`` (``args.steps`` steps each)."""
    best = 0.0
    for _ in range(args.repeats):
        _sync(device)
        t = time.perf_counter()
        fn()
        _sync(device)
        best = max(best, args.steps * batch_size / (time.perf_counter() - t))
    return best


def graphed_call(frozen, z, gait, repeats: int) -> dict:
    """The same decoder call replayed as a CUDA graph through ``apt_warp.graphs.StepGraphs`` (as the env's
    pre-physics segment is), on a side stream (capture cannot use the legacy default stream)."""
    import torch

    from apt_warp.graphs import StepGraphs

    device = z.device
    out = torch.zeros(z.shape[0], frozen.cfg.torque_dim, device=device)
    graphs = StepGraphs(True, device)
    call = lambda: out.copy_(frozen(z, gait))  # noqa: E731
    best = float("inf")
    with torch.cuda.stream(torch.cuda.Stream(device)), torch.inference_mode():
        for _ in range(3):  # two plain calls, then the capture
            graphs.run("decoders", call)
        for _ in range(repeats):
            torch.cuda.synchronize(device)
            t = time.perf_counter()
            for _ in range(20):
                graphs.run("decoders", call)
            torch.cuda.synchronize(device)
            best = min(best, (time.perf_counter() - t) / 20)
        diff = float((out - frozen(z, gait)).abs().max())
    return {"graphed_ms_per_call": 1e3 * best, "graphed_max_abs_diff_Nm": diff, "graph_failure": graphs.failure,
            "graph_captured": graphs.captured == ["decoders"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--batch-size", type=int, nargs="+", default=[500])
    ap.add_argument("--steps", type=int, default=40, help="timed optimiser steps per measurement")
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=3, help="timed repeats; the best is reported (shared CPUs are noisy)")
    ap.add_argument("--envs", type=int, nargs="+", default=[64, 1024, 4096], help="env counts for the FrozenDecoders timing")
    ap.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's choice)")
    ap.add_argument("--budget-min", type=float, default=8.0, help="wall budget for the epoch estimate [min]")
    ap.add_argument("--label", default=None, help="device label stored in the JSON (e.g. 'CPU, 2 cores')")
    ap.add_argument("--out", default=None, help="JSON path (default bench/results/tvae_throughput_<device>.json)")
    args = ap.parse_args(argv)

    import torch

    from apt_warp.tvae.config import TVAENetConfig, TVAETrainConfig
    from apt_warp.tvae.data import to_tensors, window_rows
    from apt_warp.tvae.model import TVAE, TorqueDecoder, num_parameters
    from apt_warp.tvae.synthetic import make_synthetic_motion
    from apt_warp.tvae.trainer import LatentTargets, Windows, decoder_epoch, encoder_epoch

    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    torch.manual_seed(0)
    data = to_tensors(make_synthetic_motion(trajectories_per_gait=400, seed=0), device)
    rows, traj = window_rows(data.start, data.length, 3, True)
    windows = Windows(rows, traj)
    net = TVAENetConfig()
    results = []
    for bs in args.batch_size:
        cfg = replace(TVAETrainConfig(), batch_size=bs, log_every_steps=10**9)
        need = (args.steps + args.warmup) * bs
        reps = max(1, -(-need // len(windows)))
        big = Windows(windows.rows.repeat(reps, 1), windows.traj.repeat(reps))
        gen = torch.Generator(device=device).manual_seed(0)

        model = TVAE(net).to(device)
        opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
        encoder_epoch(model, opt, data, big, replace(cfg, steps_per_epoch=args.warmup), gen)
        enc_sps = _best(args, bs, device, lambda: encoder_epoch(model, opt, data, big, replace(cfg, steps_per_epoch=args.steps), gen))

        dec = TorqueDecoder(net).to(device)
        dopt = torch.optim.Adam(dec.parameters(), lr=cfg.lr)
        n = len(big)
        targets = LatentTargets(torch.randn(n, net.latent_dim, device=device), torch.zeros(n, net.latent_dim, device=device) - 2,
                                data.torques[big.rows[:, 0]])
        decoder_epoch(dec, dopt, targets, replace(cfg, steps_per_epoch=args.warmup), gen)
        dec_sps = _best(args, bs, device, lambda: decoder_epoch(dec, dopt, targets, replace(cfg, steps_per_epoch=args.steps), gen))

        enc_epoch_s = PAPER_WINDOWS / enc_sps
        dec_epoch_s = PAPER_WINDOWS / dec_sps  # both decoders together see every window once
        budget = args.budget_min * 60.0
        results.append({
            "batch_size": bs,
            "encoder_samples_per_s": enc_sps,
            "decoder_samples_per_s": dec_sps,
            "paper_epoch_s": {"encoder": enc_epoch_s, "both_decoders": dec_epoch_s},
            f"paper_epochs_in_{args.budget_min:g}_min": budget / (enc_epoch_s + dec_epoch_s),
        })

    from apt_warp.tvae.frozen import FrozenDecoders

    frozen = FrozenDecoders.random_init(device, seed=0)
    inference = []
    for n in args.envs:
        z = torch.randn(n, net.latent_dim, device=device)
        gait = torch.randint(0, 2, (n,), device=device)
        with torch.inference_mode():
            for _ in range(3):
                frozen(z, gait)
            best = float("inf")
            for _ in range(args.repeats):
                _sync(device)
                t = time.perf_counter()
                for _ in range(20):
                    frozen(z, gait)
                _sync(device)
                best = min(best, (time.perf_counter() - t) / 20)
        row = {"num_envs": n, "ms_per_call": 1e3 * best, "env_steps_per_s": n / best}
        if device.type == "cuda":
            row.update(graphed_call(frozen, z, gait, args.repeats))
        inference.append(row)

    label = args.label or str(device)
    print(f"TVAE training throughput on {label} (torch {torch.__version__}, {torch.get_num_threads()} CPU threads)")
    print(f"params: TVAE (encoder + recon head) {num_parameters(TVAE(net))}, decoder {num_parameters(TorqueDecoder(net))}")
    print(f"{'batch':>6} {'encoder samples/s':>18} {'decoder samples/s':>18} {'paper enc epoch s':>18} "
          f"{'paper dec epochs s':>19} {'epochs in ' + format(args.budget_min, 'g') + ' min':>15}")
    for r in results:
        print(f"{r['batch_size']:>6} {r['encoder_samples_per_s']:>18.0f} {r['decoder_samples_per_s']:>18.0f} "
              f"{r['paper_epoch_s']['encoder']:>18.1f} {r['paper_epoch_s']['both_decoders']:>19.1f} "
              f"{r[f'paper_epochs_in_{args.budget_min:g}_min']:>15.2f}")
    print("FrozenDecoders forward (both gaits, one call per policy step):")
    for r in inference:
        line = f"  {r['num_envs']:>6} envs: {r['ms_per_call']:8.3f} ms/call, {r['env_steps_per_s']:12.0f} env-steps/s"
        if "graphed_ms_per_call" in r:
            line += (f"; as a CUDA graph {r['graphed_ms_per_call']:.3f} ms/call (max |diff| "
                     f"{r['graphed_max_abs_diff_Nm']:.1e} N m)" if r["graph_failure"] is None
                     else f"; CUDA graph failed: {r['graph_failure']}")
        print(line)
    out = Path(args.out or Path(__file__).parent / "results" / f"tvae_throughput_{device.type}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "label": label, "device": str(device), "torch": torch.__version__, "threads": torch.get_num_threads(),
        "machine": platform.processor() or platform.machine(), "steps": args.steps, "warmup": args.warmup,
        "repeats": args.repeats, "statistic": "best of repeats",
        "net_config": net.__dict__, "paper_windows": PAPER_WINDOWS, "results": results,
        "frozen_decoders_inference": inference,
    }
    if device.type == "cuda":
        payload["gpu"] = torch.cuda.get_device_name(device)
    out.write_text(json.dumps(payload, indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
