"""Where does a CUDA-graph capture of the teacher's update or rollout steps break? (GPU only)

On an NVIDIA H100 (2026-12-23) the first capture of ``PPOMiniBatchStep`` failed with
``cudaErrorStreamCaptureInvalidated`` ("operation failed due to a previous error during capture"): some
call before the failing one invalidated the capture without raising, so the message does not say which.
The failed capture also leaves the CUDA generator in capture mode, so every later capture in that process
failed with "Offset increment outside graph capture". This probe therefore runs each case in a process of
its own, on the fake env at the bench's size (``bench/teacher_update.py``: 4096 envs x 50 steps, paper
networks), and bisects:

* ``minimal``: a bare MLP + a Gaussian sample (mu + N(0, 1)) + backward + clip + fused capturable Adam,
  no APT code; ``minimal_torch_normal``: the same with ``torch.normal(mu, std)``;
* ``actor_forward``: ``AptActor`` forward with a sampled action, no gradient;
* ``ppo_eager``: the sync-free update without graphs, whose first-update losses the graphed cases should
  give (the same rollout and mini-batch order);
* ``ppo_no_clip_no_opt``, ``ppo_no_opt``, ``ppo``: the PPO mini-batch step up to backward, up to the
  gradient clipping, and whole;
* ``ppo_thread_local``, ``ppo_relaxed``, ``rollout_thread_local``: under the other capture error modes
  (``--set teacher.graph_capture_mode=...``; a culprit on another thread only breaks the global mode);
* ``ppo_nogc``: the whole step with Python's garbage collector off during the capture;
* ``estimator``: the estimator step graphed (PPO eager); ``rollout``: the graphed rollout (update eager).

During every capture a dispatcher mode asks the driver (``cuStreamIsCapturing``) after each torch op
whether the capture is still valid, and records the first op (and its Python stack) after which it is
not, the ops just before it, the threads that dispatched ops, and any garbage collection.

Result (H100, torch 2.11.0+cu130, 2026-12-23, ``experiments/results/graph_capture_probe_h100.json``):
every capture that sampled an action was invalidated right after ``aten.normal.Tensor_Tensor``;
the estimator step, which samples nothing, captured and matched the eager losses. torch.normal with a
tensor std checks ``min(std) >= 0`` on the host inside its kernel, where no dispatcher mode sees it.
``AptGaussianDistribution.sample`` now draws mu + sigma * randn instead (the same numbers).

    python -m experiments.graph_capture_probe [--jobs 5] [--num-envs 4096]
    -> experiments/results/graph_capture_probe_<card>.json
"""

from __future__ import annotations

import argparse
import ctypes
import gc
import json
import os
import subprocess
import sys
import threading
import time
import traceback
from collections import deque
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

CASES = ("minimal", "minimal_torch_normal", "actor_forward", "ppo_eager", "ppo_no_clip_no_opt", "ppo_no_opt", "ppo", "ppo_thread_local",
         "ppo_relaxed", "ppo_nogc", "estimator", "rollout", "rollout_thread_local")
MODES = {"ppo_thread_local": "thread_local", "ppo_relaxed": "relaxed",  # TeacherConfig.graph_capture_mode;
         "rollout_thread_local": "thread_local"}  # the rest: torch's default, global
STATUS = {0: "none", 1: "active", 2: "invalidated"}  # CUstreamCaptureStatus
TAG = "PROBE_RESULT "


def _capture_status_fn():
    """``status(stream_handle) -> 0/1/2`` through the driver API (no CUDA Python wheel needed)."""
    lib = ctypes.CDLL("libcuda.so.1")
    fn = lib.cuStreamIsCapturing
    fn.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_int)]

    def status(handle: int) -> int:
        out = ctypes.c_int(-1)
        rc = fn(ctypes.c_void_p(handle), ctypes.byref(out))
        return out.value if rc == 0 else -rc
    return status


