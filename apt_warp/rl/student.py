"""The student's exteroceptive encoder (paper: "Student exteroceptive network", table S5; SPEC 8).

It replaces the teacher's height-map encoder: from a stack of depth images, the 2D LiDAR profile
and the proprioception (which carries the action histories) it regresses the teacher's 32-d
exteroceptive latent, which the frozen actor then reads in its place. Data flow::

    depth stack [N, 10, 58, 87] --CNN (32, 64 ch; 5, 3 kernels; stride 1; LeakyReLU; MaxPool)-->
        flatten --Linear--> 128
    128 ++ LiDAR 45 ++ proprio 171 --MLP 256-128-64 (LeakyReLU)--> 32 --GRU 512--> Linear --tanh--> 32

The variants of the paper's sensor ablation drop a branch: ``use_depth=False`` (LiDAR only) has no
CNN, ``use_lidar=False`` (depth only) no LiDAR input. The recurrent state lives in rsl-rl's ``RNN``
module, one state per env: :meth:`reset` clears the done envs, :meth:`detach_hidden_state` cuts the
gradient (truncated backpropagation through time, as rsl-rl's ``Distillation`` does for actions).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import torch
import torch.nn as nn
from rsl_rl.modules import CNN, MLP, RNN

from apt_warp.layouts import DEPTH_FRAMES, DEPTH_OBS_HW, EXTERO_LATENT_DIM, POLICY


@dataclass(frozen=True)
class StudentEncoderConfig:
    """Table S5, plus the input sizes (SPEC 8)."""

    depth_frames: int = DEPTH_FRAMES
    """Depth images stacked as CNN channels, newest first."""
    depth_hw: tuple[int, int] = DEPTH_OBS_HW
    """Height and width of the depth images the CNN sees [px] (the env's "depth" group,
    :func:`apt_warp.env.observations.preprocess_depth`)."""
    cnn_channels: tuple[int, ...] = (32, 64)
    cnn_kernels: tuple[int, ...] = (5, 3)
    cnn_embedding_dim: int = 128
    mlp_hidden_dims: tuple[int, ...] = (256, 128, 64)
    mlp_embedding_dim: int = 32
    gru_hidden_dim: int = 512
    lidar_dim: int = 45
    proprio_dim: int = POLICY.dim
    """The actor's policy group (proprioception, action and gait histories), 171."""
    use_depth: bool = True
    use_lidar: bool = True

    def __post_init__(self) -> None:
        if not (self.use_depth or self.use_lidar):
            raise ValueError("the student needs at least one exteroceptive input (use_depth or use_lidar)")
        if len(self.cnn_channels) != len(self.cnn_kernels):
            raise ValueError(f"cnn_channels {self.cnn_channels} and cnn_kernels {self.cnn_kernels} differ in length")
        if self.depth_frames < 1 or min(self.depth_hw) < 1:
            raise ValueError(f"depth_frames and depth_hw must be positive, got {self.depth_frames}, {self.depth_hw}")


class StudentEncoder(nn.Module):
    """``forward(depth [N, F, h, w] | None, lidar [N, 45] | None, proprio [N, 171])`` -> latent [N, 32] in
    (-1, 1), one step of N envs."""

    is_recurrent = True

    def __init__(self, cfg: StudentEncoderConfig | None = None) -> None:
        super().__init__()
        self.cfg = c = cfg or StudentEncoderConfig()
        width = c.proprio_dim + (c.lidar_dim if c.use_lidar else 0)
        if c.use_depth:
            self.cnn = CNN(c.depth_hw, c.depth_frames, list(c.cnn_channels), list(c.cnn_kernels), stride=1,
                           activation="lrelu", max_pool=True)
            self.cnn_head = nn.Linear(self.cnn.output_dim, c.cnn_embedding_dim)
            width += c.cnn_embedding_dim
        self.mlp = MLP(width, c.mlp_embedding_dim, list(c.mlp_hidden_dims), activation="lrelu")
        self.rnn = RNN(c.mlp_embedding_dim, c.gru_hidden_dim, num_layers=1, type="gru")
        self.head = nn.Linear(c.gru_hidden_dim, EXTERO_LATENT_DIM)

    def embed(self, depth: torch.Tensor | None, lidar: torch.Tensor | None, proprio: torch.Tensor) -> torch.Tensor:
        """The MLP's 32-d input to the GRU; any leading axes (time, env) are kept."""
        c, lead = self.cfg, proprio.shape[:-1]
        parts = [proprio]
        if c.use_lidar:
            if lidar is None:
                raise ValueError("this student reads the LiDAR (use_lidar=True): pass lidar")
            parts.append(lidar)
        if c.use_depth:
            if depth is None:
                raise ValueError("this student reads depth images (use_depth=True): pass depth")
            z = self.cnn_head(self.cnn(depth.reshape(-1, c.depth_frames, *c.depth_hw)))
            parts.append(z.reshape(*lead, -1))
        return self.mlp(torch.cat(parts, dim=-1))

    def forward(self, depth: torch.Tensor | None, lidar: torch.Tensor | None, proprio: torch.Tensor) -> torch.Tensor:
        """One step of every env; the GRU state advances (it keeps its graph until :meth:`detach_hidden_state`)."""
        return torch.tanh(self.head(self.rnn(self.embed(depth, lidar, proprio)).squeeze(0)))

    def reset(self, dones: torch.Tensor | None = None, hidden_state: torch.Tensor | None = None) -> None:
        """Clear the recurrent state of the envs where ``dones`` is 1; with no ``dones``, set the whole
        state to ``hidden_state`` (None: a fresh start). Out of place (rsl-rl's RNN zeroes in place), so
        a state still in an unfinished backpropagation window can be reset."""
        h = self.rnn.hidden_state
        if dones is None or h is None:
            self.rnn.reset(None, hidden_state if dones is None else None)
            return
        self.rnn.hidden_state = h * (1.0 - dones.to(h.dtype)).view(1, -1, 1)

    def detach_hidden_state(self, dones: torch.Tensor | None = None) -> None:
        """Cut the gradient at the current state (of the ``dones`` envs only, if given): the truncation
        point of the backpropagation through time."""
        self.rnn.detach_hidden_state(dones)

    def get_hidden_state(self) -> torch.Tensor | None:
        """The GRU state [1, N, 512] (None before the first step)."""
        return self.rnn.hidden_state

    def as_onnx(self) -> nn.Module:
        return StudentEncoderExport(self)


class StudentEncoderExport(nn.Module):
    """Stateless copy for export: ``forward(depth, lidar, proprio [N, 171], h [1, N, 512]) -> (latent [N, 32],
    h_next [1, N, 512])``; the GRU state is an input and an output (zeros at an episode's start), not kept.
    ``depth`` / ``lidar`` are ignored (may be None) where the variant does not read them."""

    def __init__(self, student: StudentEncoder) -> None:
        super().__init__()
        self.student = copy.deepcopy(student).cpu().eval()
        self.student.rnn.hidden_state = None
        self.cfg = self.student.cfg

    def forward(self, depth: torch.Tensor | None, lidar: torch.Tensor | None, proprio: torch.Tensor,
                h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        s = self.student
        out, h_next = s.rnn.rnn(s.embed(depth, lidar, proprio).unsqueeze(0), h)
        return torch.tanh(s.head(out.squeeze(0))), h_next
