"""Training loops of the TVAE stage: the state encoder first, then one torque decoder per gait.

Data stay on the device: every batch is ``states[rows[idx]]`` with ``idx`` a slice of a device
``randperm``; no DataLoader. The decoders are trained on latents sampled from the frozen encoder:
because the encoder is frozen and deterministic, its (mu, log sigma^2) are computed once per window
and a fresh z = mu + sigma * eps is drawn for every batch, which is the same distribution as
running the encoder inside the loop, at a fraction of the cost.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import torch

from apt_warp.tvae.config import TVAETrainConfig
from apt_warp.tvae.data import MotionTensors
from apt_warp.tvae.model import TVAE, TorqueDecoder, decoder_loss, encoder_loss, reparameterize

EpochLog = Callable[[str, int, dict], None]
"""Called as ``log(stage, epoch, scalars)`` after every epoch (epoch counted from 1)."""


@dataclass
class Windows:
    """The windows of one split: ``rows [W, 3]`` into the dataset rows, ``traj [W]`` into its table."""

    rows: torch.Tensor
    traj: torch.Tensor

    def __len__(self) -> int:
        return int(self.rows.shape[0])

    def select(self, mask: torch.Tensor) -> "Windows":
        return Windows(self.rows[mask], self.traj[mask])

    def head(self, n: int, generator: torch.Generator | None = None) -> "Windows":
        """At most ``n`` windows, a fixed random subset when there are more."""
        if len(self) <= n:
            return self
        g = generator or torch.Generator().manual_seed(0)
        idx = torch.randperm(len(self), generator=g)[:n].to(self.rows.device)
        return Windows(self.rows[idx], self.traj[idx])


def _batches(n: int, batch_size: int, max_steps: int | None, generator: torch.Generator, device):
    perm = torch.randperm(n, generator=generator, device=device)
    steps = math.ceil(n / batch_size)
    if max_steps is not None:
        steps = min(steps, max_steps)
    for i in range(steps):
        yield perm[i * batch_size : (i + 1) * batch_size]


def _fixed_generator(device, seed: int = 12345) -> torch.Generator:
    return torch.Generator(device=device).manual_seed(seed)


def encoder_epoch(
    model: TVAE,
    optim: torch.optim.Optimizer,
    data: MotionTensors,
    windows: Windows,
    cfg: TVAETrainConfig,
    generator: torch.Generator,
    on_step: Callable[[int, dict], None] | None = None,
    deadline: float | None = None,
) -> dict:
    """One pass (or ``cfg.steps_per_epoch`` steps) of encoder training; mean losses of the epoch.

    With ``deadline`` (a ``time.perf_counter()`` value) the epoch ends early once it has passed;
    the result then has ``partial=True``.
    """
    model.train()
    total = torch.zeros(3, device=data.device)
    steps, partial = 0, False
    for idx in _batches(len(windows), cfg.batch_size, cfg.steps_per_epoch, generator, data.device):
        if deadline is not None and steps and time.perf_counter() > deadline:
            partial = True
            break
        states = data.states[windows.rows[idx]]
        recon, target, mu, logvar = model(states, generator)
        loss, rec, kl = encoder_loss(recon, target, mu, logvar, cfg.kl_weight)
        optim.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.grad_clip:
            torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
        optim.step()
        total += torch.stack([loss.detach(), rec.detach(), kl.detach()])
        steps += 1
        if on_step is not None and steps % cfg.log_every_steps == 0:
            on_step(steps, {"loss": loss.item(), "recon": rec.item(), "kl": kl.item()})
    loss, rec, kl = (total / max(steps, 1)).tolist()
    return {"loss": loss, "recon": rec, "kl": kl, "steps": steps, "partial": partial}


@torch.no_grad()
def encoder_eval(model: TVAE, data: MotionTensors, windows: Windows, cfg: TVAETrainConfig, chunk: int = 8192) -> dict:
    """Encoder loss on ``windows`` with a fixed noise seed (comparable across epochs)."""
    model.eval()
    g = _fixed_generator(data.device)
    total, n = torch.zeros(3, device=data.device), 0
    for i in range(0, len(windows), chunk):
        states = data.states[windows.rows[i : i + chunk]]
        recon, target, mu, logvar = model(states, g)
        loss, rec, kl = encoder_loss(recon, target, mu, logvar, cfg.kl_weight)
        total += torch.stack([loss, rec, kl]) * states.shape[0]
        n += states.shape[0]
    loss, rec, kl = (total / max(n, 1)).tolist()
    return {"loss": loss, "recon": rec, "kl": kl}


@torch.no_grad()
def encode(model: TVAE, data: MotionTensors, windows: Windows, chunk: int = 16384):
    """(mu, logvar) [W, 16] of every window under the frozen encoder."""
    model.eval()
    mus, lvs = [], []
    for i in range(0, len(windows), chunk):
        mu, lv = model.encoder(data.states[windows.rows[i : i + chunk]])
        mus.append(mu)
        lvs.append(lv)
    if not mus:
        z = torch.zeros(0, model.cfg.latent_dim, device=data.device)
        return z, z.clone()
    return torch.cat(mus), torch.cat(lvs)


@dataclass
class LatentTargets:
    """A gait's decoder training set: frozen-encoder posteriors and the torque at t of each window."""

    mu: torch.Tensor  # [W, 16]
    logvar: torch.Tensor  # [W, 16]
    torque: torch.Tensor  # [W, 12] raw [N m]

    def __len__(self) -> int:
        return int(self.mu.shape[0])


