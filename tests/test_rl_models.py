"""The teacher actor: 203-d input, extero encoder, concurrent estimator, detached estimates, export."""

import numpy as np
import pytest
import torch
from rsl_rl.utils import resolve_class
from tensordict import TensorDict

from apt_warp.layouts import ACTION, CRITIC, ESTIMATED_FIELDS, ESTIMATOR_TARGET, EXTERO, POLICY
from apt_warp.rl.config import teacher_config
from apt_warp.rl.fake_env import FakeAptEnv, FakeEnvConfig
from apt_warp.rl.models import AptActor, AptActorExport

torch.set_num_threads(1)
GROUPS = {"actor": ["policy", "extero"], "critic": ["critic"]}


def _obs(n=6, seed=0):
    g = torch.Generator().manual_seed(seed)
    policy = torch.randn(n, POLICY.dim, generator=g)
    for f in ESTIMATED_FIELDS:
        policy[:, POLICY[f]] = 0.0
    return TensorDict({"policy": policy, "extero": torch.randn(n, EXTERO.dim, generator=g),
                       "critic": torch.randn(n, CRITIC.dim, generator=g),
                       "estimator_target": torch.rand(n, ESTIMATOR_TARGET.dim, generator=g)}, batch_size=[n])


def _models(cfg=None, obs=None):
    cfg = cfg or teacher_config("paper")
    tc = cfg.train_cfg()
    obs = obs if obs is not None else _obs()
    torch.manual_seed(0)
    a_cls, a_cfg = resolve_class(tc["actor"])
    c_cls, c_cfg = resolve_class(tc["critic"])
    return a_cls(obs, GROUPS, "actor", ACTION.dim, **a_cfg), c_cls(obs, GROUPS, "critic", 1, **c_cfg)


def _linears(seq):
    return [(m.in_features, m.out_features) for m in seq if isinstance(m, torch.nn.Linear)]


def test_paper_architecture():
    actor, critic = _models()
    assert isinstance(actor, AptActor)
    assert _linears(actor.mlp) == [(203, 512), (512, 256), (256, 128), (128, 29)]
    assert isinstance(actor.mlp[1], torch.nn.ReLU)
    assert _linears(actor.extero_encoder) == [(255, 128), (128, 64), (64, 32)]
    assert isinstance(actor.extero_encoder[-1], torch.nn.Tanh)
    assert _linears(critic.mlp) == [(432, 512), (512, 256), (256, 128), (128, 1)]
    assert _linears(actor.estimator)[0][0] == 171 and _linears(actor.estimator)[-1][1] == 12
    assert actor.obs_normalization and critic.obs_normalization
    assert actor.get_latent(_obs()).shape == (6, 203)
    lat = actor.extero_latent(_obs())
    assert lat.shape == (6, 32) and lat.abs().max() < 1


def _estimator_by_hand(actor, policy):
    x = policy.clone()
    for f in ESTIMATED_FIELDS:
        x[:, POLICY[f]] = 0.0
    x = actor.estimator_normalizer(x)
    for m in actor.estimator:
        x = m(x)
    return x


def test_estimates_are_written_into_the_placeholder_slots():
    actor, _ = _models()
    obs = _obs()
    actor.update_normalization(_obs(64, seed=3))  # non-trivial normaliser statistics
    policy = obs["policy"]
    filled = actor.fill_estimates(policy)
    raw = _estimator_by_hand(actor, policy)
    for f in ESTIMATED_FIELDS:
        got, out = filled[:, POLICY[f]], raw[:, ESTIMATOR_TARGET[f]]
        expect = torch.sigmoid(out) if f == "foot_contact" else out
        assert torch.allclose(got, expect, atol=1e-6), f
    other = torch.ones(POLICY.dim, dtype=torch.bool)
    for f in ESTIMATED_FIELDS:
        other[POLICY[f]] = False
    assert torch.equal(filled[:, other], policy[:, other])
    assert ((filled[:, POLICY["foot_contact"]] > 0) & (filled[:, POLICY["foot_contact"]] < 1)).all()

    # whatever sits in the placeholders (the env writes zeros) never reaches the actor
    junk = obs.clone()
    for f in ESTIMATED_FIELDS:
        junk["policy"][:, POLICY[f]] = 100.0
    assert torch.equal(actor(junk), actor(obs))


def test_estimator_loss_is_mse_plus_bce():
    actor, _ = _models()
    obs = _obs(16)
    target = obs["estimator_target"].clone()
    target[:, ESTIMATOR_TARGET["foot_contact"]] = (target[:, ESTIMATOR_TARGET["foot_contact"]] > 0.5).float()
    parts = actor.estimator_loss(obs["policy"], target)
    out = _estimator_by_hand(actor, obs["policy"]).detach().double().numpy()
    y = target.double().numpy()
    c = ESTIMATOR_TARGET["foot_contact"]
    cont = np.r_[ESTIMATOR_TARGET["base_lin_vel_b"], ESTIMATOR_TARGET["base_height"], ESTIMATOR_TARGET["foot_height"]]
    p = 1 / (1 + np.exp(-out[:, c]))
    bce = -(y[:, c] * np.log(p) + (1 - y[:, c]) * np.log(1 - p)).mean()
    mse = ((out[:, cont] - y[:, cont]) ** 2).mean()
    assert parts["estimator"].item() == pytest.approx(mse + bce, rel=1e-5)
    assert parts["estimator_foot_contact_bce"].item() == pytest.approx(bce, rel=1e-5)
    vel = ESTIMATOR_TARGET["base_lin_vel_b"]
    assert parts["estimator_base_lin_vel_b_mse"].item() == pytest.approx(((out[:, vel] - y[:, vel]) ** 2).mean(), rel=1e-5)
    parts["estimator"].backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in actor.estimator.parameters())


