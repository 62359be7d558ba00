"""Get the deterministic teacher actor for export: from a ``--task teacher`` checkpoint or freshly initialised.

Both return :class:`apt_warp.rl.models.AptActorExport` (``forward(policy [N,171], extero [N,255]) ->
action mean [N,29]``, CPU, eval mode): the actor's normalisers, estimator, extero encoder and MLP,
which rsl-rl's stock exporters would not all keep.
"""

from __future__ import annotations

from pathlib import Path

import torch

from apt_warp.layouts import ACTION, EXTERO, POLICY


def _dummy_obs():
    from tensordict import TensorDict

    return TensorDict({"policy": torch.zeros(1, POLICY.dim), "extero": torch.zeros(1, EXTERO.dim)}, batch_size=[1])


def build_actor(train_cfg: dict):
    from rsl_rl.utils import resolve_class

    cls, kwargs = resolve_class(train_cfg["actor"])
    obs_groups = train_cfg.get("obs_groups") or {"actor": ["policy", "extero"]}
    return cls(_dummy_obs(), obs_groups, "actor", ACTION.dim, **kwargs)


def stub_actor(seed: int = 0, preset: str = "default"):
    """A freshly initialised teacher actor (the teacher config's networks, weights from ``seed``)."""
    from apt_warp.rl.config import teacher_config

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        actor = build_actor(teacher_config(preset).train_cfg())
    return actor.as_onnx().eval()


def load_actor(path: str | Path) -> tuple[torch.nn.Module, dict]:
    """(actor export module, info) from a teacher checkpoint file or run directory (newest ``model_<it>.pt``).

    Raises :class:`apt_warp.rl.checkpoint.CheckpointError` naming the file and what is wrong (missing,
    corrupt, another format, other observation layout, weights that do not fit the saved config).
    """
    from apt_warp.rl.checkpoint import CheckpointError, from_plain, read_checkpoint, resolve_checkpoint_path

    file = resolve_checkpoint_path(path)
    payload = read_checkpoint(file, map_location="cpu")
    sig = payload.get("signature") or {}
    want = {"policy": POLICY.dim, "extero": EXTERO.dim, "action": ACTION.dim}
    bad = [f"{k}: checkpoint {sig.get(k)}, this code {v}" for k, v in want.items() if sig.get(k) != v]
    if bad:
        raise CheckpointError(f"{file}: observation/action layout differs from this code version: " + "; ".join(bad))
    train_cfg = from_plain(payload.get("train_cfg"))
    state = payload.get("actor_state_dict")
    if not isinstance(train_cfg, dict) or "actor" not in train_cfg or not isinstance(state, dict):
        raise CheckpointError(f"{file}: no actor configuration or actor_state_dict in this checkpoint")
    try:
        actor = build_actor(train_cfg)
        actor.load_state_dict(state, strict=True)
    except (RuntimeError, KeyError, ValueError, TypeError, ImportError, AttributeError) as e:
        msg = str(e).splitlines()[0] if str(e) else ""
        raise CheckpointError(f"{file}: the actor could not be rebuilt from the checkpoint ({type(e).__name__}: "
                              f"{msg})") from None
    info = {"checkpoint": str(file), "iteration": int(payload.get("iteration", -1))}
    return actor.as_onnx().eval(), info


def load_student(path: str | Path) -> tuple[torch.nn.Module, dict]:
    """(student encoder, info) from a ``--task student`` ``student.pt``; info holds its variant, iteration
    and the teacher it was distilled from. Raises :class:`apt_warp.rl.checkpoint.CheckpointError` naming
    the file and what is wrong."""
    from apt_warp.rl.checkpoint import CheckpointError
    from apt_warp.rl.student import StudentEncoder, StudentEncoderConfig

    file = Path(path)
    if not file.is_file():
        raise CheckpointError(f"student checkpoint not found: {file}. Distil one with `python train.py --task student`")
    try:
        state = torch.load(file, map_location="cpu", weights_only=False)
    except Exception as e:  # torch raises many kinds on a truncated or foreign file
        raise CheckpointError(f"{file}: not a readable student checkpoint (corrupt or another format: "
                              f"{type(e).__name__})") from None
    if not isinstance(state, dict) or not {"student", "student_cfg"} <= state.keys():
        raise CheckpointError(f"{file}: not a student checkpoint (no 'student' weights or 'student_cfg'); "
                              f"`--task student` writes student.pt")
    try:
        cfg = dict(state["student_cfg"])
        cfg.update({k: tuple(v) for k, v in cfg.items() if isinstance(v, list)})
        student = StudentEncoder(StudentEncoderConfig(**cfg))
        student.load_state_dict(state["student"], strict=True)
    except (RuntimeError, KeyError, ValueError, TypeError) as e:
        msg = str(e).splitlines()[0] if str(e) else ""
        raise CheckpointError(f"{file}: the student could not be rebuilt ({type(e).__name__}: {msg})") from None
    info = {"checkpoint": str(file), "iteration": int(state.get("iteration", -1)), "variant": state.get("variant"),
            "teacher": state.get("teacher")}
    return student.eval(), info


def student_and_teacher(path: str | Path, checkpoint: str | Path | None = None) -> tuple[torch.nn.Module, dict, str]:
    """(student, its info, the teacher checkpoint): ``checkpoint`` if given, else the teacher the student
    recorded at distillation. Raises :class:`apt_warp.rl.checkpoint.CheckpointError` when neither is there."""
    from apt_warp.rl.checkpoint import CheckpointError

    student, info = load_student(path)
    if checkpoint:
        return student, info, str(checkpoint)
    if not info["teacher"] or not Path(info["teacher"]).exists():
        raise CheckpointError(f"{path}: its teacher {info['teacher']} is not here; pass --checkpoint PATH")
    return student, info, str(info["teacher"])
