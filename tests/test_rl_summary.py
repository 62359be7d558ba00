"""TrainingSummary: rates and window means against hand arithmetic."""

import pytest

from apt_warp.rl.summary import TrainingSummary


def test_rates_and_window_means_match_hand_arithmetic():
    s = TrainingSummary(samples_per_iteration=1000, window=2)
    s.record(0, collect_s=3.0, learn_s=1.0, mean_reward=None, mean_episode_length=None,
             extras={"Gait/bound_fraction": 0.0, "Curriculum/terrain_mean_level": 1.0, "/not/quoted": 9.0})
    s.record(1, 0.5, 0.5, 2.0, 100.0, {"Gait/bound_fraction": 0.2, "Curriculum/terrain_mean_level": 2.0})
    s.record(2, 1.5, 0.5, 4.0, 300.0, {"Gait/bound_fraction": 0.6})
    d = s.to_dict("cpu")
    assert d["samples_this_run"] == 3000
    assert d["samples_per_s_end_to_end"] == pytest.approx(3000 / 7.0)
    assert d["samples_per_s_collection"] == pytest.approx(3000 / 5.0)
    assert d["samples_per_s_end_to_end_after_first"] == pytest.approx(2000 / 3.0)
    means = d["last_2_iterations_mean"]
    assert means["bound_fraction"] == pytest.approx(0.4)
    assert means["terrain_mean_level"] == pytest.approx(2.0)  # only iteration 1 of the window has it
    assert means["mean_reward"] == pytest.approx(3.0) and means["mean_episode_length"] == pytest.approx(200.0)
    assert "not_quoted" not in str(d)


def test_the_wall_rate_counts_the_clock_between_rows_and_names_what_the_timers_miss():
    s = TrainingSummary(samples_per_iteration=1000)
    s.started_s = 100.0
    s.record(0, 3.0, 1.0, None, None, {}, now_s=104.0)
    s.add_time("log_s", 0.25)
    s.add_time("save_s", 0.5)
    s.record(1, 0.5, 0.5, None, None, {}, now_s=105.75)  # 1.0 timed + 0.75 after iteration 0's timers
    s.add_time("log_s", 0.25)
    s.record(2, 1.5, 0.5, None, None, {}, now_s=108.25)  # 2.0 timed + 0.5
    s.add_time("log_s", 0.25)  # the last row's own logging falls after the last clock reading
    d = s.to_dict("cpu")
    assert [r["at_s"] for r in d["per_iteration"]] == [4.0, 5.75, 8.25]
    assert d["samples_per_s_wall"] == pytest.approx(2000 / 4.25)
    assert d["wall_s_per_iteration"] == pytest.approx(4.25 / 2)
    assert d["outside_loop_timers_s_per_iteration"] == pytest.approx((4.25 - 3.0) / 2)
    assert d["log_s_per_iteration"] == pytest.approx(0.5 / 2)
    assert d["save_s_per_iteration"] == pytest.approx(0.5 / 2) and d["saves"] == 1
    assert d["samples_per_s_wall"] < d["samples_per_s_end_to_end_after_first"]


def test_rows_without_a_clock_reading_give_no_wall_rate():
    s = TrainingSummary(samples_per_iteration=10)
    for it in range(2):
        s.record(it, 1.0, 1.0, None, None, {})
    for row in s.iterations:
        del row["at_s"]  # a summary from before the clock was recorded
    assert "samples_per_s_wall" not in s.to_dict("cpu")


def test_pooled_extras_is_the_mean_of_every_entrys_values_concatenated():
    import numpy as np
    import torch

    from apt_warp.rl.runner import pooled_extras

    entries = [{"a": torch.tensor(1.0), "b": torch.tensor([1.0, 2.0, 3.0]), "c": 0.5},
               {"a": torch.tensor(4.0), "c": 1.5},  # "b" missing here
               {"a": torch.tensor(7.0), "b": torch.tensor([5.0]), "c": 2},
               {"d": torch.tensor([1, 2], dtype=torch.int64)}]
    got = pooled_extras(entries, "cpu")
    assert list(got) == ["a", "b", "c", "d"]  # first-seen order, as the stock log iterates
    assert got["a"].item() == 4.0 and got["c"].item() == pytest.approx(np.mean([0.5, 1.5, 2.0]), rel=1e-7)
    assert got["b"].item() == np.mean([1.0, 2.0, 3.0, 5.0])  # pooled over values, not a mean of entry means
    assert got["d"].item() == 1.5 and got["d"].dtype == torch.float32  # ints promote with rsl-rl's float32 start
    assert all(v.shape == (1,) and v.device.type == "cpu" for v in got.values())
    assert pooled_extras([], "cpu") == {}
