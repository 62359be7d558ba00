"""Pure parts of experiments/ probes against hand-worked cases: promotion_vs_success.verdicts (2 m/s, 20 s, a 22 m
lane) and gait_sequence.describe."""
from __future__ import annotations

import numpy as np

from experiments.promotion_vs_success import verdicts


def test_a_robot_that_falls_at_the_second_obstacle_is_demoted_only_over_the_full_episode():
    # robot 0 falls at 10.5 m after 5.2 s (tracked until then); robot 1 walks the lane to its end, alive
    p = np.array([10.5, 21.0])
    v = verdicts(p, p.copy(), survived=np.array([0.0, 1.0]), t=np.array([5.2, 20.0]), speed=2.0,
                 first_end_m=5.9, section_m=8.0, lane_m=22.0, episode_s=20.0)
    assert v["one obstacle: promoted"] == 1.0  # both past 5.9 m
    assert v["two obstacles: promoted"] == 0.5 and v["two obstacles: demoted"] == 0.0  # 10.5 >= 0.5 * 10.4
    # the command over the full episode is 40 m, capped at the 22 m lane: 10.5 < 11 demotes robot 0
    assert v["two obstacles, full-episode demotion: promoted"] == 0.5
    assert v["two obstacles, full-episode demotion: demoted"] == 0.5


def test_gait_sequence_describe_counts_shares_modal_sequences_and_changes():
    from experiments.gait_sequence import describe

    d = describe(["BTTB", "BTTB", "TTTT"])
    assert d["bound_share"] == 4 / 12
    assert d["modal_sequence"] == "BTTB" and d["modal_share"] == 2 / 3
    assert d["changes_per_switch"] == 4 / 9  # B-T and T-B in each of the first two, none in the third
