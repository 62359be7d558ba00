"""The APT Gaussian head: initial stds, every extra term and its gradient against hand formulas."""

import math

import numpy as np
import pytest
import torch

from apt_warp.layouts import ACTION
from apt_warp.rl.distribution import AptGaussianDistribution

torch.set_num_threads(1)
LAT, AUX, GAIT = ACTION["latent"], ACTION["aux"], ACTION["gait_logit"]
COEFS = dict(entropy_coef_latent=0.03, entropy_coef_aux=0.02, entropy_coef_gait=0.0,
             mean_reg_coef_aux=0.4, mean_reg_coef_gait=0.7, latent_kl_coef=0.25)


def _dist(**kw):
    torch.manual_seed(0)
    d = AptGaussianDistribution(ACTION.dim, **kw).double()
    with torch.no_grad():
        d.log_std_param.add_(0.3 * torch.randn(ACTION.dim, dtype=torch.float64))  # away from the init
    return d


def _mu(n=7, seed=1):
    g = torch.Generator().manual_seed(seed)
    return (torch.randn(n, ACTION.dim, generator=g, dtype=torch.float64) * 1.5).requires_grad_(True)


def test_initial_stds_are_one_one_and_sqrt2():
    d = AptGaussianDistribution(ACTION.dim)
    d.update(torch.zeros(3, ACTION.dim))
    std = d.std
    assert std.shape == (3, ACTION.dim)
    assert torch.allclose(std[:, LAT], torch.ones(3, 16)) and torch.allclose(std[:, AUX], torch.ones(3, 12))
    assert torch.allclose(std[:, GAIT], torch.full((3, 1), math.sqrt(2.0)))
    assert torch.allclose(d.log_std_param[GAIT], torch.tensor([0.5 * math.log(2.0)]))  # paper: log-var log 2
    assert d.log_std_param.requires_grad and d.log_std_param.shape == (29,)


def test_each_term_matches_its_hand_formula():
    d = _dist()
    mu = _mu()
    d.update(mu)
    t = d.terms()
    m = mu.detach().numpy()
    s = d.log_std_param.detach().numpy()
    sig2 = np.exp(2 * s)
    h = 0.5 * np.log(2 * np.pi * sig2) + 0.5  # Gaussian differential entropy per dim
    expect = {
        "entropy_latent": np.full(7, h[LAT].sum()),
        "entropy_aux": np.full(7, h[AUX].sum()),
        "entropy_gait": np.full(7, h[GAIT].sum()),
        "mean_reg_aux": (m[:, AUX] ** 2).sum(1),
        "mean_reg_gait": (m[:, GAIT] ** 2).sum(1),
        "latent_kl": 0.5 * (m[:, LAT] ** 2 + sig2[LAT] - np.log(sig2[LAT]) - 1).sum(1),  # paper's formula
    }
    for k, v in expect.items():
        np.testing.assert_allclose(t[k].detach().numpy(), v, rtol=1e-12, atol=1e-12, err_msg=k)
    # the KL formula agrees with torch.distributions' own KL to N(0, I)
    kl = torch.distributions.kl_divergence(
        torch.distributions.Normal(mu[:, LAT], torch.exp(d.log_std_param[LAT])),
        torch.distributions.Normal(torch.zeros(16, dtype=torch.float64), torch.ones(16, dtype=torch.float64)))
    np.testing.assert_allclose(t["latent_kl"].detach().numpy(), kl.sum(-1).detach().numpy(), rtol=1e-10)
    np.testing.assert_allclose(d.plain_entropy.detach().numpy(), np.full(7, h.sum()), rtol=1e-12)


def _independent_loss(mu, s, c):
    """-(what PPO maximises) written out from the paper, with no code shared with the distribution."""
    half = 0.5 * math.log(2 * math.pi * math.e)
    ent = (c["entropy_coef_latent"] * (half + s[LAT]).sum() + c["entropy_coef_aux"] * (half + s[AUX]).sum()
           + c["entropy_coef_gait"] * (half + s[GAIT]).sum())
    reg_aux = (mu[:, AUX] ** 2).sum(1).mean()
    reg_gait = (mu[:, GAIT] ** 2).sum(1).mean()
    kl = (0.5 * (mu[:, LAT] ** 2 + torch.exp(s[LAT]) ** 2 - torch.log(torch.exp(s[LAT]) ** 2) - 1)).sum(1).mean()
    return -ent + c["mean_reg_coef_aux"] * reg_aux + c["mean_reg_coef_gait"] * reg_gait + c["latent_kl_coef"] * kl


