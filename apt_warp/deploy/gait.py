"""The 2 Hz gait schedule of N robots: which policy steps read the gait output, the held gait psi,
and the two 10-entry gait histories the policy observes (the env's EnvBuffers.apply_gait_switch)."""

from __future__ import annotations

import numpy as np

from apt_warp.layouts import GAIT_HISTORY


class GaitSchedule:
    """Per robot: steps since its episode began, the held gait ``psi`` (0 trot, 1 bound), the last
    gait output ``a_gait`` and the histories of psi and a_gait at the switch instants (oldest first)."""

    def __init__(self, num_robots: int, period_steps: int = 50, threshold: float = 0.5) -> None:
        self.period_steps, self.threshold = int(period_steps), float(threshold)
        self.step = np.zeros(num_robots, dtype=np.int64)
        self.psi = np.zeros(num_robots)
        self.gait_output = np.zeros(num_robots)
        self.psi_history = np.zeros((num_robots, GAIT_HISTORY))
        self.gait_output_history = np.zeros((num_robots, GAIT_HISTORY))
        self.fresh = np.ones(num_robots, dtype=bool)  # no switch yet this episode

    def reset(self, mask: np.ndarray) -> None:
        """Episode start for ``mask`` [N] bool: step 0, trot held, zero gait output and histories."""
        for a in (self.step, self.psi, self.gait_output, self.psi_history, self.gait_output_history):
            a[mask] = 0
        self.fresh[mask] = True

    def switch_due(self) -> np.ndarray:
        """[N] bool: this step's gait output sets psi (steps 0, 50, 100, ... of an episode)."""
        return self.step % self.period_steps == 0

    def advance(self, a_gait: np.ndarray) -> None:
        """Take this step's gait output [N]: at a switch instant psi = (a_gait >= threshold) and both
        histories shift one slot towards index 0 (the episode's first instant fills all slots); then
        the step count advances."""
        due = self.switch_due()
        choice = (a_gait >= self.threshold).astype(np.float64)
        self.psi = np.where(due, choice, self.psi)
        for hist, value in ((self.psi_history, choice), (self.gait_output_history, a_gait)):
            rolled = np.concatenate([hist[:, 1:], value[:, None]], axis=1)
            filled = np.repeat(value[:, None], hist.shape[1], axis=1)
            hist[:] = np.where((due & self.fresh)[:, None], filled, np.where(due[:, None], rolled, hist))
        self.fresh &= ~due
        self.gait_output = np.asarray(a_gait, dtype=np.float64).copy()
        self.step += 1
