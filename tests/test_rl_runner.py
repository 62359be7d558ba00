"""AptRunner on the fake env: one iteration end to end, exact resume, checkpoint errors, schedules."""

import glob

import pytest
import torch

from apt_warp.rl.checkpoint import FORMAT, CheckpointError, read_checkpoint
from apt_warp.rl.fake_env import FakeAptEnv, FakeEnvConfig, tiny_teacher_config
from apt_warp.rl.runner import AptLogger, AptRunner, CurriculumSchedule

torch.set_num_threads(1)


def _runner(log_dir, cfg=None, seed=0, curriculum=None, env_seed=0, episode_length=40, fail_prob=0.01):
    cfg = cfg or tiny_teacher_config()
    torch.manual_seed(seed)
    env = FakeAptEnv(FakeEnvConfig(num_envs=cfg.num_envs, seed=env_seed, episode_length=episode_length,
                                   fail_prob=fail_prob))
    sched = curriculum or CurriculumSchedule(cfg.curriculum, cfg.flat_iterations, cfg.num_flat_levels)
    runner = AptRunner(env, cfg.train_cfg(), log_dir=str(log_dir) if log_dir else None, curriculum=sched,
                       teacher_cfg=cfg.to_dict())
    return runner, env


def _state(runner):
    alg = runner.alg
    return {
        "actor": {k: v.clone() for k, v in alg._raw_actor.state_dict().items()},
        "critic": {k: v.clone() for k, v in alg._raw_critic.state_dict().items()},
        "adam": [s["exp_avg"].clone() for s in alg.optimizer.state_dict()["state"].values()],
        "est_adam": [s["exp_avg"].clone() for s in alg.estimator_optimizer.state_dict()["state"].values()],
        "lr": alg.learning_rate,
        "env": runner.env.state_dict(),
    }


def _assert_same(a, b):
    for k in a["actor"]:
        assert torch.equal(a["actor"][k], b["actor"][k]), f"actor.{k}"
    for k in a["critic"]:
        assert torch.equal(a["critic"][k], b["critic"][k]), f"critic.{k}"
    assert all(torch.equal(x, y) for x, y in zip(a["adam"], b["adam"])) and len(a["adam"]) == len(b["adam"])
    assert all(torch.equal(x, y) for x, y in zip(a["est_adam"], b["est_adam"]))
    assert a["lr"] == b["lr"]
    for k, v in a["env"].items():
        w = b["env"][k]
        if isinstance(v, dict):
            assert all(torch.equal(v[j], w[j]) for j in v), k
        else:
            assert torch.equal(v, w) if isinstance(v, torch.Tensor) else v == w, k


