"""AptPPO on rsl-rl 5.5's PPO: the extra terms reach the PPO gradient exactly (a pin on rsl-rl's
``loss -= entropy_coef * actor.output_entropy.mean()``), the estimator learns from the rollout
storage, every term is logged."""

import math

import pytest
import torch

from apt_warp.layouts import ACTION
from apt_warp.rl.fake_env import FakeAptEnv, FakeEnvConfig, tiny_teacher_config
from apt_warp.rl.ppo import AptPPO

torch.set_num_threads(1)
LAT, AUX, GAIT = ACTION["latent"], ACTION["aux"], ACTION["gait_logit"]
BIG = dict(entropy_coef_latent=0.05, entropy_coef_aux=0.08, entropy_coef_gait=0.0,
           mean_reg_coef_aux=0.3, mean_reg_coef_gait=0.6, latent_kl_coef=0.2)
ZERO = {k: 0.0 for k in BIG}


def _alg(cfg, seed=0):
    env = FakeAptEnv(FakeEnvConfig(num_envs=cfg.num_envs, seed=seed))
    train_cfg = cfg.train_cfg()
    torch.manual_seed(seed)
    alg = AptPPO.construct_algorithm(env.get_observations(), env, {**train_cfg, "multi_gpu": None}, "cpu")
    return env, alg


def _rollout(env, alg, steps):
    obs = env.get_observations()
    with torch.inference_mode():
        for _ in range(steps):
            obs, rew, done, extras = env.step(alg.act(obs))
            alg.process_env_step(obs, rew, done, extras)
        alg.compute_returns(obs)


def _set_coefs(dist, c):
    dist.entropy_coefs = {"latent": c["entropy_coef_latent"], "aux": c["entropy_coef_aux"], "gait": c["entropy_coef_gait"]}
    dist.mean_reg_coefs = {"aux": c["mean_reg_coef_aux"], "gait": c["mean_reg_coef_gait"]}
    dist.latent_kl_coef = c["latent_kl_coef"]


@pytest.fixture
def float64():
    old = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    yield
    torch.set_default_dtype(old)


def test_extra_terms_reach_the_ppo_gradient_exactly(float64):
    """One SGD step (1 epoch, 1 mini-batch, lr 1, no clipping): the parameter change with the APT
    terms minus the change without them is -grad of the independently written extra loss."""
    cfg = tiny_teacher_config(num_learning_epochs=1, num_mini_batches=1, schedule="fixed", max_grad_norm=1e12)
    cfg_dict = cfg.train_cfg()
    cfg_dict["algorithm"]["optimizer"] = "sgd"
    cfg_dict["algorithm"]["learning_rate"] = 1.0
    env = FakeAptEnv(FakeEnvConfig(num_envs=cfg.num_envs))
    torch.manual_seed(0)
    alg = AptPPO.construct_algorithm(env.get_observations(), env, {**cfg_dict, "multi_gpu": None}, "cpu")
    _rollout(env, alg, cfg.num_steps_per_env)
    actor, critic = alg._raw_actor, alg._raw_critic
    start = {"a": {k: v.clone() for k, v in actor.state_dict().items()},
             "c": {k: v.clone() for k, v in critic.state_dict().items()}}

    def step(coefs):
        actor.load_state_dict(start["a"])
        critic.load_state_dict(start["c"])
        _set_coefs(alg.distribution, coefs)
        torch.manual_seed(1)
        alg.update()
        return ({n: p.detach().clone() for n, p in actor.named_parameters()},
                {n: p.detach().clone() for n, p in critic.named_parameters()})

    with_a, with_c = step(BIG)
    without_a, without_c = step(ZERO)

    # independent extra loss on the whole batch, at the starting parameters
    actor.load_state_dict(start["a"])
    obs = alg.storage.observations.flatten(0, 1)
    mu = actor(obs)  # deterministic output = the Gaussian mean
    s = actor.distribution.log_std_param
    half = 0.5 * math.log(2 * math.pi * math.e)
    lat_var = torch.exp(2 * s[LAT])
    extra = (-(BIG["entropy_coef_latent"] * (half + s[LAT]).sum() + BIG["entropy_coef_aux"] * (half + s[AUX]).sum())
             + BIG["mean_reg_coef_aux"] * (mu[:, AUX] ** 2).sum(1).mean()
             + BIG["mean_reg_coef_gait"] * (mu[:, GAIT] ** 2).sum(1).mean()
             + BIG["latent_kl_coef"] * (0.5 * (mu[:, LAT] ** 2 + lat_var - torch.log(lat_var) - 1)).sum(1).mean())
    names = [n for n, _ in actor.named_parameters() if not n.startswith("estimator.")]
    grads = torch.autograd.grad(extra, [dict(actor.named_parameters())[n] for n in names], allow_unused=True)
    checked = 0
    for n, g in zip(names, grads):
        delta = with_a[n] - without_a[n]
        expect = torch.zeros_like(delta) if g is None else -g
        assert torch.allclose(delta, expect, rtol=1e-6, atol=1e-10), n
        checked += int(g is not None and g.abs().max() > 1e-6)
    assert checked >= 5  # mlp layers and the log-std really carried extra gradient
    assert (with_a["distribution.log_std_param"] - without_a["distribution.log_std_param"])[GAIT].abs().max() == 0
    for n in with_c:  # the critic never sees the extra terms
        assert torch.allclose(with_c[n], without_c[n], rtol=0, atol=1e-12), n