def _install_probe(report: dict, nogc: bool) -> None:
    """Wrap ``torch.cuda.graph`` (which ``apt_warp.rl.minibatch_step.capture_graph`` calls) with the
    invalidation tracer and, for ``ppo_nogc``, the collector off."""
    import torch
    from torch.utils._python_dispatch import TorchDispatchMode

    status = _capture_status_fn()
    real_graph = torch.cuda.graph

    class Tracer(TorchDispatchMode):
        def __init__(self, record: dict):
            super().__init__()
            self.record, self.recent, self.ops = record, deque(maxlen=12), 0
            self.threads: set[str] = set()

        def _check(self, where: str, name: str) -> None:
            if self.record.get("first_invalid") is None:
                s = status(torch.cuda.current_stream().cuda_stream)
                if s not in (0, 1):
                    self.record["first_invalid"] = {
                        "when": where, "op": name, "ops_before": self.ops, "status": STATUS.get(s, s),
                        "thread": threading.current_thread().name, "recent_ops": list(self.recent),
                        "stack": traceback.format_stack(limit=14)[:-2]}

        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            name = str(func)
            self.threads.add(threading.current_thread().name)
            self._check("before", name)
            try:
                out = func(*args, **(kwargs or {}))
            except Exception:
                self._check("raised by", name)
                raise
            self.ops += 1
            self.recent.append(name)
            self._check("after", name)
            return out

    class ProbedGraph:
        def __init__(self, cuda_graph, **kw):
            self.inner = real_graph(cuda_graph, **kw)
            self.record: dict = {"mode": kw.get("capture_error_mode", "global"), "gc_runs": 0}
            report.setdefault("captures", []).append(self.record)

        def _gc(self, phase, info):
            if phase == "start":
                self.record["gc_runs"] += 1

        def __enter__(self):
            self.inner.__enter__()
            if nogc:
                gc.disable()
            gc.callbacks.append(self._gc)
            self.tracer = Tracer(self.record)
            self.tracer.__enter__()
            return self

        def __exit__(self, *exc):
            self.tracer.__exit__(*exc)
            gc.callbacks.remove(self._gc)
            if nogc:
                gc.enable()
            end = status(torch.cuda.current_stream().cuda_stream)
            self.record.update(ops=self.tracer.ops, threads=sorted(self.tracer.threads),
                               status_at_end=STATUS.get(end, end))
            return self.inner.__exit__(*exc)

    torch.cuda.graph = ProbedGraph


def _build(num_envs: int, horizon: int, graphed_update: bool, graphed_rollout: bool, sync_free: bool,
           mode: str = "global", device: str = "cuda"):
    import torch

    from apt_warp.rl.config import teacher_config
    from apt_warp.rl.fake_env import FakeAptEnv, FakeEnvConfig
    from apt_warp.rl.ppo import AptPPO

    cfg = teacher_config("paper", num_envs=num_envs, num_steps_per_env=horizon, sync_free_update=sync_free,
                         graphed_update=graphed_update, graphed_rollout=graphed_rollout, graph_capture_mode=mode)
    env = FakeAptEnv(FakeEnvConfig(num_envs=num_envs, device=device))
    torch.manual_seed(0)
    alg = AptPPO.construct_algorithm(env.get_observations(), env, {**cfg.train_cfg(), "multi_gpu": None}, device)
    return alg, env


def _rollout(alg, env, horizon: int) -> None:
    import torch

    obs = env.get_observations()
    with torch.inference_mode():
        for _ in range(horizon):
            actions = alg.act(obs)
            obs, rew, done, extras = env.step(actions)
            alg.process_env_step(obs, rew, done, extras)
        alg.compute_returns(obs)


def _minimal(torch_normal: bool = False) -> None:
    import torch
    import torch.nn as nn

    from apt_warp.rl.minibatch_step import capture_graph

    net = nn.Sequential(nn.Linear(64, 128), nn.ReLU(), nn.Linear(128, 8)).cuda()
    opt = torch.optim.Adam(net.parameters(), lr=torch.tensor(1e-3, device="cuda"), fused=True, capturable=True)
    x = torch.randn(4096, 64, device="cuda")

    def body() -> None:
        mu = net(x)
        with torch.no_grad():  # torch.normal(Tensor, Tensor) checks its std on the host
            a = torch.normal(mu, torch.ones_like(mu)) if torch_normal else torch.randn_like(mu).add_(mu)
        loss = (mu - a).square().mean()
        loss.backward()
        nn.utils.clip_grad_norm_(net.parameters(), 1.0)
        opt.step()

    def warm_up() -> None:
        for _ in range(3):
            opt.zero_grad(set_to_none=True)
            body()

    opt.zero_grad(set_to_none=True)
    g = capture_graph(body, warm_up, "minimal", "graphed_update")
    g.replay()
    torch.cuda.synchronize()


def _actor_forward(num_envs: int, horizon: int) -> None:
    import torch
    from tensordict import TensorDict

    from apt_warp.rl.minibatch_step import capture_graph

    alg, env = _build(num_envs, horizon, False, False, True)
    src = env.get_observations()
    obs = TensorDict({k: v.clone() for k, v in src.items()}, batch_size=src.batch_size)

    def body() -> None:
        with torch.no_grad():
            alg.actor(obs, stochastic_output=True)

    g = capture_graph(body, lambda: [body() for _ in range(3)], "the actor's forward", "graphed_rollout")
    g.replay()
    torch.cuda.synchronize()