def test_one_iteration_runs_end_to_end_and_writes_a_full_checkpoint(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    runner, env = _runner(tmp_path, episode_length=5)  # episodes end inside the one rollout
    runner.learn(1)
    ck = read_checkpoint(tmp_path / "model_0.pt")
    assert ck["format"] == FORMAT and ck["iteration"] == 1
    assert set(ck["rng"]) >= {"torch", "numpy", "python"}
    assert torch.equal(ck["env_state"]["generator"], env.generator.get_state())
    assert ck["env_state"]["training_iteration"] == 1 and ck["env_state"]["curriculum_max_level"] == 1
    n = 8 * 8  # one rollout: envs x horizon
    assert ck["actor_state_dict"]["obs_normalizer.count"].item() == n
    assert ck["actor_state_dict"]["estimator_normalizer.count"].item() == n
    assert ck["critic_state_dict"]["obs_normalizer.count"].item() == n
    assert "estimator_optimizer_state_dict" in ck and ck["teacher_cfg"]["num_envs"] == 8
    assert ck["train_cfg"]["algorithm"]["class_name"] == "apt_warp.rl.ppo:AptPPO"

    acc = EventAccumulator(glob.glob(str(tmp_path / "events.out.tfevents.*"))[0])
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    for tag in ("Loss/surrogate", "Loss/entropy_latent", "Loss/entropy_aux", "Loss/entropy_gait", "Loss/mean_reg_aux",
                "Loss/mean_reg_gait", "Loss/latent_kl", "Loss/estimator", "Loss/estimator_foot_contact_bce",
                "Loss/learning_rate", "Policy/mean_std", "Gait/bound_fraction", "Episode/rew_track"):
        assert tag in tags, tag


def test_training_iteration_and_curriculum_reach_the_env_every_iteration(tmp_path):
    runner, env = _runner(None, curriculum=CurriculumSchedule("staged", flat_iterations=2, num_flat_levels=2))
    runner.learn(3)
    assert env.iteration_calls == [0, 1, 2, 3]  # before each rollout (and after the last update)
    assert env.curriculum_calls == [1, None]  # flat levels 0..1 for iterations 0, 1; full from 2
    assert runner.completed_iterations == 3
    sched = CurriculumSchedule("flat", 5, 2)
    assert [sched.max_level(i) for i in (0, 10)] == [1, 1] and CurriculumSchedule("full").max_level(0) is None


def test_curriculum_without_the_env_knob():
    class NoKnob:
        curriculum = object()  # a terrain curriculum the runner cannot cap

    class FlatPlane:
        curriculum = None

    CurriculumSchedule("full").apply(NoKnob(), 0)  # nothing to do
    CurriculumSchedule("flat", 3).apply(FlatPlane(), 0)  # a plane is flat already
    with pytest.warns(RuntimeWarning, match="set_curriculum_max_level.*falls back"):
        CurriculumSchedule("staged", 3).apply(NoKnob(), 0)
    with pytest.raises(RuntimeError, match="set_curriculum_max_level"):
        CurriculumSchedule("flat", 3).apply(NoKnob(), 0)


def test_resume_continues_exactly_like_an_uninterrupted_run(tmp_path):
    full, env_full = _runner(tmp_path / "full")
    full.learn(4)
    ref = _state(full)

    half, _ = _runner(tmp_path / "half")
    half.learn(2)
    assert (tmp_path / "half" / "model_1.pt").is_file()
    # a fresh process: other seeds everywhere, so only the checkpoint can make it match
    resumed, env_resumed = _runner(tmp_path / "resumed", seed=123, env_seed=77)
    resumed.load(str(tmp_path / "half"))  # a run directory resolves to its latest model_<it>.pt
    assert resumed.completed_iterations == 2
    resumed.learn(2)
    _assert_same(ref, _state(resumed))
    assert env_resumed.iteration_calls == [2, 3, 4] and env_full.iteration_calls == [0, 1, 2, 3, 4]
    assert sorted(p.name for p in (tmp_path / "resumed").glob("model_*.pt")) == ["model_2.pt", "model_3.pt"]

    # control: without the checkpoint the same two iterations give different parameters
    other, _ = _runner(None, seed=123, env_seed=77)
    other.learn(2)
    assert not torch.equal(other.alg._raw_actor.mlp[0].weight, ref["actor"]["mlp.0.weight"])


def _episode_stats(runner):
    return [(r["iteration"], r.get("mean_episode_length"), r.get("mean_reward")) for r in runner.logger.summary.iterations]


def test_resume_continues_the_logged_episode_statistics(tmp_path):
    # episodes of 12 steps over rollouts of 8: at the resume after 2 iterations (16 steps) every episode
    # is 4 steps in, so a logger counting from zero would log episodes of 8 steps after the resume
    kw = {"episode_length": 12, "fail_prob": 0.0}
    full, _ = _runner(tmp_path / "full", **kw)
    full.learn(4)
    half, _ = _runner(tmp_path / "half", **kw)
    half.learn(2)
    resumed, _ = _runner(tmp_path / "resumed", seed=5, env_seed=6, **kw)
    resumed.load(str(tmp_path / "half"))
    resumed.learn(2)
    after = _episode_stats(resumed)
    assert [it for it, _, _ in after] == [2, 3]
    assert after == _episode_stats(full)[2:]
    lengths = [length for _, length, _ in after]
    assert all(length == 12.0 for length in lengths), lengths  # no failures: every episode times out at 12

    # a checkpoint from before the logger state was saved still continues the running episodes' lengths
    ck = read_checkpoint(tmp_path / "half" / "model_1.pt")
    del ck["logger_state"]
    torch.save(ck, tmp_path / "old.pt")
    old, _ = _runner(None, seed=5, env_seed=6, **kw)
    old.load(str(tmp_path / "old.pt"))
    assert torch.equal(old.logger.cur_episode_length, torch.full((8,), 4.0))


def test_corrupt_or_foreign_checkpoints_give_clear_errors(tmp_path):
    runner, _ = _runner(tmp_path / "run")
    runner.learn(1)
    good = (tmp_path / "run" / "model_0.pt").read_bytes()
    fresh, _ = _runner(None)
    before = {k: v.clone() for k, v in fresh.alg._raw_actor.state_dict().items()}

    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(good[: len(good) // 2])
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"\x00not a checkpoint" * 100)
    empty = tmp_path / "empty.pt"
    empty.write_bytes(b"")
    for bad in (truncated, garbage, empty):
        with pytest.raises(CheckpointError, match="corrupt or truncated") as e:
            fresh.load(str(bad))
        assert str(bad) in str(e.value)
    with pytest.raises(CheckpointError, match="checkpoint not found"):
        fresh.load(str(tmp_path / "missing.pt"))
    foreign = tmp_path / "tvae.pt"
    torch.save({"format": "apt_warp.tvae/1"}, foreign)
    with pytest.raises(CheckpointError, match="not a teacher checkpoint"):
        fresh.load(str(foreign))

    # mismatched: other network sizes / other number of envs
    wide, _ = _runner(None, cfg=tiny_teacher_config(actor_hidden_dims=(48, 16)))
    with pytest.raises(CheckpointError, match=r"actor\.mlp\.0\.weight: checkpoint \[32, 203\], this model \[48, 203\]"):
        wide.load(str(tmp_path / "run" / "model_0.pt"))
    more, _ = _runner(None, cfg=tiny_teacher_config(num_envs=16))
    with pytest.raises(CheckpointError, match="num_envs: checkpoint 8, this run 16"):
        more.load(str(tmp_path / "run" / "model_0.pt"))
    # nothing was changed by the failed loads
    after = fresh.alg._raw_actor.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before) and fresh.completed_iterations == 0


def test_logger_logs_env_log_next_to_episode_sums():
    seen = []

    class Probe(AptLogger):
        def __init__(self):
            self.writer = object()
            self.ep_extras = seen
            self.cur_reward_sum = torch.zeros(2)
            self.cur_episode_length = torch.zeros(2)
            self.rewbuffer, self.lenbuffer = [], []

    Probe().process_env_step(torch.zeros(2), torch.zeros(2), {"episode": {"rew_a": 1.0}, "log": {"gait/x": 2.0}})
    assert seen == [{"rew_a": 1.0, "gait/x": 2.0}]


def test_logger_stop_closes_the_tensorboard_writer(tmp_path):
    """rsl-rl's stop leaves a ``SummaryWriter``'s thread writing into the run directory (it raced the clean-up
    of a temporary one); the stop must end it, with the last scalar in the file."""
    import threading

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    threads = set(threading.enumerate())
    logger = AptLogger(log_dir=str(tmp_path), cfg=tiny_teacher_config().train_cfg(), env_cfg={}, num_envs=2,
                       is_distributed=False, gpu_world_size=1, gpu_global_rank=0, device="cpu")
    logger.init_logging_writer()
    logger.writer.add_scalar("Probe/last", 7.5, 3)
    assert set(threading.enumerate()) - threads  # the writer's thread
    logger.stop_logging_writer()
    assert not set(threading.enumerate()) - threads
    events = EventAccumulator(str(tmp_path))
    events.Reload()
    assert [(e.step, e.value) for e in events.Scalars("Probe/last")] == [(3, 7.5)]


def test_rng_states_and_numpy_env_state_survive_a_checkpoint(tmp_path):
    import random

    import numpy as np

    from apt_warp.files import save_atomic
    from apt_warp.rl.checkpoint import capture_rng, from_plain, restore_rng, to_plain

    torch.manual_seed(3)
    np.random.seed(3)
    random.seed(3)
    state = {"rng": capture_rng("cpu"), "env": to_plain({"levels": np.arange(5), "n": np.int64(7), "cls": AptRunner})}
    save_atomic(state, tmp_path / "s.pt")
    expect = (torch.rand(3), np.random.rand(3), [random.random() for _ in range(3)])
    torch.manual_seed(99)
    np.random.seed(99)
    random.seed(99)
    loaded = torch.load(tmp_path / "s.pt", weights_only=True)
    restore_rng(loaded["rng"])
    got = (torch.rand(3), np.random.rand(3), [random.random() for _ in range(3)])
    assert torch.equal(expect[0], got[0]) and np.array_equal(expect[1], got[1]) and expect[2] == got[2]
    env = from_plain(loaded["env"])
    assert np.array_equal(env["levels"], np.arange(5)) and env["n"] == 7 and env["cls"] == "apt_warp.rl.runner:AptRunner"