def test_update_logs_each_term_and_the_plain_entropy():
    cfg = tiny_teacher_config(num_learning_epochs=1, num_mini_batches=1)
    env, alg = _alg(cfg)
    _rollout(env, alg, cfg.num_steps_per_env)
    obs = alg.storage.observations.flatten(0, 1)
    with torch.no_grad():
        mu = alg._raw_actor(obs)
        s = alg.distribution.log_std_param.clone()
    out = alg.update()
    for k in ("value", "surrogate", "entropy", "apt_objective", "entropy_latent", "entropy_aux", "entropy_gait",
              "mean_reg_aux", "mean_reg_gait", "latent_kl", "estimator", "estimator_base_lin_vel_b_mse",
              "estimator_base_height_mse", "estimator_foot_height_mse", "estimator_foot_contact_bce"):
        assert k in out, k
    half = 0.5 * math.log(2 * math.pi * math.e)
    assert out["entropy"] == pytest.approx((half + s).sum().item(), rel=1e-5)  # 29 dims, before the step
    assert out["entropy_gait"] == pytest.approx(half + 0.5 * math.log(2.0), rel=1e-5)
    assert out["mean_reg_aux"] == pytest.approx((mu[:, AUX] ** 2).sum(1).mean().item(), rel=1e-4)
    assert out["mean_reg_gait"] == pytest.approx((mu[:, GAIT] ** 2).sum(1).mean().item(), rel=1e-4)
    kl = 0.5 * (mu[:, LAT] ** 2 + torch.exp(2 * s[LAT]) - 2 * s[LAT] - 1).sum(1).mean().item()
    assert out["latent_kl"] == pytest.approx(kl, rel=1e-4)
    objective = (1e-3 * (out["entropy_latent"] + out["entropy_aux"]) - 1e-5 * out["mean_reg_aux"]
                 - 5e-4 * out["mean_reg_gait"] - 2.5e-6 * out["latent_kl"])
    assert out["apt_objective"] == pytest.approx(objective, rel=1e-4)


def test_estimator_is_trained_from_the_rollout_storage_by_its_own_optimiser():
    cfg = tiny_teacher_config()
    env, alg = _alg(cfg)
    actor = alg._raw_actor
    est_ids = {id(p) for p in actor.estimator_parameters()}
    ppo_ids = {id(p) for g in alg.optimizer.param_groups for p in g["params"]}
    assert not est_ids & ppo_ids and est_ids == {id(p) for g in alg.estimator_optimizer.param_groups for p in g["params"]}
    assert id(actor.distribution.log_std_param) in ppo_ids

    _rollout(env, alg, cfg.num_steps_per_env)
    stored = alg.storage.observations.clone()
    before = [p.detach().clone() for p in actor.estimator_parameters()]
    alg.update()
    # rsl-rl's storage.clear() only rewinds the cursor: the rollout AptPPO trains the estimator on is intact
    assert alg.storage.step == 0
    for k in stored.keys():
        assert torch.equal(alg.storage.observations[k], stored[k]), k
    assert any(not torch.equal(a, b) for a, b in zip(before, actor.estimator_parameters()))
    # no stale estimator gradient is left for rsl-rl's clip_grad_norm_ over the actor's parameters
    assert all(p.grad is None for p in actor.estimator_parameters())
    # more supervised passes over the same rollout drive its loss down
    first = alg.update_estimator()["estimator"]
    for _ in range(30):
        last = alg.update_estimator()["estimator"]
    assert last < 0.5 * first


