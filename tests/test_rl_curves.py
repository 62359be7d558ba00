"""Learning curves from tensorboard events: merging the files of a resumed run, the PNG, the errors."""

import os

import numpy as np
import pytest
from torch.utils.tensorboard import SummaryWriter

from apt_warp.rl.curves import PNG_NAME, main, plot_training_curves, read_scalars, smooth


def write_events(run_dir, steps, value_of, mtime):
    w = SummaryWriter(log_dir=str(run_dir))
    for s in steps:
        w.add_scalar("Curriculum/terrain_mean_level", value_of(s), s)
        w.add_scalar("Loss/value", 1.0, s)  # not plotted
    w.close()
    newest = max(run_dir.glob("events.out.tfevents.*"), key=os.path.getmtime)
    os.utime(newest, (mtime, mtime))


def test_a_resumed_run_merges_its_files_and_the_newer_file_replaces_what_followed_its_start(tmp_path):
    # the first process ran iterations 0..9; the second resumed from the checkpoint of iteration 4 and
    # has run 5..7 so far: the first run's 8 and 9 belong to the abandoned branch
    write_events(tmp_path, range(10), lambda s: float(s), mtime=1_000_000)
    write_events(tmp_path, range(5, 8), lambda s: 100.0 + s, mtime=2_000_000)
    data = read_scalars(tmp_path, ["Curriculum/terrain_mean_level"])
    assert list(data) == ["Curriculum/terrain_mean_level"]
    steps, values = data["Curriculum/terrain_mean_level"]
    assert steps.tolist() == list(range(8))
    assert values.tolist() == [0.0, 1.0, 2.0, 3.0, 4.0, 105.0, 106.0, 107.0]
    # a third resumes at 8 and continues the second
    write_events(tmp_path, range(8, 10), lambda s: 200.0 + s, mtime=3_000_000)
    steps, values = read_scalars(tmp_path)["Curriculum/terrain_mean_level"]
    assert values.tolist() == [0.0, 1.0, 2.0, 3.0, 4.0, 105.0, 106.0, 107.0, 208.0, 209.0]


def test_the_png_is_written_and_bad_directories_are_refused(tmp_path, capsys):
    run = tmp_path / "run"
    write_events(run, range(20), lambda s: 0.1 * s, mtime=1_000_000)
    path = plot_training_curves(run)
    assert path == run / PNG_NAME and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(FileNotFoundError, match="no tensorboard events"):
        plot_training_curves(empty)
    assert main([str(empty)]) == 2 and "no tensorboard events" in capsys.readouterr().err
    other = tmp_path / "other"
    w = SummaryWriter(log_dir=str(other))
    w.add_scalar("Loss/value", 1.0, 0)
    w.close()
    with pytest.raises(ValueError, match="none of the plotted scalars"):
        plot_training_curves(other)


def test_smoothing_is_tensorboards_debiased_ema():
    v = np.array([1.0, 3.0, 2.0, 5.0])
    w = 0.6
    # closed form: sum_k w^(i-k) (1-w) x_k / (1 - w^(i+1))
    ref = [sum(w ** (i - k) * (1 - w) * v[k] for k in range(i + 1)) / (1 - w ** (i + 1)) for i in range(len(v))]
    assert np.allclose(smooth(v, w), ref)
    assert smooth(v, 0.0).tolist() == v.tolist()