def test_policy_gradient_does_not_reach_the_estimator():
    actor, _ = _models()
    actor(_obs(), stochastic_output=True)
    actor.get_output_log_prob(torch.zeros(6, ACTION.dim)).sum().backward()
    assert all(p.grad is None for p in actor.estimator.parameters())
    assert all(p.grad is not None for p in actor.extero_encoder.parameters())
    assert actor.distribution.log_std_param.grad is not None


def test_wrong_group_size_is_a_clear_error():
    obs = _obs()
    obs["extero"] = torch.zeros(6, 100)
    with pytest.raises(ValueError, match=r"'extero' must be \[N, 255\]"):
        _models(obs=obs)


def test_export_module_matches_the_actor_and_runs_in_onnxruntime(tmp_path):
    actor, _ = _models()
    actor.update_normalization(_obs(64, seed=5))
    obs = _obs(5, seed=9)
    actor.eval()
    ref = actor(obs).detach()
    exp = actor.as_onnx().eval()
    assert isinstance(exp, AptActorExport)
    got = exp(obs["policy"], obs["extero"]).detach()
    assert torch.allclose(got, ref, atol=1e-5)
    scripted = torch.jit.script(actor.as_jit())
    assert torch.allclose(scripted(obs["policy"], obs["extero"]), ref, atol=1e-5)

    import onnxruntime as ort

    path = tmp_path / "actor.onnx"
    torch.onnx.export(exp, exp.get_dummy_inputs(), str(path), input_names=exp.input_names,
                      output_names=exp.output_names, dynamic_axes={"policy": {0: "n"}, "extero": {0: "n"}},
                      opset_version=18, dynamo=False)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    (onnx_out,) = sess.run(None, {"policy": obs["policy"].numpy(), "extero": obs["extero"].numpy()})
    np.testing.assert_allclose(onnx_out, ref.numpy(), atol=1e-4)


def test_fake_env_groups_follow_the_layouts():
    env = FakeAptEnv(FakeEnvConfig(num_envs=4))
    obs = env.get_observations()
    assert {k: tuple(v.shape) for k, v in obs.items()} == {
        "policy": (4, 171), "extero": (4, 255), "critic": (4, 432), "estimator_target": (4, 12)}
    obs, rew, done, extras = env.step(torch.zeros(4, ACTION.dim))
    for f in ESTIMATED_FIELDS:  # placeholders zero in the policy group, truths in the critic group
        assert (obs["policy"][:, POLICY[f]] == 0).all()
        assert torch.equal(obs["critic"][:, POLICY[f]], obs["estimator_target"][:, ESTIMATOR_TARGET[f]])
    assert rew.shape == (4,) and done.shape == (4,) and "time_outs" in extras


def test_aux_stance_init_shifts_only_the_aux_bias():
    stance = [0.1 * (k + 1) for k in range(12)]
    cfg = teacher_config("paper", aux_stance_init=True)
    torch.manual_seed(0)
    plain_cls, plain_cfg = resolve_class(cfg.train_cfg()["actor"])
    plain = plain_cls(_obs(), GROUPS, "actor", ACTION.dim, **plain_cfg)
    torch.manual_seed(0)
    a_cls, a_cfg = resolve_class(cfg.train_cfg(stance_aux=stance)["actor"])
    shifted = a_cls(_obs(), GROUPS, "actor", ACTION.dim, **a_cfg)
    b0, b1 = plain.mlp[-1].bias.detach(), shifted.mlp[-1].bias.detach()
    np.testing.assert_allclose(b1[ACTION["aux"]].numpy(), stance, rtol=1e-6)
    keep = torch.ones(ACTION.dim, dtype=torch.bool)
    keep[ACTION["aux"]] = False
    assert torch.equal(b0[keep], b1[keep])
    # the deterministic mean moves by exactly the bias change, on any input
    obs = _obs()
    with torch.no_grad():
        d = shifted(obs) - plain(obs)
    want = np.broadcast_to(np.array(stance) - b0[ACTION["aux"]].numpy(), (6, 12))
    np.testing.assert_allclose(d[:, ACTION["aux"]].numpy(), want, atol=1e-5)
    assert d[:, keep].abs().max() < 1e-6
    # off (the default): no bias, whatever the env offers
    assert teacher_config("paper").train_cfg(stance_aux=stance)["actor"]["aux_init_bias"] is None


def test_act_from_extero_latent_replaces_only_the_encoder_output():
    """The student's entry point: with the teacher's own latent it is the teacher's action; with another
    latent, only the latent's columns of the first layer's input change."""
    actor, _ = _models()
    actor.update_normalization(_obs(64, seed=5))
    actor.eval()
    obs = _obs(5, seed=9)
    with torch.no_grad():
        own = actor.act_from_extero_latent(obs["policy"], actor.extero_latent(obs))
        torch.testing.assert_close(own, actor(obs), atol=1e-6, rtol=1e-6)
        z = torch.rand(5, 32) * 2 - 1
        other = actor.act_from_extero_latent(obs["policy"], z)
        # by hand: the actor's first input, [normalised filled policy, z], through the MLP's mean output
        p = (actor.fill_estimates(obs["policy"]) - actor.obs_normalizer._mean[0, :POLICY.dim]) / (
            actor.obs_normalizer._std[0, :POLICY.dim] + actor.obs_normalizer.eps)
        want = actor.mlp(torch.cat([p, z], dim=-1))
        torch.testing.assert_close(other, want, atol=1e-5, rtol=1e-5)
        assert not torch.allclose(other, own)
