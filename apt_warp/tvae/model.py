"""TVAE networks: state encoder, 3-frame reconstruction head, per-gait torque decoder.

Every network is the same family: pre-LayerNorm Transformer blocks (multi-head self-attention +
GELU feed-forward), ``num_layers`` of them, over a handful of tokens.

* :class:`StateEncoder`: tokens ``[MU, LOGVAR, s_t, s_t+1, s_t+2]`` (two learned query tokens plus the
  three embedded, normalised frames with a learned frame embedding); the outputs at the two query
  tokens are projected to ``mu`` and ``log sigma^2`` of the 16-d latent.
* :class:`LatentSequenceHead`: a latent ``z`` [B, 16] is projected and added to K learned frame
  tokens; the blocks mix them and a linear head emits K output vectors. With K=3 and 69 outputs it
  is the reconstruction head; with 12 outputs it is a torque decoder (:class:`TorqueDecoder`),
  of which only token 0 (tau_t) is used.

Normalisation statistics live in the modules as buffers (:class:`Normalizer`), so a saved
``state_dict`` carries them: the encoder takes raw states, the torque decoder returns N m.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from apt_warp.tvae.config import TVAENetConfig


class Normalizer(nn.Module):
    """Fixed per-feature affine map ``(x - mean) / std`` with statistics stored as buffers."""

    def __init__(self, dim: int, min_std: float = 1e-3):
        super().__init__()
        self.min_std = min_std
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))

    @torch.no_grad()
    def fit(self, x: torch.Tensor) -> "Normalizer":
        """Set the statistics from samples ``x`` [N, dim]; near-constant features get std 1."""
        x = x.double()
        mean, std = x.mean(0), x.std(0, unbiased=False)
        std = torch.where(std < self.min_std, torch.ones_like(std), std)
        self.mean.copy_(mean.float())
        self.std.copy_(std.float())
        return self

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std

    def denormalize(self, y: torch.Tensor) -> torch.Tensor:
        return y * self.std + self.mean


class SelfAttention(nn.Module):
    def __init__(self, d_model: int, num_heads: int):
        super().__init__()
        self.num_heads = num_heads
        self.qkv = nn.Linear(d_model, 3 * d_model)
        self.out = nn.Linear(d_model, d_model)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, t, d = x.shape
        q, k, v = self.qkv(x).view(b, t, 3, self.num_heads, d // self.num_heads).permute(2, 0, 3, 1, 4)
        y = F.scaled_dot_product_attention(q, k, v)  # [b, heads, t, d_head]
        return self.out(y.transpose(1, 2).reshape(b, t, d))


class Block(nn.Module):
    """Pre-LN Transformer encoder block: ``x + Attn(LN x)``, then ``x + FF(LN x)`` with GELU."""

    def __init__(self, d_model: int, num_heads: int, ff_dim: int):
        super().__init__()
        self.ln1 = nn.LayerNorm(d_model)
        self.attn = SelfAttention(d_model, num_heads)
        self.ln2 = nn.LayerNorm(d_model)
        self.ff1 = nn.Linear(d_model, ff_dim)
        self.ff2 = nn.Linear(ff_dim, d_model)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.attn(self.ln1(x))
        return x + self.ff2(F.gelu(self.ff1(self.ln2(x))))


class Trunk(nn.Module):
    """``num_layers`` blocks and a final LayerNorm."""

    def __init__(self, cfg: TVAENetConfig):
        super().__init__()
        self.blocks = nn.ModuleList(Block(cfg.d_model, cfg.num_heads, cfg.ff_dim) for _ in range(cfg.num_layers))
        self.ln_f = nn.LayerNorm(cfg.d_model)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for block in self.blocks:
            x = block(x)
        return self.ln_f(x)


def _token(*shape: int) -> nn.Parameter:
    return nn.Parameter(torch.randn(*shape) * 0.02)


class StateEncoder(nn.Module):
    """q(z | s_t, s_t+1, s_t+2): raw states [B, 3, 69] -> (mu, log sigma^2), each [B, 16]."""

    def __init__(self, cfg: TVAENetConfig):
        super().__init__()
        self.cfg = cfg
        self.state_norm = Normalizer(cfg.state_dim)
        self.embed = nn.Linear(cfg.state_dim, cfg.d_model)
        self.frame_pos = _token(cfg.frames, cfg.d_model)
        self.query = _token(2, cfg.d_model)  # token 0 -> mu, token 1 -> log sigma^2
        self.trunk = Trunk(cfg)
        self.to_mu = nn.Linear(cfg.d_model, cfg.latent_dim)
        self.to_logvar = nn.Linear(cfg.d_model, cfg.latent_dim)

    def forward(self, states: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.encode_normalized(self.state_norm.normalize(states))

    def encode_normalized(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        frames = self.embed(x) + self.frame_pos
        tokens = torch.cat([self.query.expand(x.shape[0], -1, -1), frames], dim=1)
        h = self.trunk(tokens)
        return self.to_mu(h[:, 0]), self.to_logvar(h[:, 1])


class LatentSequenceHead(nn.Module):
    """z [B, latent] -> K output vectors [B, K, out_dim] (normalised units)."""

    def __init__(self, cfg: TVAENetConfig, out_dim: int, tokens: int):
        super().__init__()
        self.cfg = cfg
        self.from_latent = nn.Linear(cfg.latent_dim, cfg.d_model)
        self.frame_pos = _token(tokens, cfg.d_model)
        self.trunk = Trunk(cfg)
        self.head = nn.Linear(cfg.d_model, out_dim)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        tokens = self.from_latent(z).unsqueeze(1) + self.frame_pos
        return self.head(self.trunk(tokens))


class TorqueDecoder(nn.Module):
    """One gait's decoder: z [B, 16] -> tau_t [B, 12] in N m (token 0 of the output sequence)."""

    def __init__(self, cfg: TVAENetConfig):
        super().__init__()
        self.cfg = cfg
        self.torque_norm = Normalizer(cfg.torque_dim)
        self.net = LatentSequenceHead(cfg, cfg.torque_dim, cfg.decoder_tokens)

    def forward_normalized(self, z: torch.Tensor) -> torch.Tensor:
        return self.net(z)[:, 0]

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.torque_norm.denormalize(self.forward_normalized(z))


