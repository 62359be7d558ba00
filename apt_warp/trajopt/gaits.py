"""Gait schedules: when each leg touches down, as a fraction of the gait cycle.

A cycle lasts ``T = stance + swing``; every leg has exactly one stance of duration ``stance`` per
cycle, starting at ``offset * T``. That is all a gait is here, so a new gait is one line of
offsets in the project's leg order (FL, FR, HL, HR). Only trot and bound are in the paper's
dataset; the others make the gait study of SPEC 9 possible.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from apt_warp.layouts import GAIT_ID, GAITS
from robots import LEGS


@dataclass(frozen=True)
class GaitSchedule:
    name: str
    touchdown_phase: tuple[float, float, float, float]
    """Touchdown time of each leg (FL, FR, HL, HR) as a fraction of the cycle, in [0, 1)."""

    @property
    def gait_id(self) -> int:
        return GAIT_ID[self.name]

    def touchdown_s(self, period_s: np.ndarray) -> np.ndarray:
        """[N, 4] touchdown times [s] for cycle periods ``period_s`` [N] [s]."""
        return np.asarray(period_s)[:, None] * np.asarray(self.touchdown_phase)[None, :]


SCHEDULES: dict[str, GaitSchedule] = {
    "trot": GaitSchedule("trot", (0.0, 0.5, 0.5, 0.0)),  # diagonal pairs FL+HR, FR+HL
    "bound": GaitSchedule("bound", (0.0, 0.0, 0.5, 0.5)),  # front pair, then hind pair
    "pace": GaitSchedule("pace", (0.0, 0.5, 0.0, 0.5)),  # lateral pairs FL+HL, FR+HR
    "gallop": GaitSchedule("gallop", (0.0, 0.1, 0.5, 0.6)),  # transverse: each pair slightly split
    "pronk": GaitSchedule("pronk", (0.0, 0.0, 0.0, 0.0)),  # all four together
}
assert set(SCHEDULES) == set(GAITS), "every gait id in apt_warp.layouts needs a schedule"
assert len(LEGS) == 4


def get_schedule(name: str) -> GaitSchedule:
    try:
        return SCHEDULES[name]
    except KeyError:
        raise KeyError(f"unknown gait {name!r}; known gaits: {list(SCHEDULES)}") from None