def test_objective_and_its_gradient_match_autograd_of_the_independent_formula():
    d = _dist(**COEFS)
    mu = _mu()
    d.update(mu)
    loss = -d.entropy.mean()  # rsl-rl: loss -= entropy_coef(=1) * entropy.mean()
    g_mu, g_s = torch.autograd.grad(loss, (mu, d.log_std_param))

    mu2 = mu.detach().clone().requires_grad_(True)
    s2 = d.log_std_param.detach().clone().requires_grad_(True)
    ref = _independent_loss(mu2, s2, COEFS)
    r_mu, r_s = torch.autograd.grad(ref, (mu2, s2))
    assert torch.allclose(loss, ref, rtol=1e-12, atol=1e-14)
    assert torch.allclose(g_mu, r_mu, rtol=1e-10, atol=1e-14) and torch.allclose(g_s, r_s, rtol=1e-10, atol=1e-14)

    # and the closed forms: d/dmu of lambda E||mu||^2 = 2 lambda mu / N; d/ds of the latent terms
    n, m, s = mu.shape[0], mu.detach(), d.log_std_param.detach()
    assert torch.allclose(g_mu[:, AUX], 2 * COEFS["mean_reg_coef_aux"] * m[:, AUX] / n)
    assert torch.allclose(g_mu[:, GAIT], 2 * COEFS["mean_reg_coef_gait"] * m[:, GAIT] / n)
    assert torch.allclose(g_mu[:, LAT], COEFS["latent_kl_coef"] * m[:, LAT] / n)
    assert torch.allclose(g_s[LAT], -COEFS["entropy_coef_latent"] + COEFS["latent_kl_coef"] * (torch.exp(2 * s[LAT]) - 1))
    assert torch.allclose(g_s[AUX], torch.full((12,), -COEFS["entropy_coef_aux"], dtype=torch.float64))