class TVAE(nn.Module):
    """Stage-1 model: the state encoder plus its 3-frame reconstruction head."""

    def __init__(self, cfg: TVAENetConfig):
        super().__init__()
        self.cfg = cfg
        self.encoder = StateEncoder(cfg)
        self.recon = LatentSequenceHead(cfg, cfg.state_dim, cfg.frames)

    def forward(self, states: torch.Tensor, generator: torch.Generator | None = None):
        """Return (reconstruction, target), both normalised [B, 3, 69], and (mu, logvar)."""
        x = self.encoder.state_norm.normalize(states)
        mu, logvar = self.encoder.encode_normalized(x)
        z = reparameterize(mu, logvar, generator)
        return self.recon(z), x, mu, logvar


def reparameterize(mu: torch.Tensor, logvar: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
    """z = mu + sigma * eps, eps ~ N(0, I)."""
    eps = torch.randn(mu.shape, device=mu.device, dtype=mu.dtype, generator=generator)
    return mu + torch.exp(0.5 * logvar) * eps


def kl_to_standard_normal(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """D_KL(N(mu, diag exp(logvar)) || N(0, I)) per sample [B] (closed form, natural log)."""
    return 0.5 * (mu.square() + logvar.exp() - logvar - 1.0).sum(-1)


def encoder_loss(recon: torch.Tensor, target: torch.Tensor, mu: torch.Tensor, logvar: torch.Tensor, kl_weight: float):
    """L_TVAE_ENC = sum_t ||s_t - s_hat_t||^2 + lambda_KL * KL, averaged over the batch.

    Returns (loss, recon_term, kl_term), each a scalar tensor.
    """
    recon_term = (recon - target).square().sum(dim=(1, 2)).mean()
    kl_term = kl_to_standard_normal(mu, logvar).mean()
    return recon_term + kl_weight * kl_term, recon_term, kl_term


def decoder_loss(pred_norm: torch.Tensor, target_norm: torch.Tensor) -> torch.Tensor:
    """L_TVAE_DEC = ||tau_t - tau_hat_t||^2 (normalised torque units), averaged over the batch."""
    return (pred_norm - target_norm).square().sum(-1).mean()


def num_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())

