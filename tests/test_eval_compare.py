"""tools.eval_compare: the scorecard's success from eval JSONs' per-agent arrays, case by case."""

import json

import pytest

from tools import eval_compare


def _eval(path, runs, dt=0.01):
    path.write_text(json.dumps({"policy_dt_s": dt, "runs": runs}))
    return str(path)


def _run(terrain, level, survived, distance, speed=2.0, steps=100, bound=0.5):
    return {"terrain_type": terrain, "level": level, "speed_m_s": speed, "gait": "auto", "tau_dec_scale": 1.0,
            "num_steps": steps, "success_rate": sum(survived) / len(survived), "bound_fraction": bound,
            "agents": {"survived": survived, "distance_m": distance}}


def test_success_needs_alive_and_80_percent_of_the_commanded_distance(tmp_path, capsys):
    # commanded: 2 m/s x 100 steps x 0.01 s = 2 m; 80 % of it is 1.6 m
    old = _eval(tmp_path / "a.json", [_run("gap", 2, [1, 1, 0, 1], [2.0, 1.5, 2.0, 1.7]),
                                      _run("gap", 4, [1, 1, 1, 1], [0.0, 0.0, 0.0, 0.0])])
    new = _eval(tmp_path / "b.json", [_run("gap", 2, [1, 1, 1, 1], [2.0, 1.6, 2.0, 1.7]),
                                      _run("hurdle", 2, [1, 1, 1, 1], [2.0, 2.0, 2.0, 2.0])])
    a = eval_compare.case_rows(old, 0.8)
    assert a[("gap", 2, 2.0, "auto", 1.0)] == {"success": 0.5, "alive": 0.75, "bound": 0.5}
    assert a[("gap", 4, 2.0, "auto", 1.0)]["success"] == 0.0  # alive but went nowhere
    s = eval_compare.compare([a, eval_compare.case_rows(new, 0.8)])
    assert s["cases"] == 1 and s["mean_success"] == [0.5, 1.0]  # only gap L2 is in both
    out = tmp_path / "t.json"
    assert eval_compare.main([old, new, "--labels", "old", "new", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "mean success over 1 shared cases: old 0.50, new 1.00" in printed
    assert json.loads(out.read_text())["by_level"] == {"2": [0.5, 1.0]}


def test_bad_input_is_refused_with_a_message(tmp_path, capsys):
    bad = tmp_path / "x.json"
    bad.write_text(json.dumps({"rows": []}))
    assert eval_compare.main([str(bad)]) == 2
    assert "not a train.py --task eval result" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        eval_compare.main([str(bad), "--labels", "a", "b"])