def test_fused_term_means_are_the_batch_means_and_give_the_same_gradient():
    """term_means / objective_weights (the sync-free step's few-kernel path) against numpy and autograd of
    the independent formula; the batch has two leading dims, as a rollout's [T, N] would."""
    d = _dist(**COEFS)
    mu = (torch.randn(3, 5, ACTION.dim, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
          * 1.5).requires_grad_(True)
    d.update(mu)
    got = d.term_means()
    m, s = mu.detach().numpy().reshape(15, -1), d.log_std_param.detach().numpy()
    sig2 = np.exp(2 * s)
    h = 0.5 * np.log(2 * np.pi * sig2) + 0.5
    expect = [h[LAT].sum(), h[AUX].sum(), h[GAIT].sum(), (m[:, AUX] ** 2).sum(1).mean(), (m[:, GAIT] ** 2).sum(1).mean(),
              (0.5 * (m[:, LAT] ** 2 + sig2[LAT] - np.log(sig2[LAT]) - 1)).sum(1).mean()]
    np.testing.assert_allclose(got.detach().numpy(), expect, rtol=1e-12, atol=1e-12)
    loss = -(d.objective_weights() @ got)
    g_mu, g_s = torch.autograd.grad(loss, (mu, d.log_std_param))
    mu2 = mu.detach().reshape(15, -1).clone().requires_grad_(True)
    s2 = d.log_std_param.detach().clone().requires_grad_(True)
    ref = _independent_loss(mu2, s2, COEFS)
    r_mu, r_s = torch.autograd.grad(ref, (mu2, s2))
    assert torch.allclose(loss, ref, rtol=1e-12, atol=1e-14)
    assert torch.allclose(g_mu.reshape(15, -1), r_mu, rtol=1e-10, atol=1e-14)
    assert torch.allclose(g_s, r_s, rtol=1e-10, atol=1e-14)
    # the weights follow a change of coefficient (tests and configs set them after construction)
    w = d.objective_weights()
    d.latent_kl_coef = 0.5
    assert d.objective_weights()[5].item() == -0.5 and w[5].item() == -COEFS["latent_kl_coef"]
    assert d.objective_weights() is d.objective_weights()  # one tensor while they stay: what a graph reads


def test_gait_logit_gets_no_entropy_gradient():
    d = AptGaussianDistribution(ACTION.dim)  # paper coefficients
    mu = torch.zeros(5, ACTION.dim, requires_grad=True)
    d.update(mu)
    (g_s,) = torch.autograd.grad(-d.entropy.mean(), (d.log_std_param,))
    assert g_s[GAIT].item() == 0.0
    assert torch.allclose(g_s[AUX], torch.full((12,), -1e-3))  # aux: entropy only (mean-reg acts on mu)
    # latent: -0.001 from the entropy, + 2.5e-6 (sigma^2 - 1) = 0 at sigma = 1 from the KL
    assert torch.allclose(g_s[LAT], torch.full((16,), -1e-3))
    # control: a non-zero gait coefficient does reach the gait log-std (the test above can fail)
    d2 = AptGaussianDistribution(ACTION.dim, entropy_coef_gait=0.01)
    d2.update(mu)
    (g2,) = torch.autograd.grad(-d2.entropy.mean(), (d2.log_std_param,))
    assert g2[GAIT].item() == pytest.approx(-0.01)


def test_recording_averages_each_term_over_reads():
    d = AptGaussianDistribution(ACTION.dim)
    d.start_recording()
    for scale in (1.0, 3.0):
        mu = torch.zeros(4, ACTION.dim)
        mu[:, AUX] = scale
        d.update(mu)
        _ = d.entropy
    rec = d.stop_recording()
    assert rec["mean_reg_aux"] == pytest.approx((12 * 1.0 + 12 * 9.0) / 2)
    assert rec["latent_kl"] == pytest.approx(0.0, abs=1e-7)
    assert d.stop_recording() == {}  # stopped: nothing recorded any more


def test_recording_reports_mean_and_last_policy_kl():
    """KL(N(0, 1) || N(m, 1)) = m^2 / 2 per dim (closed form); mean over calls and the last call."""
    d = AptGaussianDistribution(ACTION.dim)
    ones = torch.ones(3, ACTION.dim)
    old = (torch.zeros(3, ACTION.dim), ones)
    d.start_recording()
    assert "policy_kl" not in {**d.stop_recording()}  # no KL computed: nothing reported
    d.start_recording()
    for m in (0.1, 0.3):
        kl = d.kl_divergence(old, (torch.full((3, ACTION.dim), m), ones))
        assert torch.allclose(kl, torch.full((3,), ACTION.dim * m * m / 2))
    rec = d.stop_recording()
    assert rec["policy_kl"] == pytest.approx(ACTION.dim * (0.01 + 0.09) / 4)
    assert rec["policy_kl_last"] == pytest.approx(ACTION.dim * 0.09 / 2)


def test_wrong_action_size_is_refused():
    with pytest.raises(ValueError, match="29-d APT action"):
        AptGaussianDistribution(12)


def test_sample_draws_what_torch_normal_draws_without_its_std_check():
    """sample() is mu + sigma * N(0, I) with torch.normal's random stream (same seed, same numbers), but
    dispatches no normal(Tensor, Tensor), whose CUDA kernel checks min(sigma) >= 0 on the host."""
    from torch.utils._python_dispatch import TorchDispatchMode

    class Ops(TorchDispatchMode):
        def __init__(self):
            super().__init__()
            self.names = []

        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            self.names.append(func.__name__)
            return func(*args, **(kwargs or {}))

    d = _dist()
    d.update(_mu(n=64).detach())
    torch.manual_seed(5)
    with Ops() as ops:
        got = d.sample()
    torch.manual_seed(5)
    ref = torch.normal(d.mean, d.std)
    assert torch.equal(got, ref) and not got.requires_grad
    assert ops.names and not [n for n in ops.names if n.startswith(("normal.Tensor_Tensor", "normal.float_Tensor"))]
