"""One rank of the 2-process gloo test (tests/test_rl_distributed.py); run under torchrun."""

import os
import sys

import torch

from apt_warp.rl.fake_env import FakeAptEnv, FakeEnvConfig, tiny_teacher_config
from apt_warp.rl.runner import AptRunner


def main(out_dir: str) -> None:
    torch.set_num_threads(1)
    rank = int(os.environ["RANK"])
    torch.manual_seed(100 + rank)  # different initial weights per rank: the broadcast must align them
    cfg = tiny_teacher_config()
    env = FakeAptEnv(FakeEnvConfig(num_envs=cfg.num_envs, seed=rank))  # different rollouts per rank
    runner = AptRunner(env, cfg.train_cfg(), log_dir=None, device="cpu")
    before = {k: v.clone() for k, v in runner.alg._raw_actor.state_dict().items()}
    runner.learn(1)
    torch.save({"before": before, "actor": runner.alg._raw_actor.state_dict(),
                "critic": runner.alg._raw_critic.state_dict(), "world": runner.gpu_world_size},
               os.path.join(out_dir, f"rank{rank}.pt"))


if __name__ == "__main__":
    main(sys.argv[1])
