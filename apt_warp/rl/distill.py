"""DAgger distillation of the teacher's exteroceptive latent onto the student encoder (paper:
"Distillation of exteroception latent using teacher-student framework"; SPEC 8).

At every policy step the student encodes (depth stack, LiDAR, proprioception) to a 32-d latent and
the frozen teacher actor acts on it (:meth:`AptActor.act_from_normalized`): the student drives,
so it learns on the states its own mistakes lead to (DAgger). The label is the teacher encoder's
latent of the privileged height samples at the same step. The loss is the MSE between the two,
summed over ``gradient_length`` steps and then backpropagated through the GRU over those steps
(truncated BPTT); the state is detached after each update. Why not rsl-rl's ``Distillation``: it
distils actions of size ``num_actions`` from a rollout storage (SPEC 11), while the student here
regresses the 32-d latent, online, so no rollout of depth stacks (200 kB per env and step) is stored.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F
from tensordict import TensorDict

from apt_warp.layouts import EXTERO
from apt_warp.rl.models import AptActor
from apt_warp.rl.student import StudentEncoder


@dataclass(frozen=True)
class DistillConfig:
    learning_rate: float = 1e-3
    """Adam step size (not in the paper; the usual value for such regressions)."""
    gradient_length: int = 24
    """Policy steps per truncated-BPTT window and optimiser step."""
    max_grad_norm: float = 1.0

    def __post_init__(self) -> None:
        if not self.learning_rate > 0 or self.gradient_length < 1 or not self.max_grad_norm > 0:
            raise ValueError(f"learning_rate and max_grad_norm must be > 0 and gradient_length >= 1, got {self}")


def student_inputs(obs: TensorDict, cfg) -> tuple[torch.Tensor | None, torch.Tensor | None, torch.Tensor]:
    """(depth stack, LiDAR bins, policy group) from the env's observation groups, with None for the
    sensor the student's variant (``StudentEncoderConfig``) does not read."""
    depth = obs["depth"] if cfg.use_depth and "depth" in obs.keys() else None
    lidar = obs["extero"][..., EXTERO["lidar"]] if cfg.use_lidar else None
    return depth, lidar, obs["policy"]


class LatentDistillation:
    """``act(obs)`` -> actions for the env (and the step's loss kept for the window);
    ``process_env_step(dones)`` after ``env.step``: resets the done envs' GRU state and, every
    ``gradient_length`` steps, takes an optimiser step and returns the window's mean loss."""

    def __init__(self, actor: AptActor, student: StudentEncoder, cfg: DistillConfig | None = None) -> None:
        self.cfg = cfg or DistillConfig()
        self.actor, self.student = actor, student
        actor.eval()
        for p in actor.parameters():
            p.requires_grad_(False)
        self.optimizer = torch.optim.Adam(student.parameters(), lr=self.cfg.learning_rate)
        self._loss: torch.Tensor | None = None
        self._steps = 0

    def act(self, obs: TensorDict) -> torch.Tensor:
        # copies: the env rewrites its observation buffers in place at every step, and the window's
        # backward pass still needs these inputs
        z = self.student(*(None if t is None else t.clone() for t in student_inputs(obs, self.student.cfg)))
        with torch.no_grad():  # the teacher's estimator and normaliser run once for label and action
            p, e = self.actor.normalized_parts(obs)
            target = self.actor.extero_encoder(e)
            actions = self.actor.act_from_normalized(p, z.detach())
        loss = F.mse_loss(z, target)
        self._loss = loss if self._loss is None else self._loss + loss
        return actions

    def process_env_step(self, dones: torch.Tensor) -> float | None:
        self.student.reset(dones.view(-1).float())
        self._steps += 1
        if self._steps % self.cfg.gradient_length:
            return None
        loss = self._loss / self.cfg.gradient_length
        self.optimizer.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(self.student.parameters(), self.cfg.max_grad_norm)
        self.optimizer.step()
        self.student.detach_hidden_state()
        self._loss = None
        return float(loss.detach())


class StudentPolicy:
    """Inference with the student in the loop: ``policy(obs)`` -> the frozen teacher actor's deterministic
    action on the student's latent (no gradient); ``reset(dones)`` clears the GRU state of the done envs
    (call it after every ``env.step``; rsl-rl's inference-policy convention). ``actor``: the training-time
    :class:`AptActor` or its export copy (``AptActorExport``); both have ``act_from_extero_latent``."""

    def __init__(self, actor: nn.Module, student: StudentEncoder) -> None:
        self.actor, self.student = actor.eval(), student.eval()
        self.student.reset()

    def __call__(self, obs: TensorDict) -> torch.Tensor:
        inputs = student_inputs(obs, self.student.cfg)
        with torch.no_grad():
            return self.actor.act_from_extero_latent(inputs[-1], self.student(*inputs))

    def reset(self, dones: torch.Tensor) -> None:
        self.student.reset(dones.view(-1).float())
