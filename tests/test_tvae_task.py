"""``train.py --task tvae`` end to end on a tiny synthetic dataset, and its error messages."""

import json

import torch

from apt_warp.cli import main
from apt_warp.tasks.registry import get_task
from apt_warp.tvae.synthetic import save_synthetic_motion

torch.set_num_threads(1)
FAST = ["--max-iterations", "1", "--steps-per-epoch", "2", "--batch-size", "32", "--no-progress"]


def test_task_is_registered_as_the_second_stage():
    task = get_task("tvae")
    assert task.order == 20 and set(task.presets) == {"default", "paper"}


def test_missing_dataset_names_the_task_that_makes_it(tmp_path, capsys):
    rc = main(["--task", "tvae", "--dataset", str(tmp_path / "nope.npz"), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2
    assert "--task dataset" in err and "nope.npz" in err
    assert not (tmp_path / "o" / "apt_module.pt").exists()


def test_task_trains_writes_the_artefact_and_resumes(tmp_path, capsys):
    data = save_synthetic_motion(tmp_path / "motion.npz", trajectories_per_gait=6, seed=1)
    out = tmp_path / "tvae"
    assert main(["--task", "tvae", "--dataset", str(data), "--out", str(out), *FAST]) == 0
    text = capsys.readouterr().out
    assert "encoder epoch 1" in text and "decoder_bound epoch 1" in text and "torque RMSE" in text
    for name in ("apt_module.pt", "checkpoint.pt", "summary.json", "latent_pca.png"):
        assert (out / name).is_file(), name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["dataset"]["trajectories"] == 12 and len(summary["dataset"]["sha256"]) == 64
    assert summary["train_config"]["batch_size"] == 32 and summary["progress"]["encoder"] == 1
    assert set(summary["torque_error"]) == {"trot", "bound"}

    fast2 = [a if a != "1" else "2" for a in FAST]
    assert main(["--task", "tvae", "--dataset", str(data), "--out", str(out), "--resume", str(out / "checkpoint.pt"), *fast2]) == 0
    assert "resumed" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["progress"] == {"encoder": 2, "decoders": {"trot": 2, "bound": 2}}
    assert [h["epoch"] for h in summary["final"].values()] == [2, 2, 2]
    # per-epoch losses of the whole run, the resumed epochs after the first
    assert [[h["epoch"] for h in v] for v in summary["history"].values()] == [[1, 2], [1, 2], [1, 2]]
    assert all("val_loss" in h and h["loss"] > 0 for v in summary["history"].values() for h in v)


def test_paper_preset_numbers():
    from apt_warp.tvae.config import train_config

    p = train_config("paper")
    assert (p.batch_size, p.lr, p.encoder_epochs, p.kl_weight, p.steps_per_epoch) == (500, 1e-3, 500, 0.1, None)


def test_data_fraction_and_max_iterations_reach_the_config(tmp_path):
    import argparse

    from apt_warp.tasks.tvae import make_config

    args = argparse.Namespace(preset="paper", data_fraction=0.1, max_iterations=3, batch_size=None, lr=None,
                              steps_per_epoch=None, encoder_epochs=None, decoder_epochs=None, time_budget_min=2.0)
    cfg = make_config(args)
    assert (cfg.data_fraction, cfg.encoder_epochs, cfg.decoder_epochs, cfg.batch_size, cfg.time_budget_s) == (0.1, 3, 3, 500, 120.0)
