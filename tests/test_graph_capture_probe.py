"""The CUDA-graph capture probe's plumbing on the CPU (no capture): its cases run in processes of their
own, the file names every case, and the first-update loss comparison tells an unchanged update (0) from
one whose optimiser step was taken out."""

import json

from experiments.graph_capture_probe import main


def test_the_probe_runs_its_cases_apart_and_compares_their_losses_with_the_eager_loop(tmp_path, capsys):
    out = tmp_path / "probe.json"
    cases = ["minimal", "ppo_eager", "ppo", "ppo_no_opt", "estimator", "rollout"]
    assert main(["--device", "cpu", "--num-envs", "8", "--horizon", "4", "--jobs", "3", "--cases", *cases,
                 "--out", str(out)]) == 0
    got = {c["case"]: c for c in json.loads(out.read_text())["cases"]}
    assert list(got) == cases
    assert got["minimal"]["ok"] is None and "skipped" in got["minimal"]  # a capture only: nothing on the CPU
    for c in cases[1:]:
        assert got[c]["ok"] is True, got[c]
        assert len(got[c]["losses"]) == 2 and set(got[c]["losses"][0]) == {"value", "surrogate", "estimator"}
    # the same update without captures, in another process: the same numbers
    assert got["ppo"]["first_update_rel_diff"] == 0.0 and got["estimator"]["first_update_rel_diff"] == 0.0
    # without Adam's steps the later mini-batches see other parameters: the mean losses differ
    assert got["ppo_no_opt"]["first_update_rel_diff"] > 1e-6
    assert "first invalidating op" in capsys.readouterr().out