def test_entropy_coef_other_than_one_is_refused():
    cfg = tiny_teacher_config()
    d = cfg.train_cfg()
    d["algorithm"]["entropy_coef"] = 0.001
    env = FakeAptEnv(FakeEnvConfig(num_envs=cfg.num_envs))
    with pytest.raises(ValueError, match="entropy_coef must stay 1.0"):
        AptPPO.construct_algorithm(env.get_observations(), env, {**d, "multi_gpu": None}, "cpu")


def test_rollout_stores_the_observation_each_action_was_computed_from():
    """AptEnv (and the fake env) pack observations into buffers that step() overwrites; rsl-rl keeps
    only a reference until process_env_step, so AptPPO.act must store a copy."""
    cfg = tiny_teacher_config()
    env, alg = _alg(cfg)
    obs = env.get_observations()
    seen = []
    with torch.inference_mode():
        for _ in range(cfg.num_steps_per_env):
            seen.append(obs.clone())
            returned = obs
            obs, rew, done, extras = env.step(alg.act(obs))
            alg.process_env_step(obs, rew, done, extras)
    assert torch.equal(returned["policy"], obs["policy"])  # the env did overwrite the previous step's tensors
    assert not torch.equal(seen[-1]["policy"], obs["policy"])
    for t, o in enumerate(seen):
        for k in o.keys():
            assert torch.equal(alg.storage.observations[k][t], o[k]), (t, k)


# the lr falls at every mini-batch / rises at every one to the 1e-2 cap (large steps: the clips bind)
@pytest.mark.parametrize("desired_kl, learning_rate", [(1e-9, 3e-4), (10.0, 3e-3)])
def test_sync_free_update_is_rsl_rls_update(desired_kl, learning_rate):
    """The on-device PPO epochs give rsl-rl's update: the same parameters, losses, terms and learning
    rate after an update of 4 epochs x 2 mini-batches whose adaptive lr moves at every mini-batch
    (both optimisers fused Adam, so only the loops differ)."""
    from rsl_rl.algorithms import PPO

    results = []
    for sync_free in (False, True):
        cfg = tiny_teacher_config(num_learning_epochs=4, desired_kl=desired_kl, learning_rate=learning_rate,
                                  sync_free_update=sync_free)
        env, alg = _alg(cfg, seed=3)
        if not sync_free:  # the reference loop with the same optimiser
            alg.optimizer = torch.optim.Adam([p for g in alg.optimizer.param_groups for p in g["params"]],
                                             lr=alg.learning_rate, fused=True)
        _rollout(env, alg, cfg.num_steps_per_env)
        out = alg.update()
        params = torch.cat([p.detach().flatten() for p in [*alg.actor.parameters(), *alg.critic.parameters()]])
        results.append((out, params, alg.learning_rate, alg.optimizer.param_groups[0]["lr"]))
    (ref, p_ref, lr_ref, _), (got, p_got, lr_got, group_lr) = results
    assert AptPPO.update is not PPO.update
    assert lr_ref == pytest.approx(lr_got, rel=1e-6) and lr_ref != pytest.approx(learning_rate)  # it moved
    assert isinstance(group_lr, float)  # the optimiser state stays rsl-rl's format for checkpoints
    torch.testing.assert_close(p_got, p_ref, rtol=1e-5, atol=1e-6)
    assert ref.keys() == got.keys()
    for k in ref:
        assert got[k] == pytest.approx(ref[k], rel=1e-5, abs=1e-7), k


def test_sync_free_update_refuses_what_it_does_not_implement():
    cfg = tiny_teacher_config(sync_free_update=True)
    env = FakeAptEnv(FakeEnvConfig(num_envs=cfg.num_envs))
    d = cfg.train_cfg()
    d["algorithm"]["optimizer"] = "sgd"
    with pytest.raises(ValueError, match="fused Adam"):
        AptPPO.construct_algorithm(env.get_observations(), env, {**d, "multi_gpu": None}, "cpu")


def _tensors(alg):
    params = [p for g in alg.optimizer.param_groups for p in g["params"]]
    state = [t for p in params for t in alg.optimizer.state.get(p, {}).values() if torch.is_tensor(t)]
    return [p.detach().clone() for p in params], [t.clone() for t in state]


