"""What :class:`apt_warp.env.env.AptEnv` logs (``extras["log"]``): the episode sums per reward term,
why episodes end (and which body part a leg collision hit), the curriculum, gait and torque shares;
kept in one device vector so the CUDA-graphed step copies it once. A mixin."""

from __future__ import annotations

import torch

from kernels.rewards import REWARD_TERMS
from kernels.terminations import CLEARANCE_END_KEYS, EPISODE_END_KEYS
from terrains.curriculum import LEVEL_BY_TYPE_PREFIX, LEVEL_SHARE_PREFIX

EPISODE_REWARD_KEYS = tuple(f"Episode_Reward/{name}" for name, _ in REWARD_TERMS)


class LogMixin:
    def _log_values(self, done: torch.Tensor) -> None:
        """The step's log scalars into ``_log_vec`` (names: ``_log_keys``), on the device: part of the
        graphed post-physics segment. Episode means of every reward term are per second of episode and
        change only when episodes end."""
        b = self.b
        count = done.float().sum()
        seconds = torch.clamp(self.episode_length_buf.float() * self.cfg.policy_dt_s, min=self.cfg.policy_dt_s)
        per_s = (b.episode_sums * done.float().view(-1, 1) / seconds.view(-1, 1)).sum(dim=0) / torch.clamp(count, min=1)
        b.episode_term_means.copy_(torch.where(count > 0, per_s, b.episode_term_means))
        rules = (self._term_reason.unsqueeze(1) >> self._reason_bits) & 1
        hit = self._term_part >= 0
        kind = (self._part_kind[self._term_part.clamp(min=0)].unsqueeze(1) == self._kind_ids) & hit.unsqueeze(1)
        ends = torch.cat([self._time_out.unsqueeze(1), rules.bool(), kind], dim=1) & done.unsqueeze(1)
        self._end_shares.copy_(torch.where(count > 0, ends.float().sum(dim=0) / torch.clamp(count, min=1),
                                           self._end_shares))
        # |tau_dec| against |tau_dec| + |rest of the applied torque| (PD part and clipping), per env
        tau_dec = self.sim.tau_dec.abs().sum(dim=1)
        tau_rest = (self.sim.torque - self.sim.tau_dec).abs().sum(dim=1)
        scalars = {
            "Gait/bound_fraction": b.psi.mean(),
            "Torque/decoder_share": (tau_dec / torch.clamp(tau_dec + tau_rest, min=1e-6)).mean(),
            "Env/nonfinite_resets_total": b.nonfinite_count.float(),
            "Env/terminated_fraction": b.terminated_f.mean(),
            # worlds whose last policy step dropped contacts or hit a solver limit (SimConfig.print_solver_warnings)
            "Env/solver_overflow_fraction": (self.sim.overflow_mask != 0).float().mean(),
            "Curriculum/command_vx_max_m_s": self.commands.vx_max,
        }
        if self.curriculum is not None:
            scalars["Curriculum/terrain_mean_level"] = self.curriculum.mean_level()
            # of the envs that reset most recently, the shares the rule promoted / demoted (level-0 demotions count)
            scalars["Curriculum/promoted_share"] = self.curriculum.promoted_share
            scalars["Curriculum/demoted_share"] = self.curriculum.demoted_share
            # where the envs are: per type (mean level index) and over the levels (shares), for the ledger
            c = self.curriculum
            scalars.update(zip((f"{LEVEL_BY_TYPE_PREFIX}{t}" for t in c.type_names), c.type_mean_levels().unbind()))
            scalars.update(zip((f"{LEVEL_SHARE_PREFIX}{k}" for k in range(c.num_levels)), c.level_shares().unbind()))
        scalars.update(zip((*EPISODE_END_KEYS, *CLEARANCE_END_KEYS), self._end_shares.unbind()))
        self._log_keys = [*EPISODE_REWARD_KEYS, *scalars]
        torch.cat([b.episode_term_means, torch.stack(list(scalars.values()))], out=self._log_vec)

    def _log(self) -> dict:
        """``extras["log"]``: this step's scalars, as views of one fresh copy (the logger keeps every step's)."""
        log = dict(zip(self._log_keys, self._log_vec.clone().unbind()))
        log["Curriculum/penalty_scale"] = self.penalty_scale()
        return log
