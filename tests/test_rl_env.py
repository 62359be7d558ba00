"""The teacher learning side on the real AptEnv (CPU, flat-plane preset, 4 worlds as in test_env.py)."""

import torch

from apt_warp.rl.checkpoint import read_checkpoint
from apt_warp.rl.fake_env import tiny_teacher_config
from apt_warp.rl.runner import AptRunner, CurriculumSchedule

torch.set_num_threads(1)
N = 4  # same world count as tests/test_env.py: the Warp kernels are shared, not re-specialised


def test_one_iteration_on_apt_env_stores_true_observations_and_checkpoints(tmp_path):
    from apt_warp.env import AptEnv, EnvConfig
    from apt_warp.rl.ppo import AptPPO

    env = AptEnv(EnvConfig.preset("default", num_envs=N, seed=4))
    cfg = tiny_teacher_config(num_envs=N, num_steps_per_env=6)
    torch.manual_seed(0)
    runner = AptRunner(env, cfg.train_cfg(), log_dir=str(tmp_path),
                       curriculum=CurriculumSchedule(cfg.curriculum, cfg.flat_iterations), teacher_cfg=cfg.to_dict())
    seen, act = [], AptPPO.act

    def recording_act(self, obs):
        seen.append(obs["policy"].clone())
        return act(self, obs)

    runner.alg.act = recording_act.__get__(runner.alg)
    runner.learn(1)
    stored = runner.alg.storage.observations["policy"]
    assert len(seen) == 6 and all(torch.equal(stored[t], seen[t]) for t in range(6))
    assert not torch.equal(seen[0], seen[-1])  # the robots moved: a real rollout
    assert env.training_iteration == 1
    ck = read_checkpoint(tmp_path / "model_0.pt")
    assert ck["iteration"] == 1 and ck["env_state"]["training_iteration"] == 1
    assert torch.equal(ck["env_state"]["generator"], env.gen.get_state())
    assert ck["actor_state_dict"]["estimator_normalizer.count"].item() == N * 6
