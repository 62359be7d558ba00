"""The teacher ledger: appending keeps earlier lines, cumulative iterations and samples add up across a
warm start and a chunk without a summary (hand numbers), duplicate / overlapping / non-contiguous
chunks are refused, the CLI appends with a scorecard, and the plot reads the ledger and writes a PNG."""

import hashlib
import json

import pytest

from apt_warp.rl.ledger import (LedgerError, append_line, line_from_summary, line_without_summary, lineage_chain,
                                main, read_ledger)

SPI = 4096 * 50  # samples per iteration of --preset paper


def summary(first: int, last: int, **means) -> dict:
    n = last - first + 1
    return {"device": "NVIDIA H100 80GB HBM3", "iterations_this_run": n, "first_iteration": first,
            "last_iteration": last, "samples_this_run": n * SPI, "wall_time_s": 100.0,
            "samples_per_s_end_to_end": 250_000.0, "samples_per_s_collection": 500_000.0,
            "samples_per_s_wall": 200_000.0,
            "last_10_iterations_mean": {"rew_lin_vel_tracking_per_s": 1.0, "rew_ang_vel_tracking_per_s": 0.4,
                                        "terrain_mean_level": 5.5, "bound_fraction": 0.13,
                                        "decoder_torque_share": 0.4, "end_time_out": 0.25,
                                        "end_body_clearance": 0.5, **means}}


def test_cumulative_counts_add_up_across_a_warm_start_and_a_chunk_without_summary(tmp_path):
    ledger = tmp_path / "ledger.jsonl"
    start = append_line(ledger, line_from_summary(summary(0, 178), None, lineage="L", flags="--init-policy bc"))
    assert (start.cumulative_iterations, start.cumulative_samples) == (179, 36_659_200)
    # a warm start from the policy of iteration 178 that left no summary: 179..600
    cut = append_line(ledger, line_without_summary(start, lineage="L", first_iteration=179, last_iteration=600,
                                                   samples_per_iteration=SPI, card="H100", date_utc="2026-12-21",
                                                   note="cut off"))
    assert (cut.iterations, cut.samples) == (422, 86_425_600)
    assert (cut.cumulative_iterations, cut.cumulative_samples) == (601, 36_659_200 + 86_425_600)
    assert cut.terrain_mean_level is None and cut.note == "cut off"
    resumed = append_line(ledger, line_from_summary(summary(601, 1111), cut, lineage="L"))
    assert (resumed.cumulative_iterations, resumed.cumulative_samples) == (1112, 227_737_600)
    # the lineage's own numbers at iteration 1492 (issue 33): 1,493 iterations, 305.8 M samples
    last = append_line(ledger, line_from_summary(summary(1112, 1492), resumed, lineage="L"))
    assert last.cumulative_iterations == 1493 and round(last.cumulative_samples / 1e5) == 3058
    assert last.tracking_lin_per_s == 1.0 and last.terrain_mean_level == 5.5 and last.bound_fraction == 0.13
    assert last.termination_shares == {"time_out": 0.25, "body_clearance": 0.5}
    assert last.terrain_level_histogram is None and "per terrain type" in last.terrain_level_histogram_note
    assert last.samples_per_iteration == SPI and last.card == "NVIDIA H100 80GB HBM3"
    assert last.samples_per_s_wall == 200_000.0 and cut.samples_per_s_wall is None


def test_a_summary_with_the_curriculum_spread_fills_the_histogram_and_the_per_type_levels():
    from apt_warp.rl.summary import TrainingSummary

    s = TrainingSummary(samples_per_iteration=SPI)
    # the env's log keys as the runner passes their iteration means (terrains.curriculum prefixes)
    s.record(0, 1.0, 1.0, 5.0, 100.0, {"Curriculum/level/stairs": 3.0, "Curriculum/level/gap": 1.0,
                                       "Curriculum/level_share/0": 0.25, "Curriculum/level_share/1": 0.75,
                                       "Curriculum/terrain_mean_level": 0.75, "Not/quoted": 9.0})
    d = s.to_dict("cpu")
    line = line_from_summary(d, None, lineage="L")
    assert line.terrain_level_histogram == {0: 0.25, 1: 0.75}
    assert line.terrain_level_by_type == {"stairs": 3.0, "gap": 1.0}
    assert line.terrain_level_histogram_note is None and line.terrain_mean_level == 0.75
    assert "Not/quoted" not in d["per_iteration"][0] and "not_quoted" not in d["last_1_iterations_mean"]


