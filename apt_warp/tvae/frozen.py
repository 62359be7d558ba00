"""Frozen torque decoders for RL: (latent [N,16], gait id [N]) -> tau_dec [N,12] in N m.

Both gait decoders are stacked along a leading gait axis and evaluated for every env in one
batched pass (``matmul`` with a [G, ...] weight stack), then the wanted one is picked per env with
``gather``: no Python branching, the same graph for any mix of gaits. Everything is a buffer (no
parameters, no gradients) and the forward runs under ``no_grad``.

Folded at construction, so the hot path has fewer ops:
* every LayerNorm's affine (w, b) into the linear layer that follows it;
* the torque de-normalisation (std, mean) into the output layer, so outputs are N m;
* only output token 0 (tau_t) is needed, so the last block computes attention and feed-forward
  for that token only.
The HAA rows of the output layer are zero and a fixed mask selects 0 for them, so HAA torques are
exactly 0 (the 2D data has no abduction torque; SPEC 3).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from pathlib import Path

import torch
from torch import nn

from apt_warp.layouts import DECODER_GAITS, GAIT_ID
from apt_warp.tvae.config import TVAENetConfig
from apt_warp.tvae.model import Block, TorqueDecoder

LN_EPS = 1e-5  # nn.LayerNorm default, used by the training modules


def haa_mask(torque_dim: int = 12) -> torch.Tensor:
    """True for the joints the decoder may drive (HFE, KFE), False for HAA (index 3*leg)."""
    from robots import JOINT_NAMES

    mask = torch.tensor([not n.endswith("_HAA") for n in JOINT_NAMES])
    if mask.numel() != torque_dim:
        raise ValueError(f"{torque_dim} torques but {mask.numel()} joints")
    return mask


def _fold_linear_after_ln(ln: nn.LayerNorm, lin: nn.Linear) -> tuple[torch.Tensor, torch.Tensor]:
    """(W [in, out], b [out]) such that ``xhat @ W + b == lin(ln(x))`` with xhat the unit-normalised x."""
    w = lin.weight.double() * ln.weight.double()[None, :]  # [out, in]
    b = lin.bias.double() + lin.weight.double() @ ln.bias.double()
    return w.T, b


def _stack(tensors: Sequence[torch.Tensor]) -> torch.Tensor:
    return torch.stack([t.detach().double() for t in tensors]).float().contiguous()


def _unit_ln(x: torch.Tensor, d: int) -> torch.Tensor:
    """LayerNorm without affine (folded into the next layer) over the last dim ``d``: one fused kernel.
    ``d`` is passed as a Python int so that ONNX tracing sees a constant."""
    return torch.nn.functional.layer_norm(x, (d,), eps=LN_EPS)


class FrozenDecoders(nn.Module):
    """``forward(latent [N, 16] float, gait [N] int64 (0 trot, 1 bound)) -> torque [N, 12] N m``.

    Build from trained decoders (``FrozenDecoders([trot, bound])``), from the artefact
    (:meth:`from_artifact`) or with random weights (:meth:`random_init`) to test the env before
    training. ``.to(device)`` moves it; inputs must be on the same device. Gait ids outside
    ``[0, G)`` are clamped.
    """

    def __init__(self, decoders: Sequence[TorqueDecoder], gaits: Sequence[str] = DECODER_GAITS):
        super().__init__()
        if len(decoders) != len(gaits):
            raise ValueError(f"{len(decoders)} decoders for gaits {tuple(gaits)}")
        for i, g in enumerate(gaits):
            if GAIT_ID[g] != i:
                raise ValueError(f"gait {g!r} must sit at index GAIT_ID[{g!r}] = {GAIT_ID[g]}")
        cfg: TVAENetConfig = decoders[0].cfg
        self.cfg, self.gaits = cfg, tuple(gaits)
        self.num_heads, self.num_layers = cfg.num_heads, cfg.num_layers
        nets = [d.net for d in decoders]
        # Input: z @ W_in + (b_in + frame_pos) -> tokens [G, N, K, d]
        self.register_buffer("w_in", _stack([n.from_latent.weight.T for n in nets]))  # [G, 16, d]
        self.register_buffer("b_tok", _stack([n.from_latent.bias + n.frame_pos for n in nets]).unsqueeze(1))
        for layer in range(cfg.num_layers):
            blocks: list[Block] = [n.trunk.blocks[layer] for n in nets]
            qkv = [_fold_linear_after_ln(b.ln1, b.attn.qkv) for b in blocks]
            ff1 = [_fold_linear_after_ln(b.ln2, b.ff1) for b in blocks]
            self._put(f"l{layer}_qkv", qkv)
            self._put(f"l{layer}_out", [(b.attn.out.weight.T, b.attn.out.bias) for b in blocks])
            self._put(f"l{layer}_ff1", ff1)
            self._put(f"l{layer}_ff2", [(b.ff2.weight.T, b.ff2.bias) for b in blocks])
        heads = []
        for d, n in zip(decoders, nets):
            w, b = _fold_linear_after_ln(n.trunk.ln_f, n.head)  # normalised torque
            std, mean = d.torque_norm.std.double(), d.torque_norm.mean.double()
            heads.append((w * std[None, :], b * std + mean))  # N m
        mask = haa_mask(cfg.torque_dim).to(nets[0].from_latent.weight.device)  # folded on the decoders' device
        heads = [(w * mask[None, :], b * mask) for w, b in heads]
        self._put("head", heads)
        self.register_buffer("mask", mask.view(1, -1))
        self.requires_grad_(False)
        self.eval()

    def _put(self, name: str, wb: list[tuple[torch.Tensor, torch.Tensor]]) -> None:
        self.register_buffer(f"{name}_w", _stack([w for w, _ in wb]))  # [G, in, out]
        self.register_buffer(f"{name}_b", _stack([b for _, b in wb]).unsqueeze(1))  # [G, 1, out]

    def _lin(self, name: str, x: torch.Tensor) -> torch.Tensor:
        """Per-gait linear layer on x [G, N, K, in]: one [G]-batched matmul over all N*K tokens."""
        w, b = getattr(self, f"{name}_w"), getattr(self, f"{name}_b")
        g, n, k, _ = x.shape
        return torch.baddbmm(b, x.reshape(g, n * k, -1), w).view(g, n, k, -1)

    def _block(self, layer: int, x: torch.Tensor, last: bool) -> torch.Tensor:
        g, n, k, d = x.shape
        h, dh = self.num_heads, d // self.num_heads
        qkv = self._lin(f"l{layer}_qkv", _unit_ln(x, self.cfg.d_model)).view(g, n, k, 3, h, dh)
        q, kk, v = qkv.unbind(3)  # [G, N, K, H, dh]
        if last:  # only token 0 is read out
            q, x = q[:, :, :1], x[:, :, :1]
        # K is 3: elementwise products beat tiny batched matmuls. att [G, N, Kq, Kk, H]
        att = (q.unsqueeze(3) * kk.unsqueeze(2)).sum(-1) * (1.0 / math.sqrt(dh))
        y = (att.softmax(3).unsqueeze(-1) * v.unsqueeze(2)).sum(3)  # [G, N, Kq, H, dh]
        x = x + self._lin(f"l{layer}_out", y.reshape(g, n, q.shape[2], d))
        ff = torch.nn.functional.gelu(self._lin(f"l{layer}_ff1", _unit_ln(x, self.cfg.d_model)))
        return x + self._lin(f"l{layer}_ff2", ff)

    def _all_gaits(self, latent: torch.Tensor) -> torch.Tensor:
        """[G, N, 12] N m, HAA exactly 0."""
        x = (latent @ self.w_in).unsqueeze(2) + self.b_tok  # [G, N, K, d]; latent [N, 16] is shared by the G gaits
        for layer in range(self.num_layers):
            x = self._block(layer, x, last=layer == self.num_layers - 1)
        tau = self._lin("head", _unit_ln(x[:, :, 0:1], self.cfg.d_model)).squeeze(2)  # [G, N, 12]
        return torch.where(self.mask, tau, torch.zeros_like(tau))

    def forward(self, latent: torch.Tensor, gait: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            tau = self._all_gaits(latent)
            idx = gait.long().clamp(0, len(self.gaits) - 1).view(1, -1, 1).expand(1, -1, tau.shape[-1])
            return torch.gather(tau, 0, idx).squeeze(0)

    def all_gaits(self, latent: torch.Tensor) -> torch.Tensor:
        """Every decoder's torque for every env: latent [N, 16] -> [N, G, 12] N m (G = 2: trot, bound).

        Same cost as :meth:`forward` (which computes these and picks one per env)."""
        with torch.no_grad():
            return self._all_gaits(latent).transpose(0, 1)

    # ------------------------------------------------------------------------- constructors
    @classmethod
    def from_artifact(cls, path: str | Path, device: str | torch.device = "cpu") -> "FrozenDecoders":
        """The decoders of a ``train.py --task tvae`` artefact (``apt_module.pt``)."""
        from apt_warp.tvae.artifact import load_models

        _, decoders = load_models(path, "cpu")
        return cls([decoders[g] for g in DECODER_GAITS]).to(device)

    @classmethod
    def random_init(
        cls,
        device: str | torch.device = "cpu",
        seed: int = 0,
        torque_scale_Nm: float | Sequence[float] = 10.0,
        cfg: TVAENetConfig | None = None,
    ) -> "FrozenDecoders":
        """Untrained decoders (random weights, torque std ``torque_scale_Nm``): an env-test stub."""
        cfg = cfg or TVAENetConfig()
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            decs = [TorqueDecoder(cfg) for _ in DECODER_GAITS]
        scale = torch.as_tensor(torque_scale_Nm, dtype=torch.float32).expand(cfg.torque_dim)
        for d in decs:
            d.torque_norm.std.copy_(scale)
        return cls(decs).to(device)

    def export_onnx(self, path: str | Path, num_envs: int = 4) -> Path:
        """Write an ONNX graph with inputs ``latent [N,16]`` float32, ``gait [N]`` int64 (N dynamic)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        dev = self.mask.device
        z = torch.zeros(num_envs, self.cfg.latent_dim, device=dev)
        gait = torch.zeros(num_envs, dtype=torch.long, device=dev)
        n = torch.export.Dim("num_envs", min=1)
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*axis name.*")  # both inputs share the env axis
            warnings.filterwarnings("ignore", category=FutureWarning)  # torch-internal deprecations
            torch.onnx.export(
                self, (z, gait), str(path), input_names=["latent", "gait"], output_names=["torque"],
                dynamic_shapes=({0: n}, {0: n}), dynamo=True, external_data=False, verbose=False,
            )
        return path
