"""tools.graph_flags: which graphed teacher flags an update-graphs result allows (synthetic rows)."""

import json

from tools.graph_flags import graph_flags, main

LOSSES = {"value": 14.985, "surrogate": -0.0114854, "apt_objective": 0.0397, "estimator": 0.3946}


def _row(loop, update_s, rollout_s, mode=None, losses=LOSSES, error=None):
    if error:
        return {"update_loop": loop, "error": error}
    return {"update_loop": loop, "graph_capture_mode": mode, "first_update_losses": dict(losses),
            "update_s": update_s, "policy_rollout_s": rollout_s}


def _card(graphed=None, rollout=None):
    return {"device": "test card", "rows": [
        _row("rsl-rl", 0.39, 0.125), _row("sync-free", 0.37, 0.126),
        graphed or _row("graphed", 0.18, 0.097, "thread_local"),
        rollout or _row("graphed-rollout", 0.18, 0.039, "thread_local")]}


def test_both_rows_pass():
    flags, reasons = graph_flags(_card())
    assert " ".join(flags) == ("--set teacher.sync_free_update=true --set teacher.graphed_update=true "
                               "--set teacher.graph_capture_mode=thread_local --set teacher.graphed_rollout=true")
    assert len(reasons) == 2


def test_failed_capture_gives_no_flags():
    flags, reasons = graph_flags(_card(graphed=_row("graphed", 0, 0, error="capture failed")))
    assert flags == [] and "failed" in reasons[0]


def test_disagreeing_losses_or_a_slower_graph_give_no_flags():
    off = dict(LOSSES, surrogate=LOSSES["surrogate"] * 1.01)  # 1 % off: beyond the 1e-3 tolerance
    assert graph_flags(_card(graphed=_row("graphed", 0.18, 0.097, "thread_local", off)))[0] == []
    assert graph_flags(_card(graphed=_row("graphed", 0.40, 0.097, "thread_local")))[0] == []
    close = dict(LOSSES, value=LOSSES["value"] * (1 + 2e-4))  # within it
    assert graph_flags(_card(graphed=_row("graphed", 0.18, 0.097, "thread_local", close)))[0] != []


def test_rollout_row_needs_to_pass_on_its_own():
    slow = _row("graphed-rollout", 0.18, 0.12, "thread_local")  # its rollout no faster than the graphed row's
    flags, _ = graph_flags(_card(rollout=slow))
    assert "teacher.graphed_update=true" in flags and "teacher.graphed_rollout=true" not in flags
    other_mode = _row("graphed-rollout", 0.18, 0.039, "global")
    assert "teacher.graphed_rollout=true" not in graph_flags(_card(rollout=other_mode))[0]
    failed = _row("graphed-rollout", 0, 0, error="capture failed")
    assert "teacher.graphed_rollout=true" not in graph_flags(_card(rollout=failed))[0]


def test_cli_prints_the_flags_and_nothing_for_a_missing_file(tmp_path, capsys):
    p = tmp_path / "teacher_update_graphs_test.json"
    p.write_text(json.dumps(_card()))
    assert main([str(p)]) == 0
    assert capsys.readouterr().out.strip().endswith("teacher.graphed_rollout=true")
    assert main([str(tmp_path / "missing.json")]) == 0
    out = capsys.readouterr()
    assert out.out == "" and "trains eagerly" in out.err