def test_appending_keeps_earlier_lines_and_refuses_duplicates_and_gaps(tmp_path):
    ledger = tmp_path / "ledger.jsonl"
    a = append_line(ledger, line_from_summary(summary(0, 9), None, lineage="L", flags="first"))
    before = ledger.read_text()
    b = append_line(ledger, line_from_summary(summary(10, 19), a, lineage="L", flags="second"))
    text = ledger.read_text()
    assert text.startswith(before) and len(text.splitlines()) == 2
    assert [ln.flags for ln in read_ledger(ledger)] == ["first", "second"]
    assert json.loads(text.splitlines()[0])["flags"] == "first"
    with pytest.raises(LedgerError, match="duplicate chunk"):
        append_line(ledger, line_from_summary(summary(10, 19), a, lineage="L"))
    with pytest.raises(LedgerError, match="overlapping chunk"):
        append_line(ledger, line_from_summary(summary(15, 25), a.__class__(**{**a.__dict__, "last_iteration": 14}),
                                              lineage="L"))
    assert ledger.read_text() == text  # nothing written by a refused append
    with pytest.raises(LedgerError, match="continues the lineage at 20"):
        line_from_summary(summary(30, 39), b, lineage="L")
    with pytest.raises(LedgerError, match="has no line yet"):
        line_from_summary(summary(5, 9), None, lineage="other")
    # another lineage may reuse the iteration numbers
    append_line(ledger, line_from_summary(summary(0, 9), None, lineage="other"))
    assert len(read_ledger(ledger)) == 3


def test_cli_appends_with_a_scorecard_refuses_a_duplicate_and_plots(tmp_path, capsys):
    ledger, s1, s2 = tmp_path / "l.jsonl", tmp_path / "s1.json", tmp_path / "s2.json"
    s1.write_text(json.dumps(summary(0, 99)))
    s2.write_text(json.dumps(summary(100, 199, terrain_mean_level=6.0)))
    card = tmp_path / "scorecard.json"
    card.write_text(json.dumps({
        "policy_sha256": "ab" * 32, "checkpoint": "p.pt", "last_iteration": 199, "num_envs": 8, "duration_s": 6.0,
        "device": "cpu", "config": {"quick": True},
        "summary": {"line": "scorecard it=199: ...", "flat_speed_ratio_min_1_4": 0.8, "obstacle_success_L2_6": 0.4},
        "m1": {"stand": {"value": 0.02, "threshold": 0.1, "op": "<", "pass": True}}}))
    policy = tmp_path / "start.pt"
    policy.write_bytes(b"weights")
    assert main(["append", "--ledger", str(ledger), "--summary", str(s1), "--lineage", "L", "--flags", "--x 1",
                 "--date", "2026-12-21T19:00Z"]) == 0
    assert main(["append", "--ledger", str(ledger), "--summary", str(s2), "--start-policy", str(policy),
                 "--scorecard", str(card), "--date", "2026-12-21T19:10Z"]) == 0
    assert "cumulative 200 iterations, 41.0 M samples" in capsys.readouterr().out
    assert main(["append", "--ledger", str(ledger), "--summary", str(s2)]) == 2
    assert "duplicate" in capsys.readouterr().err
    lines = read_ledger(ledger)
    assert [ln.lineage for ln in lines] == ["L", "L"]  # the second continues the last line's lineage
    second = lines[1]
    assert second.start_policy_sha256 == hashlib.sha256(b"weights").hexdigest()
    assert second.scorecard["summary"]["obstacle_success_L2_6"] == 0.4 and second.scorecard["m1"] == {"stand": True}
    assert second.summary_sha256 is not None and second.date_utc == "2026-12-21T19:10Z"
    png = tmp_path / "lineage.png"
    assert main(["plot", "--ledger", str(ledger), "--out", str(png)]) == 0
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
    assert main(["plot", "--ledger", str(tmp_path / "empty.jsonl"), "--out", str(png)]) == 2


