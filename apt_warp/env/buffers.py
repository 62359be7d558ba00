"""Per-env device buffers of the APT env: histories, gait schedule, foot timers, episode sums.

Every update is masked with ``torch.where`` so that no host synchronisation is needed.
"""

from __future__ import annotations

import torch

from apt_warp.layouts import GAIT_HISTORY, LATENT_DIM, NUM_HEIGHT_SAMPLES, NUM_LIDAR_BINS
from apt_warp.physics import GRAVITY_M_S2
from kernels.body_clearance import NUM_PARTS as NUM_BODY_PARTS
from kernels.rewards import NUM_REWARD_TERMS
from robots import NUM_JOINTS, NUM_LEGS, RobotSpec

HIST = 3  # slots t, t-1, t-2


def _where(mask: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return torch.where(mask.view(-1, *([1] * (a.dim() - 1))), a, b)


class EnvBuffers:
    def __init__(self, n: int, device: torch.device, spec: RobotSpec):
        z = lambda *s: torch.zeros(*s, device=device)  # noqa: E731
        self.q_default = torch.as_tensor(spec.q_default_rad, dtype=torch.float32, device=device)
        self.q_lower = torch.as_tensor(spec.q_lower_rad, dtype=torch.float32, device=device)
        self.q_upper = torch.as_tensor(spec.q_upper_rad, dtype=torch.float32, device=device)
        self.weight_N = spec.total_mass_kg * GRAVITY_M_S2
        # robot state readout
        self.lin_vel_b, self.ang_vel_b, self.gravity_b = z(n, 3), z(n, 3), z(n, 3)
        self.roll, self.pitch, self.yaw = z(n), z(n), z(n)
        self.base_height = z(n)
        self.body_clearance = z(n, NUM_BODY_PARTS)  # trunk, thighs, shanks: lowest point above the terrain [m]
        self.q_hist, self.qd_hist, self.torque_hist = z(n, HIST, NUM_JOINTS), z(n, HIST, NUM_JOINTS), z(n, HIST, NUM_JOINTS)
        self.qdd, self.q_rel = z(n, NUM_JOINTS), z(n, NUM_JOINTS)
        self.v_avg = z(n, 3)  # averaged (vx, vy, yaw rate), base frame
        # feet
        self.foot_height, self.foot_force, self.foot_force_z = z(n, NUM_LEGS), z(n, NUM_LEGS), z(n, NUM_LEGS)
        self.foot_vel, self.foot_pos_prev = z(n, NUM_LEGS, 3), z(n, NUM_LEGS, 3)
        self.contact, self.first_contact = z(n, NUM_LEGS), z(n, NUM_LEGS)
        self.air_time, self.stance_time = z(n, NUM_LEGS), z(n, NUM_LEGS)
        # actions and gait
        self.latent_hist, self.aux_hist = z(n, HIST, LATENT_DIM), z(n, HIST, NUM_JOINTS)
        self.gait_out = z(n)  # a_gait = sigmoid(logit) of the latest action; 0 after a reset
        self.psi = z(n)  # selected gait: 0 trot, 1 bound
        self.psi_hist, self.gait_out_hist = z(n, GAIT_HISTORY), z(n, GAIT_HISTORY)  # oldest first, newest last
        # how many of psi_hist's newest entries psi_bar averages (RewardConfig.gait_diversity_mean)
        self.gait_mean_count = z(n)
        # the next step reads the gait output (a 2 Hz switch instant); set by the env before each step
        # and when it packs the observation, so the policy sees 1 on the step whose logit is read
        self.is_switch = torch.zeros(n, dtype=torch.bool, device=device)
        self.fresh = torch.ones(n, dtype=torch.bool, device=device)  # no switch yet this episode
        # sensing
        self.height_samples, self.lidar = z(n, NUM_HEIGHT_SAMPLES), z(n, NUM_LIDAR_BINS)
        # commands, rewards, episodes
        self.command = z(n, 3)
        self.standing_f, self.terminated_f = z(n), z(n)
        self.terms = z(n, NUM_REWARD_TERMS)
        self.episode_sums = z(n, NUM_REWARD_TERMS)
        self.episode_term_means = z(NUM_REWARD_TERMS)
        self.commanded_distance = z(n)
        self.spawn_xy = z(n, 2)
        self.friction, self.added_mass = z(n), z(n)
        self.nonfinite_count = torch.zeros((), dtype=torch.long, device=device)

    @staticmethod
    def _push(hist: torch.Tensor, value: torch.Tensor) -> None:
        hist[:, 2] = hist[:, 1]
        hist[:, 1] = hist[:, 0]
        hist[:, 0] = value

    def apply_gait_switch(self, mean_of_episode: bool = True) -> None:
        """At switch instants psi takes the gait output's choice; the 2 Hz histories advance.
        ``mean_of_episode``: psi_bar averages this episode's choices so far (at most all 10 entries);
        False: all 10 entries from the first choice on, which fills them."""
        sw = self.is_switch
        new = (self.gait_out >= 0.5).float()
        self.psi.copy_(torch.where(sw, new, self.psi))
        for hist, value in ((self.psi_hist, new), (self.gait_out_hist, self.gait_out)):
            rolled = torch.cat([hist[:, 1:], value.view(-1, 1)], dim=1)
            filled = value.view(-1, 1).expand_as(hist)  # first choice of an episode fills the history
            hist.copy_(_where(sw & self.fresh, filled, _where(sw, rolled, hist)))
        count = (self.gait_mean_count + 1.0).clamp(max=GAIT_HISTORY) if mean_of_episode else float(GAIT_HISTORY)
        self.gait_mean_count.copy_(torch.where(sw, count, self.gait_mean_count))
        self.fresh &= ~sw

    def push_actions(self, latent: torch.Tensor, aux: torch.Tensor) -> None:
        self._push(self.latent_hist, latent)
        self._push(self.aux_hist, aux)

    def push_joint_state(self, q: torch.Tensor, qd: torch.Tensor, torque: torch.Tensor, dt: float) -> None:
        self.qdd.copy_((qd - self.qd_hist[:, 0]) / dt)
        self._push(self.q_hist, q)
        self._push(self.qd_hist, qd)
        self._push(self.torque_hist, torque)

    def update_feet(self, foot_pos: torch.Tensor, in_contact: torch.Tensor, dt: float) -> None:
        self.foot_vel.copy_((foot_pos - self.foot_pos_prev) / dt)
        self.foot_pos_prev.copy_(foot_pos)
        c = in_contact.float()
        self.first_contact.copy_(c * (1.0 - self.contact))
        self.contact.copy_(c)
        self.air_time.copy_(torch.where(in_contact, torch.zeros_like(self.air_time), self.air_time + dt))
        self.stance_time.copy_(torch.where(in_contact, self.stance_time + dt, torch.zeros_like(self.stance_time)))

    def reset(self, mask: torch.Tensor, q: torch.Tensor, foot_pos: torch.Tensor) -> None:
        """Fresh histories for the envs in ``mask``: the new pose everywhere, zero rates, actions and gait
        values (nothing of the previous episode reaches the new one's first observation)."""
        m = mask
        self.q_hist.copy_(_where(m, q.unsqueeze(1).expand_as(self.q_hist), self.q_hist))
        for buf in (self.qd_hist, self.torque_hist, self.qdd, self.v_avg, self.latent_hist, self.aux_hist,
                    self.psi, self.psi_hist, self.air_time, self.stance_time, self.first_contact, self.foot_vel,
                    self.episode_sums, self.commanded_distance, self.gait_out_hist, self.gait_out, self.is_switch,
                    self.gait_mean_count):
            buf.masked_fill_(m.view(-1, *([1] * (buf.dim() - 1))), 0)  # one kernel per buffer
        self.contact.masked_fill_(m.view(-1, *([1] * (self.contact.dim() - 1))), 1)  # spawned standing
        self.foot_pos_prev.copy_(_where(m, foot_pos, self.foot_pos_prev))
        self.fresh |= m
