"""How many operators does one teacher iteration's learning side dispatch, and could the host's dispatch
alone explain the update's GPU time?

Counts the ATen operators of one PPO update (5 epochs x 5 mini-batches of PPO, then the same for the
estimator; table S4) and of one policy step of the rollout, with torch's profiler on the CPU, on the
fake env (``apt_warp.rl.fake_env``) with the paper networks. The count does not depend on the batch
size, so a small batch gives the GPU run's count. Leaf operators that are not views or allocations
each launch at least one kernel on CUDA; every operator costs host time. At a tiny batch the CPU's
time per operator is the dispatch cost of this machine (an upper bound for a faster host).

    python -m experiments.update_ops                       # both update loops
    python -m experiments.update_ops --loops sync-free --num-envs 8
"""

from __future__ import annotations

import argparse
import sys
import time

from experiments import require_positive, write_cpu_rows

# Operators that only make views, metadata or allocations: no kernel on CUDA.
NO_KERNEL = frozenset({
    "aten::view", "aten::_unsafe_view", "aten::as_strided", "aten::expand", "aten::t", "aten::transpose",
    "aten::reshape", "aten::unsqueeze", "aten::squeeze", "aten::permute", "aten::select", "aten::slice",
    "aten::detach", "aten::alias", "aten::empty", "aten::empty_strided", "aten::empty_like", "aten::resize_",
    "aten::lift_fresh", "aten::_reshape_alias", "aten::unbind", "aten::split", "aten::chunk", "aten::narrow",
    "aten::flatten", "aten::view_as", "aten::expand_as", "aten::numpy_T", "aten::result_type", "aten::is_nonzero",
    "aten::item", "aten::_local_scalar_dense", "aten::set_", "aten::squeeze_", "aten::unsqueeze_",
    "aten::_has_compatible_shallow_copy_type", "aten::is_same_size", "aten::contiguous", "aten::size",
    "aten::stride", "aten::dim",
})


def leaf_counts(prof) -> tuple[int, int]:
    """(leaf ATen operators that launch a kernel on CUDA, all leaf ATen operators) of a profile."""
    kernel = leaves = 0
    for ev in prof.events():
        if not ev.name.startswith("aten::"):
            continue
        if any(child.name.startswith("aten::") for child in ev.cpu_children):
            continue
        leaves += 1
        kernel += ev.name not in NO_KERNEL
    return kernel, leaves


def measure(num_envs: int, horizon: int, loop: str) -> dict:
    import torch
    from torch.profiler import ProfilerActivity, profile

    from apt_warp.rl.config import teacher_config
    from apt_warp.rl.fake_env import FakeAptEnv, FakeEnvConfig
    from apt_warp.rl.ppo import AptPPO

    cfg = teacher_config("paper", num_envs=num_envs, num_steps_per_env=horizon, sync_free_update=loop == "sync-free")
    env = FakeAptEnv(FakeEnvConfig(num_envs=num_envs, device="cpu"))
    torch.manual_seed(0)
    alg = AptPPO.construct_algorithm(env.get_observations(), env, {**cfg.train_cfg(), "multi_gpu": None}, "cpu")

    def rollout(profile_one_step: bool):
        obs = env.get_observations()
        counted = None
        with torch.inference_mode():
            for step in range(horizon):
                if profile_one_step and step == horizon // 2:
                    with profile(activities=[ProfilerActivity.CPU]) as p:
                        actions = alg.act(obs)
                    counted = leaf_counts(p)
                else:
                    actions = alg.act(obs)
                obs, rew, done, extras = env.step(actions)
                alg.process_env_step(obs, rew, done, extras)
            alg.compute_returns(obs)
        return counted

    rollout(False)
    alg.update()  # warm-up: lazy state (optimiser moments, normaliser) is made on the first call
    act_kernels, act_ops = rollout(True)
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        alg.update()
    upd_kernels, upd_ops = leaf_counts(prof)
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        alg.update_estimator()  # the same rollout: storage.clear() keeps the data
    est_kernels, est_ops = leaf_counts(prof)
    rollout(False)
    t0 = time.perf_counter()
    alg.update()
    update_s = time.perf_counter() - t0
    steps = cfg.num_learning_epochs * cfg.num_mini_batches
    return {"update_loop": loop, "num_envs": num_envs, "samples": num_envs * horizon, "mini_batch_steps": steps,
            "update_kernel_ops": upd_kernels, "update_ops": upd_ops,
            "ppo_kernel_ops": upd_kernels - est_kernels, "estimator_kernel_ops": est_kernels,
            "ppo_kernel_ops_per_mini_batch": (upd_kernels - est_kernels) / steps,
            "estimator_kernel_ops_per_mini_batch": est_kernels / steps,
            "act_kernel_ops_per_step": act_kernels, "act_ops_per_step": act_ops,
            "rollout_kernel_ops": act_kernels * horizon,
            "update_cpu_s": update_s, "cpu_us_per_update_op": 1e6 * update_s / upd_ops}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--num-envs", type=int, default=8, help="small: the count is the same at any batch")
    p.add_argument("--horizon", type=int, default=50)  # S4
    p.add_argument("--loops", nargs="+", default=["rsl-rl", "sync-free"], choices=["rsl-rl", "sync-free"])
    p.add_argument("--out", default=None)
    args = p.parse_args()
    require_positive(p, num_envs=args.num_envs, horizon=args.horizon)
    import torch

    torch.set_num_threads(1)  # dispatch cost, not compute
    rows = [measure(args.num_envs, args.horizon, loop) for loop in args.loops]
    write_cpu_rows("update_ops", args, rows, [
        ("update_loop", "update loop", "s"), ("samples", "samples", "d"),
        ("update_kernel_ops", "update: kernel ops", "d"), ("update_ops", "all ops", "d"),
        ("ppo_kernel_ops_per_mini_batch", "PPO / mini-batch", ".0f"),
        ("estimator_kernel_ops_per_mini_batch", "estimator / mini-batch", ".0f"),
        ("act_kernel_ops_per_step", "act: kernel ops / step", "d"),
        ("update_cpu_s", "update CPU [s]", ".3f"), ("cpu_us_per_update_op", "CPU us / op", ".1f")],
        note="leaf ATen operators; 'kernel ops' leaves out views and allocations (no kernel on CUDA)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
