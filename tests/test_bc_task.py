"""``train.py --task bc``: behaviour cloning of the decoder trot writes a policy file that the teacher
starts from (``--init-policy``), and its action MSE falls."""

import json
from pathlib import Path

import pytest
import torch

from apt_warp.cli import main
from apt_warp.tasks.registry import get_task

torch.set_num_threads(1)
SHIPPED_TVAE = Path(__file__).resolve().parents[1] / "pretrained" / "tvae" / "apt_module.pt"


@pytest.fixture(scope="module")
def cloned(tmp_path_factory):
    """A tiny real motion dataset (--task dataset, 2 trajectories per bin) and a clone of it."""
    root = tmp_path_factory.mktemp("bc")
    dataset = root / "motion.npz"
    assert main(["--task", "dataset", "--out", str(dataset), "--samples-per-bin", "2", "--no-plots",
                 "--no-progress"]) == 0
    out = root / "bc"
    assert main(["--task", "bc", "--dataset", str(dataset), "--decoders", str(SHIPPED_TVAE), "--out", str(out),
                 "--set", "bc.num_envs=2", "--set", "bc.collect_s=0.3", "--set", "bc.epochs=4",
                 "--set", "bc.batch=32", "--set", "bc.eval_s=0"]) == 0
    return out


def test_bc_is_a_registered_task_with_a_shipped_preset():
    task = get_task("bc")
    assert set(task.presets) == {"default", "pretrained"} and set(task.settable) == {"bc", "env"}


def test_the_action_mse_falls_and_the_run_records_what_it_read(cloned):
    summary = json.loads((cloned / "bc_summary.json").read_text())
    losses = [h["train_mse"] for h in summary["history"]]
    assert len(losses) == 4 and summary["samples"] > 0
    assert losses[-1] < 0.8 * losses[0]
    resolved = json.loads((cloned / "resolved_config.json").read_text())
    assert resolved["bc"]["epochs"] == 4 and resolved["bc"]["num_envs"] == 2


def test_the_policy_file_starts_the_teachers_actor(cloned, tmp_path, capsys):
    from apt_warp.export.policy_io import build_actor
    from apt_warp.rl.checkpoint import read_checkpoint
    from apt_warp.rl.config import teacher_config
    from apt_warp.tasks.teacher import load_init_policy

    policy = cloned / "bc_policy.pt"
    payload = read_checkpoint(policy)  # the checkpoint module's format tag and reader
    assert payload["teacher_cfg"]["decoders"].endswith("apt_module.pt") and "env_cfg" in payload["teacher_cfg"]
    actor = build_actor(teacher_config("default").train_cfg())
    load_init_policy(actor, str(policy))
    own = actor.state_dict()
    for k, v in payload["actor_state_dict"].items():
        if not k.startswith("distribution."):
            torch.testing.assert_close(own[k], v, msg=k)
    assert main(["--task", "teacher", "--fake-env", "--stub-decoders", "--num-envs", "4", "--max-iterations", "1",
                 "--no-plots", "--out", str(tmp_path / "t"), "--init-policy", str(policy)]) == 0
    assert f"actor initialised from {policy}" in capsys.readouterr().out
