"""Without the bar, an eval prints one line per finished run (a log file never goes silent)."""

from apt_warp.eval.progress import RunProgress


def test_without_bar_one_line_per_run(capsys):
    p = RunProgress(["a", "b"], "eval", bar=False)
    seen = []
    for item in p:
        p.start(f"case {item}")
        p.done(success=0.5 if item == "a" else None, tracking=1.0)
        seen.append(item)
    p.close()
    lines = capsys.readouterr().out.strip().splitlines()
    assert seen == ["a", "b"]
    assert len(lines) == 2
    assert lines[0].startswith("[eval] run 1/2 case a: success 0.50 tracking 1.00 (")
    assert lines[1].startswith("[eval] run 2/2 case b: success - tracking 1.00 (")


def test_with_bar_no_lines_on_stdout(capsys):
    p = RunProgress(["a"], "eval", bar=True)
    for _ in p:
        p.start("x")
        p.done(success=1.0)
    p.close()
    assert capsys.readouterr().out == ""
