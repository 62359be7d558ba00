"""TVAE networks and losses: KL closed form, shapes, normalisation, overfitting a tiny dataset."""

import numpy as np
import pytest
import torch

from apt_warp.layouts import LATENT_DIM, MOTION_STATE, TORQUE_DIM
from apt_warp.tvae.config import TVAENetConfig, train_config
from apt_warp.tvae.model import (
    TVAE,
    Normalizer,
    StateEncoder,
    TorqueDecoder,
    encoder_loss,
    kl_to_standard_normal,
    reparameterize,
)

torch.set_num_threads(1)
SMALL = TVAENetConfig(d_model=16, num_heads=4, ff_dim=16)


def test_kl_matches_torch_distributions_and_numpy():
    g = torch.Generator().manual_seed(0)
    mu = torch.randn(7, 16, generator=g, dtype=torch.float64) * 2
    logvar = torch.randn(7, 16, generator=g, dtype=torch.float64) * 1.5
    ours = kl_to_standard_normal(mu, logvar)
    q = torch.distributions.Normal(mu, torch.exp(0.5 * logvar))
    p = torch.distributions.Normal(torch.zeros_like(mu), torch.ones_like(mu))
    ref_torch = torch.distributions.kl_divergence(q, p).sum(-1)
    # numpy, from the definition KL = E_q[log q - log p] for Gaussians: log(s_p/s_q) + (s_q^2 + mu^2)/2 - 1/2
    m, s = mu.numpy(), np.exp(0.5 * logvar.numpy())
    ref_np = (-np.log(s) + (s**2 + m**2) / 2 - 0.5).sum(-1)
    torch.testing.assert_close(ours, ref_torch, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ours.numpy(), ref_np, rtol=1e-12)


def test_kl_is_zero_only_at_the_prior():
    z = torch.zeros(3, 16)
    assert torch.all(kl_to_standard_normal(z, z) == 0)
    assert torch.all(kl_to_standard_normal(z + 0.1, z) > 0)


def test_encoder_loss_is_sum_of_squares_plus_weighted_kl():
    g = torch.Generator().manual_seed(1)
    recon, target = torch.randn(5, 3, 69, generator=g), torch.randn(5, 3, 69, generator=g)
    mu, lv = torch.randn(5, 16, generator=g), torch.randn(5, 16, generator=g)
    loss, rec, kl = encoder_loss(recon, target, mu, lv, 0.1)
    ref_rec = sum(((recon[b] - target[b]) ** 2).sum() for b in range(5)) / 5
    torch.testing.assert_close(rec, ref_rec)
    torch.testing.assert_close(loss, ref_rec + 0.1 * kl_to_standard_normal(mu, lv).mean())


def test_shapes_and_latent_dimension():
    cfg = TVAENetConfig()
    assert (cfg.latent_dim, cfg.state_dim, cfg.torque_dim, cfg.d_model % cfg.num_heads) == (16, 69, 12, 0)
    assert LATENT_DIM == 16 and MOTION_STATE.dim == 69 and TORQUE_DIM == 12
    model = TVAE(cfg)
    states = torch.randn(11, 3, 69)
    recon, target, mu, logvar = model(states)
    assert recon.shape == target.shape == (11, 3, 69)
    assert mu.shape == logvar.shape == (11, 16)
    assert TorqueDecoder(cfg)(mu).shape == (11, 12)
    assert len(model.encoder.trunk.blocks) == 2 and model.encoder.trunk.blocks[0].ff1.out_features == 64
    assert model.encoder.trunk.blocks[0].attn.num_heads == 8


def test_encoder_reads_all_three_frames():
    torch.manual_seed(0)
    enc = StateEncoder(SMALL)
    s = torch.randn(4, 3, 69)
    base = enc(s)[0]
    for k in range(3):
        s2 = s.clone()
        s2[:, k] += 1.0
        assert not torch.allclose(enc(s2)[0], base), f"frame {k} does not reach mu"


def test_bad_head_count_is_refused():
    with pytest.raises(ValueError, match="divisible"):
        TVAENetConfig(d_model=60, num_heads=8)


def test_normalizer_fits_and_ignores_constant_features():
    x = torch.randn(1000, 5) * torch.tensor([1.0, 2.0, 3.0, 4.0, 0.0]) + 7.0
    n = Normalizer(5).fit(x)
    y = n.normalize(x)
    torch.testing.assert_close(y[:, :4].mean(0), torch.zeros(4), atol=1e-5, rtol=0)
    torch.testing.assert_close(y[:, :4].std(0, unbiased=False), torch.ones(4), atol=1e-5, rtol=0)
    assert n.std[4] == 1.0 and torch.all(y[:, 4] == 0)
    torch.testing.assert_close(n.denormalize(y), x)
    assert "mean" in n.state_dict() and "std" in n.state_dict()


def test_reparameterize_has_the_posterior_moments():
    g = torch.Generator().manual_seed(0)
    mu = torch.full((200_000, 2), 1.5)
    lv = torch.log(torch.tensor([0.25, 4.0])).expand(200_000, 2)
    z = reparameterize(mu, lv, g)
    torch.testing.assert_close(z.mean(0), torch.tensor([1.5, 1.5]), atol=0.02, rtol=0)
    torch.testing.assert_close(z.var(0), torch.tensor([0.25, 4.0]), rtol=0.02, atol=0)


def test_encoder_overfits_a_tiny_dataset():
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(0)
    t = torch.arange(12, dtype=torch.float32)
    phase = torch.linspace(0, 3, 69)
    states = torch.sin(0.5 * t[:, None] + phase) * torch.linspace(0.5, 2.0, 69) + torch.cos(0.2 * t[:, None])
    windows = torch.stack([states[i : i + 3] for i in range(10)])  # [10, 3, 69]
    model = TVAE(SMALL)
    model.encoder.state_norm.fit(states)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    kl_w = train_config("paper").kl_weight

    def loss_now():
        with torch.no_grad():
            return encoder_loss(*model(windows, torch.Generator().manual_seed(5)), kl_w)[0].item()

    first = loss_now()
    for _ in range(300):
        loss = encoder_loss(*model(windows, g), kl_w)[0]
        opt.zero_grad()
        loss.backward()
        opt.step()
    last = loss_now()
    assert last < first / 10, (first, last)