@pytest.mark.parametrize("updates_before", [0, 1])
def test_capture_warm_up_leaves_parameters_and_optimiser_as_they_were(updates_before):
    """The eager steps before a CUDA-graph capture train on real data; they must leave no trace: the
    parameters, the Adam moments and step (made fresh when there were none) and the lr as before, and
    the next update the same as without them."""
    results = []
    for warm in (False, True):
        cfg = tiny_teacher_config(num_learning_epochs=2, desired_kl=1e-9, sync_free_update=True)
        env, alg = _alg(cfg, seed=5)
        for _ in range(updates_before):
            _rollout(env, alg, cfg.num_steps_per_env)
            alg.update()
        _rollout(env, alg, cfg.num_steps_per_env)
        step = alg.minibatch_step
        if warm:
            step._load()
            params, state = _tensors(alg)
            lr = alg.learning_rate
            step.warm_up()
            p_after, s_after = _tensors(alg)
            for a, b in zip(params, p_after):
                assert torch.equal(a, b)
            if updates_before:
                assert len(state) == len(s_after) and all(torch.equal(a, b) for a, b in zip(state, s_after))
            else:  # Adam's lazy state: zero moments and step, which its first step treats as fresh
                assert state == [] and s_after and all(not t.any() for t in s_after)
            assert float(step.lr) == pytest.approx(lr) and all(p.grad is None for p in alg.actor.parameters())
        alg.update()
        results.append(torch.cat([p.detach().flatten() for p in alg.actor.parameters()]))
    torch.testing.assert_close(results[1], results[0], rtol=1e-6, atol=1e-7)


def test_normaliser_std_stays_the_tensor_a_graph_reads():
    """rsl-rl assigns a new ``_std`` at every normaliser update; the PPO step copies it back into the first."""
    from rsl_rl.modules import EmpiricalNormalization

    cfg = tiny_teacher_config(sync_free_update=True)
    env, alg = _alg(cfg)
    norms = [m for m in (*alg.actor.modules(), *alg.critic.modules()) if isinstance(m, EmpiricalNormalization)]
    assert len(norms) == 3  # actor (policy + extero), estimator, critic
    first = [m._std for m in norms]
    for _ in range(2):
        _rollout(env, alg, cfg.num_steps_per_env)
        alg.update()
    for m, t in zip(norms, first):  # also after the update's own normaliser step, which the estimator reads
        assert m._std is t
        torch.testing.assert_close(t, torch.sqrt(m._var))
        assert not torch.equal(t, torch.ones_like(t))  # it did learn


def test_graphed_update_and_rollout_need_cuda_and_the_update_the_sync_free_loop():
    env = FakeAptEnv(FakeEnvConfig(num_envs=4))
    for flags, match in (({"sync_free_update": True, "graphed_update": True}, "needs a CUDA device"),
                         ({"graphed_update": True}, "set sync_free_update too"),
                         ({"graphed_rollout": True}, "graphed_rollout needs a CUDA device")):
        d = tiny_teacher_config(**flags).train_cfg()
        with pytest.raises(ValueError, match=match):
            AptPPO.construct_algorithm(env.get_observations(), env, {**d, "multi_gpu": None}, "cpu")


def test_the_graph_capture_mode_reaches_the_captures_and_is_checked():
    """``teacher.graph_capture_mode`` is what ``capture_graph`` hands torch.cuda.graph (read by both steps
    from the algorithm); a mode torch does not know is refused by the config."""
    env = FakeAptEnv(FakeEnvConfig(num_envs=4))
    for mode in ("global", "thread_local", "relaxed"):
        d = tiny_teacher_config(graph_capture_mode=mode).train_cfg()
        alg = AptPPO.construct_algorithm(env.get_observations(), env, {**d, "multi_gpu": None}, "cpu")
        assert alg.graph_capture_mode == mode
    with pytest.raises(ValueError, match="graph_capture_mode must be one of"):
        tiny_teacher_config(graph_capture_mode="local")


class _EmulatedGraph:
    """What ``torch.cuda.graph`` makes of ``body``, emulated on the CPU (tests/graph_emulation.py): its ops
    recorded once and replayed on the recorded tensors. The recording's own effects (the random state, and
    the tensors of ``state``) are undone, as a real capture has none."""

    def __init__(self, body, state=()):
        from graph_emulation import Recorder

        self.tape = []
        saved = [(t, t.clone()) for t in state]
        rng = torch.get_rng_state()
        with Recorder(self.tape, allow_rng=True):
            body()
        torch.set_rng_state(rng)
        with torch.no_grad():
            for t, s in saved:
                t.copy_(s)

    def replay(self):
        from graph_emulation import replay

        with torch.no_grad():  # a graph replays kernels; autograd is not there
            replay(self.tape)