def test_a_branch_continues_its_parents_count_from_the_fork_and_is_refused_without_a_fork_point(tmp_path, capsys):
    ledger = tmp_path / "l.jsonl"
    files = {}
    for name, (first, last) in {"a": (0, 99), "b": (100, 199), "c": (100, 149), "d": (150, 159), "e": (120, 129)}.items():
        files[name] = tmp_path / f"{name}.json"
        files[name].write_text(json.dumps(summary(first, last)))
    run = lambda *a: main(["append", "--ledger", str(ledger), *a])  # noqa: E731
    assert run("--summary", str(files["a"]), "--lineage", "L") == 0
    assert run("--summary", str(files["b"]), "--lineage", "L") == 0  # the parent goes on past the fork
    # a trial of other flags from the policy of iteration 99: 100..149, then its own resume 150..159
    assert run("--summary", str(files["c"]), "--lineage", "T", "--branch-of", "L") == 0
    assert run("--summary", str(files["d"]), "--lineage", "T", "--branch-of", "L") == 0
    t1, t2 = read_ledger(ledger)[2:]
    assert (t1.branch_of, t1.cumulative_iterations, t1.cumulative_samples) == ("L", 150, 150 * SPI)
    assert (t2.branch_of, t2.cumulative_iterations, t2.cumulative_samples) == (None, 160, 160 * SPI)
    capsys.readouterr()
    assert run("--summary", str(files["e"]), "--lineage", "U", "--branch-of", "L") == 2  # no chunk of L ends at 119
    assert "ending at 119; its chunks end at 99, 199" in capsys.readouterr().err
    assert run("--summary", str(files["e"]), "--branch-of", "L") == 2  # a branch needs its own name
    assert len(read_ledger(ledger)) == 4


def test_a_branchs_chain_holds_its_parent_up_to_the_branch_point_and_no_sibling(tmp_path):
    """L: 0-9, 10-19, 20-29; B forks from L after 19 (20-29, 30-39); C forks from B after 29 (30-39)."""
    ledger = tmp_path / "l.jsonl"
    for k, (first, last) in enumerate([(0, 9), (10, 19), (20, 29)]):
        assert main(["append", "--ledger", str(ledger), "--summary", _write(tmp_path, f"l{k}", summary(first, last)),
                     "--lineage", "L"]) == 0
    assert main(["append", "--ledger", str(ledger), "--summary", _write(tmp_path, "b0", summary(20, 29, terrain_mean_level=2.0)),
                 "--lineage", "B", "--branch-of", "L"]) == 0
    assert main(["append", "--ledger", str(ledger), "--summary", _write(tmp_path, "b1", summary(30, 39)),
                 "--lineage", "B"]) == 0
    assert main(["append", "--ledger", str(ledger), "--summary", _write(tmp_path, "c0", summary(30, 39, terrain_mean_level=3.0)),
                 "--lineage", "C", "--branch-of", "B"]) == 0
    lines = read_ledger(ledger)
    chain = lambda name: [(ln.lineage, ln.first_iteration) for ln in lineage_chain(lines, name)]  # noqa: E731
    assert chain("L") == [("L", 0), ("L", 10), ("L", 20)]
    assert chain("B") == [("L", 0), ("L", 10), ("B", 20), ("B", 30)]
    assert chain("C") == [("L", 0), ("L", 10), ("B", 20), ("C", 30)]
    assert [ln.cumulative_samples for ln in lineage_chain(lines, "C")] == [10 * SPI, 20 * SPI, 30 * SPI, 40 * SPI]
    assert lineage_chain(lines, "nobody") == []


def _write(tmp_path, name, data) -> str:
    path = tmp_path / f"{name}.json"
    path.write_text(json.dumps(data))
    return str(path)
