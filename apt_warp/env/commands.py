"""Velocity commands (SPEC 6): vx, vy, heading with yaw-rate tracking; all on the device, no syncs."""

from __future__ import annotations

import math

import torch

from apt_warp.env.config import CommandConfig


RESAMPLE_DRAWS = 6  # uniform draws per env that one resample consumes (vx, stairs vx, vy, heading x 2, standing)


class CommandSampler:
    """Holds per-env (vx, vy, heading) and turns heading into a yaw-rate command every step."""

    def __init__(self, cfg: CommandConfig, num_envs: int, device, generator: torch.Generator):
        self.cfg = cfg
        self.device = device
        self.gen = generator
        self.vel = torch.zeros(num_envs, 3, device=device)  # (vx, vy, yaw rate) base frame
        self.heading = torch.zeros(num_envs, device=device)  # [rad], world
        self.standing = torch.zeros(num_envs, dtype=torch.bool, device=device)
        # vx curriculum state (CommandConfig.vx_curriculum): the current top of the vx range [m/s] and the
        # tracking [s] and time [s] of the episodes ended since the last update; 0-d device tensors, no syncs
        top = cfg.vx_curriculum_init_max_m_s if cfg.vx_curriculum else cfg.vx_range_m_s[1]
        self.vx_max = torch.tensor(float(top), device=device)
        self.tracked_s = torch.zeros((), device=device)
        self.episode_s = torch.zeros((), device=device)

    def resample(self, mask: torch.Tensor, high_stairs: torch.Tensor | None = None,
                 u: torch.Tensor | None = None) -> None:
        """New commands where ``mask`` is true; ``high_stairs`` [N] bool limits vx on high stairs.
        ``u``: [N, RESAMPLE_DRAWS] uniform [0, 1) draws to use (default: from the generator)."""
        c, n = self.cfg, mask.shape[0]
        if u is None:
            u = torch.rand(n, RESAMPLE_DRAWS, generator=self.gen, device=self.device)
        uniform = lambda k, lo, hi: lo + (hi - lo) * u[:, k]  # noqa: E731
        vx = uniform(0, c.vx_range_m_s[0], self.vx_max)
        if high_stairs is not None:
            vx = torch.where(high_stairs, uniform(1, *c.high_stairs_vx_range_m_s), vx)
        vy = uniform(2, *c.vy_range_m_s)
        heading = uniform(3, *c.heading_range_rad)
        fast = vx > c.fast_vx_m_s
        vy = torch.where(fast, torch.zeros_like(vy), vy)
        heading = torch.where(fast, uniform(4, *c.fast_heading_range_rad), heading)
        stand = u[:, 5] < c.standing_probability
        vx = torch.where(stand, torch.zeros_like(vx), vx)
        vy = torch.where(stand, torch.zeros_like(vy), vy)
        self.vel[:, 0] = torch.where(mask, vx, self.vel[:, 0])
        self.vel[:, 1] = torch.where(mask, vy, self.vel[:, 1])
        self.heading.copy_(torch.where(mask, heading, self.heading))
        self.standing.copy_(torch.where(mask, stand, self.standing))

    def record_episodes(self, done: torch.Tensor, tracking_s: torch.Tensor, duration_s: torch.Tensor) -> None:
        """Add the ended episodes' vx tracking (the S3 lin-vel kernel integrated over the episode [s]) and
        durations [s] to the curriculum's tally."""
        if self.cfg.vx_curriculum:
            d = done.float()
            self.tracked_s += (tracking_s * d).sum()
            self.episode_s += (duration_s * d).sum()

    def update_vx_curriculum(self) -> None:
        """Raise the top of the vx range by one step if the tallied episodes tracked well; clear the tally."""
        c = self.cfg
        if not c.vx_curriculum:
            return
        good = (self.episode_s > 0) & (self.tracked_s > c.vx_curriculum_threshold * self.episode_s)
        self.vx_max.copy_(torch.where(good, (self.vx_max + c.vx_curriculum_step_m_s).clamp(max=c.vx_range_m_s[1]),
                                      self.vx_max))
        self.tracked_s.zero_()
        self.episode_s.zero_()

    def state_dict(self) -> dict:
        return {k: getattr(self, k).clone() for k in ("vel", "heading", "standing", "vx_max", "tracked_s", "episode_s")}

    def load_state_dict(self, state: dict) -> None:
        for k, v in state.items():  # checkpoints from before the vx curriculum hold only the first three
            getattr(self, k).copy_(v)

    def update_yaw_rate(self, base_yaw: torch.Tensor) -> None:
        """Yaw-rate command that turns the base toward the commanded heading."""
        c = self.cfg
        err = torch.remainder(self.heading - base_yaw + math.pi, 2 * math.pi) - math.pi
        rate = torch.clamp(c.heading_kp * err, -c.max_yaw_rate_rad_s, c.max_yaw_rate_rad_s)
        self.vel[:, 2] = torch.where(self.standing, torch.zeros_like(rate), rate)

    def standing_mode(self) -> torch.Tensor:
        """[N] bool: small commands (S3 'standing mode')."""
        small = self.vel[:, :2].norm(dim=1) < self.cfg.standing_speed_m_s
        return small & (self.vel[:, 2].abs() < self.cfg.standing_speed_m_s)