def latent_targets(model: TVAE, data: MotionTensors, windows: Windows) -> LatentTargets:
    mu, logvar = encode(model, data, windows)
    return LatentTargets(mu, logvar, data.torques[windows.rows[:, 0]])


def decoder_epoch(
    decoder: TorqueDecoder,
    optim: torch.optim.Optimizer,
    targets: LatentTargets,
    cfg: TVAETrainConfig,
    generator: torch.Generator,
    on_step: Callable[[int, dict], None] | None = None,
    deadline: float | None = None,
) -> dict:
    """One epoch of one gait's torque decoder on latents sampled from the frozen encoder
    (``deadline`` as in :func:`encoder_epoch`)."""
    decoder.train()
    device = targets.mu.device
    total = torch.zeros((), device=device)
    steps, partial = 0, False
    for idx in _batches(len(targets), cfg.batch_size, cfg.steps_per_epoch, generator, device):
        if deadline is not None and steps and time.perf_counter() > deadline:
            partial = True
            break
        z = reparameterize(targets.mu[idx], targets.logvar[idx], generator)
        target = decoder.torque_norm.normalize(targets.torque[idx])
        loss = decoder_loss(decoder.forward_normalized(z), target)
        optim.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.grad_clip:
            torch.nn.utils.clip_grad_norm_(decoder.parameters(), cfg.grad_clip)
        optim.step()
        total += loss.detach()
        steps += 1
        if on_step is not None and steps % cfg.log_every_steps == 0:
            on_step(steps, {"loss": loss.item()})
    return {"loss": (total / max(steps, 1)).item(), "steps": steps, "partial": partial}


@torch.no_grad()
def decoder_eval(decoder: TorqueDecoder, targets: LatentTargets, sample: bool = True, chunk: int = 16384) -> dict:
    """Loss (normalised units) and torque RMSE [N m], overall and per joint, on ``targets``.

    ``sample=True`` decodes z ~ q(z|s) with a fixed noise seed (as in training); ``False`` decodes mu.
    """
    decoder.eval()
    device = targets.mu.device
    g = _fixed_generator(device)
    sq_norm = torch.zeros((), device=device, dtype=torch.float64)
    sq_nm = torch.zeros(decoder.cfg.torque_dim, device=device, dtype=torch.float64)
    for i in range(0, len(targets), chunk):
        mu, lv = targets.mu[i : i + chunk], targets.logvar[i : i + chunk]
        z = reparameterize(mu, lv, g) if sample else mu
        pred_n = decoder.forward_normalized(z)
        tgt = targets.torque[i : i + chunk]
        sq_norm += (pred_n - decoder.torque_norm.normalize(tgt)).square().sum().double()
        sq_nm += (decoder.torque_norm.denormalize(pred_n) - tgt).square().sum(0).double()
    n = max(len(targets), 1)
    per_joint = (sq_nm / n).sqrt()
    return {
        "loss": (sq_norm / n).item(),
        "rmse_Nm": math.sqrt(float(sq_nm.sum()) / (n * decoder.cfg.torque_dim)),
        "rmse_per_joint_Nm": per_joint.tolist(),
    }
