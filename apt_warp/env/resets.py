"""Masked resets of :class:`apt_warp.env.env.AptEnv`: the curriculum's promote/demote, new commands,
the spawn pose with its joint and velocity noise, or a dataset frame (``--reference-init``), and
the reset worlds' sensors. One block of uniform draws per env per reset, by use (``U_*``), so the
stream does not depend on which worlds reset. A mixin."""

from __future__ import annotations

import torch

from apt_warp.env.commands import RESAMPLE_DRAWS
from robots import NUM_JOINTS
from terrains.config import TYPE_ID

# uniform draws per env at every reset (AptEnv._reset), by use
U_WRAP, U_COMMANDS, U_YAW = 0, slice(1, 1 + RESAMPLE_DRAWS), 1 + RESAMPLE_DRAWS
U_JOINT_NOISE = slice(U_YAW + 1, U_YAW + 1 + NUM_JOINTS)
U_BASE_VEL = slice(U_JOINT_NOISE.stop, U_JOINT_NOISE.stop + 2)
RESET_DRAWS = U_BASE_VEL.stop
U_REF, U_REF_FRAME = RESET_DRAWS, RESET_DRAWS + 1  # drawn only with reference frames (the default stream stays)
RESET_DRAWS_WITH_REFERENCE = U_REF_FRAME + 1


class ResetMixin:
    def _reset(self, mask: torch.Tensor, first: bool = False) -> None:
        """Reset the envs where ``mask`` [N] bool is true (``first``: the constructor's reset of all,
        which has no episode to score). The random numbers are drawn here, the rest is graphable."""
        torch.rand(self._reset_u.shape, generator=self.gen, device=self.device, out=self._reset_u)
        self._reset_mask.copy_(mask)
        if first:
            self._reset_masked(score=False)
        else:
            self.graphs.run("reset", self._reset_masked)

    def _reset_masked(self, score: bool = True) -> None:
        """Curriculum (``score``: move the envs' levels by their episode), commands, pose of the envs in
        ``_reset_mask``, from the draws in ``_reset_u``; then their sensors and fresh buffers."""
        b, cfg, n, mask, u = self.b, self.cfg, self.num_envs, self._reset_mask, self._reset_u
        r = cfg.randomization
        high_stairs = None
        if self.curriculum is not None:
            if score:
                displacement = self.sim.base_pos_w[:, :2] - b.spawn_xy
                commanded = b.commanded_distance
                if self.curriculum.cfg.demote_over_full_episode:  # the rest of the episode at today's command
                    left_s = (cfg.episode_length_s - self.episode_length_buf * cfg.policy_dt_s).clamp(min=0.0)
                    commanded = commanded + self.commands.vel[:, :2].norm(dim=1) * left_s
                self.curriculum.update_masked(mask, displacement, commanded, u[:, U_WRAP])
                self.curriculum.env_level.clamp_(max=self._level_cap)
            origins = self.curriculum.origins()
            high_stairs = (self.curriculum.env_type_id == TYPE_ID["stairs"]) & (
                self.curriculum.env_level >= cfg.commands.high_stairs_min_level)
        else:
            origins = torch.zeros(n, 3, device=self.device)
        new_commands = mask
        if self._resample_steps is not None:  # running episodes get new commands every resample_s
            due = (self.episode_length_buf % self._resample_steps == 0) & (self.episode_length_buf > 0)
            new_commands = mask | due
        self.commands.resample(new_commands, high_stairs, u[:, U_COMMANDS])

        q = self.sim.default_joint_q.expand(n, -1).clone()
        q[:, :3] = origins
        q[:, 2] += self.spec.nominal_base_height_m
        yaw = r.init_yaw_range_rad[0] + (r.init_yaw_range_rad[1] - r.init_yaw_range_rad[0]) * u[:, U_YAW]
        q[:, 3:7] = torch.stack([torch.zeros_like(yaw), torch.zeros_like(yaw), torch.sin(yaw / 2), torch.cos(yaw / 2)], 1)
        noise = r.init_joint_noise_rad * (2 * u[:, U_JOINT_NOISE] - 1)
        q[:, 7:] = torch.clamp(q[:, 7:] + noise, b.q_lower, b.q_upper)
        qd = torch.zeros(n, self.sim.dof_stride, device=self.device)
        qd[:, :2] = r.init_base_vel_noise_m_s * (2 * u[:, U_BASE_VEL] - 1)
        if self._reference is not None:
            self._reference_state(mask, u, yaw, origins, q, qd)
        # lift each reset world so that its lowest foot (after the joint noise) clears the terrain
        self.sim.place(mask, q)
        self._launch_terrain_heights()
        lift = (r.spawn_foot_clearance_m - b.foot_height.amin(dim=1)).clamp(min=0.0)
        q[:, 2] += torch.where(mask, lift, torch.zeros_like(lift))
        self.sim.reset_worlds(mask, q, qd)
        b.spawn_xy.copy_(torch.where(mask.view(-1, 1), q[:, :2], b.spawn_xy))
        self._read_sensors(moved=self.sim.reset_mask_wp)
        b.reset(mask, self.sim.q, self.sim.foot_pos_w)
        self.episode_length_buf.masked_fill_(mask, 0)

    def _reference_state(self, mask, u, yaw, origins, q, qd) -> None:
        """The share ``reference_init_share`` of the reset worlds starts from a random dataset frame
        (those whose frame is faster than the command range allows keep the default stance); their
        command becomes the frame's speed, straight ahead."""
        f, c, b = self._reference, self.commands, self.b
        k = (u[:, U_REF_FRAME] * f.count).long().clamp(max=f.count - 1)
        speed = f.speed[k]
        ref = mask & (u[:, U_REF] < self.cfg.randomization.reference_init_share) & (speed <= c.vx_max)
        ref_q, ref_qd = f.sim_state(k, yaw, origins)
        ref_q[:, 7:] = torch.clamp(ref_q[:, 7:], b.q_lower, b.q_upper)
        q.copy_(torch.where(ref.view(-1, 1), ref_q, q))
        qd.copy_(torch.where(ref.view(-1, 1), ref_qd, qd))
        c.vel[:, 0] = torch.where(ref, speed, c.vel[:, 0])
        c.vel[:, 1] = torch.where(ref, torch.zeros_like(speed), c.vel[:, 1])
        c.heading.copy_(torch.where(ref, yaw, c.heading))
        c.standing.copy_(c.standing & ~ref)