def run_case(case: str, num_envs: int, horizon: int, device: str = "cuda") -> dict:
    """One case; on ``device="cpu"`` (the probe's own test) the same steps without any capture."""
    import torch
    import torch.nn as nn

    report: dict = {"case": case, "torch": torch.__version__, "cuda": torch.version.cuda}
    cuda = device != "cpu"
    if cuda:
        _install_probe(report, case == "ppo_nogc")
    elif case in ("minimal", "minimal_torch_normal", "actor_forward"):
        return {**report, "ok": None, "skipped": "captures only"}
    t0 = time.perf_counter()
    try:
        if case in ("minimal", "minimal_torch_normal"):
            _minimal(torch_normal=case == "minimal_torch_normal")
        elif case == "actor_forward":
            _actor_forward(num_envs, horizon)
        else:
            from apt_warp.rl.minibatch_step import EstimatorMiniBatchStep, PPOMiniBatchStep

            rollout = case.startswith("rollout")
            alg, env = _build(num_envs, horizon, cuda and not rollout and case != "ppo_eager", cuda and rollout, True,
                              MODES.get(case, "global"), device)
            if case.startswith("ppo"):  # the estimator's epochs eager: only the PPO step is captured
                alg.estimator_step = EstimatorMiniBatchStep(alg, graphed=False)
            if case == "estimator":
                alg.minibatch_step = PPOMiniBatchStep(alg, graphed=False)
            if case in ("ppo_no_opt", "ppo_no_clip_no_opt"):
                alg.optimizer.step = lambda *a, **k: None
            if case == "ppo_no_clip_no_opt":
                nn.utils.clip_grad_norm_ = lambda *a, **k: torch.zeros((), device=device)
            report["losses"] = []  # per update: the first one's compare with ppo_eager's (same rollout and
            for _ in range(2):  # permutation); the second update replays what the first captured
                _rollout(alg, env, horizon)
                losses = alg.update()
                report["losses"].append({k: losses[k] for k in ("value", "surrogate", "estimator") if k in losses})
        if cuda:
            torch.cuda.synchronize()
        report["ok"] = True
    except Exception as e:  # the point of the probe: report it
        report.update(ok=False, error=f"{type(e).__name__}: {e}"[:1500],
                      traceback=traceback.format_exc(limit=12)[-4000:])
    report["wall_s"] = time.perf_counter() - t0
    return report


def _spawn(case: str, args) -> dict:
    cmd = [sys.executable, "-m", "experiments.graph_capture_probe", "--case", case, "--num-envs", str(args.num_envs),
           "--horizon", str(args.horizon), "--device", args.device]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=args.case_timeout, env=os.environ.copy())
    for line in p.stdout.splitlines():
        if line.startswith(TAG):
            return json.loads(line[len(TAG):])
    return {"case": case, "ok": False, "error": f"no result (exit {p.returncode})", "stderr_tail": p.stderr[-3000:]}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--case", choices=CASES, help="run one case in this process (what the parent spawns)")
    p.add_argument("--cases", nargs="+", choices=CASES, default=list(CASES))
    p.add_argument("--num-envs", type=int, default=4096)
    p.add_argument("--horizon", type=int, default=50)
    p.add_argument("--jobs", type=int, default=6, help="cases at once (each its own process on the one GPU)")
    p.add_argument("--case-timeout", type=int, default=240)
    p.add_argument("--device", default="cuda", choices=["cuda", "cpu"],
                   help="cpu: the probe's plumbing without captures (its test)")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    import torch

    if args.device == "cuda" and not torch.cuda.is_available():
        print("graph_capture_probe needs a CUDA device (it captures CUDA graphs)", file=sys.stderr)
        return 2
    if args.case:
        print(TAG + json.dumps(run_case(args.case, args.num_envs, args.horizon, args.device)), flush=True)
        return 0
    from bench.common import card_tag, device_name

    out = Path(args.out) if args.out else Path("experiments/results") / f"graph_capture_probe_{card_tag(args.device)}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    head = {"device": device_name(args.device), "date": time.strftime("%Y-%m-%d"), "num_envs": args.num_envs,
            "horizon": args.horizon}
    done: dict[str, dict] = {}
    with ThreadPoolExecutor(args.jobs) as pool:  # the file is rewritten as each case ends (a timeout keeps those)
        for future in as_completed([pool.submit(_spawn, c, args) for c in args.cases]):
            r = future.result()
            done[r["case"]] = r
            out.write_text(json.dumps({**head, "cases": [done[c] for c in args.cases if c in done]}, indent=1))
            print(f"[probe] {r['case']}: {'ok' if r.get('ok') else r.get('error', '')[:120]}", flush=True)
    reports = [done[c] for c in args.cases]
    print(f"CUDA-graph capture probe on {device_name(args.device)}, {args.num_envs} envs x {args.horizon} steps")
    ref = next((r["losses"][0] for r in reports if r["case"] == "ppo_eager" and r.get("ok")), None)
    print(f"{'case':>20} | {'ok':>3} | 1st-update losses vs ppo_eager | first invalidating op (thread)"
          f"                     | error")
    for r in reports:
        first = next((c["first_invalid"] for c in r.get("captures", []) if c.get("first_invalid")), None)
        where = f"{first['when']} {first['op']} ({first['thread']})" if first else "-"
        if ref and r.get("losses"):
            r["first_update_rel_diff"] = max(abs(r["losses"][0][k] - v) / max(abs(v), 1e-12) for k, v in ref.items())
        diff = f"{r['first_update_rel_diff']:.1e}" if "first_update_rel_diff" in r else "-"
        print(f"{r['case']:>20} | {'yes' if r.get('ok') else 'no':>3} | {diff:>30} | {where[:50]:<50} | "
              f"{(r.get('error') or '')[:90]}")
    out.write_text(json.dumps({**head, "cases": reports}, indent=1))  # with the loss comparisons
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