def test_a_replayed_mini_batch_step_is_the_eager_step():
    """The graphed update, its captures (PPO and estimator steps) emulated on the CPU: two updates of 3
    epochs x 2 mini-batches with an lr that moves at every mini-batch give rsl-rl's parameters (the
    estimator's included), losses and lr. The second
    update replays the first one's recording, so the rollout copies, the index tensor, the tensor lr
    and the normalisers' pinned ``_std`` (which changes between the updates) all have to be the tensors
    the recording read."""
    results = []
    for graphed in (False, True):
        cfg = tiny_teacher_config(num_learning_epochs=3, desired_kl=1e-9, sync_free_update=graphed)
        env, alg = _alg(cfg, seed=7)
        if not graphed:  # the reference: rsl-rl's loop with the same optimisers
            alg.optimizer = torch.optim.Adam([p for g in alg.optimizer.param_groups for p in g["params"]],
                                             lr=alg.learning_rate, fused=True)
            alg.estimator_optimizer = torch.optim.Adam(alg.actor.estimator_parameters(),
                                                       lr=cfg.estimator_learning_rate, fused=True)
        else:
            captures = []
            for step in (alg.minibatch_step, alg.estimator_step):
                step.graphed = True
                step._capture = lambda step=step: (
                    step.warm_up(), captures.append(type(step).__name__),
                    setattr(step, "graph", _EmulatedGraph(lambda: step._step(zero_grad=False), step._state())))
        outs = []
        for _ in range(2):
            _rollout(env, alg, cfg.num_steps_per_env)
            outs.append(alg.update())
        if graphed:  # each captured once, replayed in both updates
            assert captures == ["PPOMiniBatchStep", "EstimatorMiniBatchStep"]
            assert alg.minibatch_step.graph.tape and alg.estimator_step.graph.tape
        params = torch.cat([p.detach().flatten() for p in [*alg.actor.parameters(), *alg.critic.parameters()]])
        assert all(p.grad is None for p in alg.actor.estimator_parameters())  # left no gradient behind
        results.append((outs, params, alg.learning_rate))
    (ref, p_ref, lr_ref), (got, p_got, lr_got) = results
    assert lr_got == pytest.approx(lr_ref, rel=1e-6) and lr_ref < 1e-3 * 0.5  # it fell at every mini-batch
    torch.testing.assert_close(p_got, p_ref, rtol=1e-5, atol=1e-6)
    for r, g in zip(ref, got):
        assert r.keys() == g.keys()
        for k in r:
            assert g[k] == pytest.approx(r[k], rel=1e-5, abs=1e-7), k


@pytest.mark.parametrize("emulated", [False, True], ids=["eager", "emulated-graph"])
def test_the_rollout_step_stores_what_rsl_rls_act_and_process_store(emulated):
    """Two rollouts with time-outs through the rollout step (its bodies eager, or recorded once and replayed)
    leave the storage, the returns and the next update exactly as rsl-rl's act / process_env_step do."""
    from apt_warp.rl.rollout_step import RolloutStep

    runs = []
    for graphed in (False, True):
        cfg = tiny_teacher_config(num_learning_epochs=2)
        env, alg = _alg(cfg, seed=11)
        if graphed:
            alg.rollout_step = step = RolloutStep(alg)
            if emulated:
                step.graphed = True
                step._capture = _EmulatedGraph
        stored = []
        for _ in range(2):
            obs = env.get_observations()
            with torch.inference_mode():
                for k in range(cfg.num_steps_per_env):
                    obs, rew, done, extras = env.step(alg.act(obs))
                    extras = {**extras, "time_outs": (torch.arange(cfg.num_envs) + k) % 3 == 0}  # some bootstraps
                    alg.process_env_step(obs, rew, done, extras)
                alg.compute_returns(obs)
            st = alg.storage
            stored.append([t.clone() for t in (*st.observations.values(), st.actions, st.values, st.actions_log_prob,
                                               *st.distribution_params, st.rewards, st.dones, st.returns)])
            assert st.step == cfg.num_steps_per_env
            alg.update()
        if graphed and emulated:
            assert sorted(step.graphs) == ["act", "process"] and all(g.tape for g in step.graphs.values())
        runs.append((stored, torch.cat([p.detach().flatten() for p in alg.actor.parameters()])))
    (ref, p_ref), (got, p_got) = runs
    for r_roll, g_roll in zip(ref, got):
        for r, g in zip(r_roll, g_roll):
            assert r.dtype == g.dtype and torch.equal(r, g)
    torch.testing.assert_close(p_got, p_ref, rtol=0, atol=0)
