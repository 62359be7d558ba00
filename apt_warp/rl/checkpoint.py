"""Teacher checkpoint file: format tag, safe reading with clear errors, RNG capture and restore.

A checkpoint is one ``torch.save`` dict (plain data and tensors, read with ``weights_only=True``)::

    format                         "apt_warp.teacher/1"
    iteration                      completed PPO iterations (= the env's reward-schedule iteration)
    actor_state_dict, critic_state_dict         models incl. the empirical normalisers
    optimizer_state_dict, estimator_optimizer_state_dict
    learning_rate                  the adaptive learning rate at save time
    env_state                      env.state_dict() (curriculum, command RNG, ...), numpy made tensors
    rng                            torch (+ CUDA), numpy and python RNG states
    signature                      layout dims and num_envs, checked before anything is loaded
    train_cfg, teacher_cfg         the rsl-rl dict and the TeacherConfig (plain data); teacher_cfg["env_cfg"]
                                   is the run's EnvConfig.to_dict(), from which eval, export, the student and
                                   --resume rebuild the env (apt_warp/tasks/env_record.py; absent in older files)
    infos                          free-form
"""

from __future__ import annotations

import inspect
import random
import re
from pathlib import Path

import numpy as np
import torch

FORMAT = "apt_warp.teacher/1"


class CheckpointError(ValueError):
    """A checkpoint is missing, unreadable, of another kind, or does not match this run."""


def resolve_checkpoint_path(path: str | Path) -> Path:
    """A file, or a run directory (then its ``model_<it>.pt`` with the highest ``<it>``)."""
    p = Path(path)
    if p.is_dir():
        found = [(int(m.group(1)), f) for f in p.glob("model_*.pt") if (m := re.fullmatch(r"model_(\d+)\.pt", f.name))]
        if not found:
            raise CheckpointError(f"{p}: no model_<iteration>.pt checkpoint in this directory")
        return max(found)[1]
    if not p.is_file():
        raise CheckpointError(f"checkpoint not found: {p}")
    return p


def read_checkpoint(path: str | Path, map_location: str | torch.device | None = "cpu") -> dict:
    """Load and check the format tag; any failure is a :class:`CheckpointError` naming the file."""
    p = resolve_checkpoint_path(path)
    try:
        payload = torch.load(p, map_location=map_location, weights_only=True)
    except Exception as e:  # truncated zip, garbage bytes, pickled objects that are not plain data, ...
        raise CheckpointError(f"{p}: cannot be read as a teacher checkpoint ({type(e).__name__}: "
                              f"{str(e).splitlines()[0] if str(e) else ''}). The file is corrupt or truncated "
                              f"(an interrupted copy?); resume from an earlier model_<it>.pt") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        got = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
        raise CheckpointError(f"{p}: not a teacher checkpoint (format {got!r}, expected {FORMAT!r})")
    return payload


# Keys a policy file keeps: enough to evaluate and export (models, configs, layout), not to resume.
POLICY_KEYS = ("format", "iteration", "actor_state_dict", "critic_state_dict", "learning_rate", "signature",
               "train_cfg", "teacher_cfg", "infos")


def curricula(payload: dict) -> dict:
    """Where the run's env curricula stood when the checkpoint was written: ``terrain_levels`` (how many
    envs stood on each level, per type: ``{"types": [names], "counts": [[envs per level] per type]}``,
    where the run had a terrain curriculum and its record names the course's types) and
    ``vx_max_m_s`` (the top of the vx command range), each only where the env state has it."""
    state = payload.get("env_state") or {}
    out: dict = {}
    cur = state.get("curriculum")
    terrain = ((payload.get("teacher_cfg") or {}).get("env_cfg") or {}).get("terrain") or {}
    types = terrain.get("types")
    if cur is not None and types and len(types) == int(cur["num_types"]):
        counts = torch.zeros(int(cur["num_types"]), int(cur["num_levels"]), dtype=torch.long)
        env_type, env_level = cur["env_type"].cpu().long(), cur["env_level"].cpu().long()
        counts.index_put_((env_type, env_level), torch.ones_like(env_level), accumulate=True)
        out["terrain_levels"] = {"types": list(types), "counts": counts.tolist()}
    vx_max = (state.get("commands") or {}).get("vx_max")
    if vx_max is not None:
        out["vx_max_m_s"] = float(vx_max)
    return out


def write_policy_file(src: str | Path, dst: str | Path) -> Path:
    """Write the evaluation/export part of checkpoint ``src`` (file or run directory) to ``dst``.

    Drops the optimiser moments, the env state and the RNG (about 6 kB per env): the file is small
    enough to ship with the repository, and ``--task eval`` / ``--task export`` read it like a
    checkpoint; ``--resume`` refuses it (it lacks what an exact resume needs). Of the env state it keeps
    where the curricula stood (:func:`curricula`: terrain levels, vx top), which a ``--warm-start`` continues.
    """
    from apt_warp.files import save_atomic

    payload = read_checkpoint(src, map_location="cpu")
    slim = {k: payload[k] for k in POLICY_KEYS if k in payload}
    if "env_state" in payload:
        slim["curricula"] = curricula(payload)
    slim["infos"] = {**(payload.get("infos") or {}), "policy_file_of": str(resolve_checkpoint_path(src).name)}
    save_atomic(slim, dst)
    return Path(dst)


def write_actor_file(dst: str | Path, actor_state_dict: dict, train_cfg: dict, teacher_cfg: dict, infos: dict,
                     iteration: int = 0) -> Path:
    """A policy file (:data:`POLICY_KEYS`) of an actor trained outside PPO (``--task bc``): no critic, so
    ``--task eval`` / ``--task export`` and ``--task teacher --init-policy`` read it, and ``--warm-start``
    / ``--resume`` refuse it. ``teacher_cfg`` (plain data) should hold ``decoders`` and ``env_cfg``, as a
    teacher's does."""
    from apt_warp.files import save_atomic
    from apt_warp.rl.runner import layout_signature

    Path(dst).parent.mkdir(parents=True, exist_ok=True)
    save_atomic({"format": FORMAT, "iteration": int(iteration), "actor_state_dict": actor_state_dict,
                 "signature": layout_signature(0), "train_cfg": to_plain(train_cfg),
                 "teacher_cfg": to_plain(teacher_cfg), "infos": to_plain(infos)}, dst)
    return Path(dst)


# ---------------------------------------------------------------------- plain data
def to_plain(obj):
    """Make a state tree ``weights_only``-loadable: numpy -> tensors (tagged), classes -> "module:Name"."""
    if isinstance(obj, np.ndarray):
        return {"__ndarray__": torch.from_numpy(np.ascontiguousarray(obj))}
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, type) or inspect.isfunction(obj):
        return f"{obj.__module__}:{obj.__qualname__}"
    if isinstance(obj, dict):
        return {k: to_plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(to_plain(v) for v in obj)
    return obj


def from_plain(obj):
    """Inverse of :func:`to_plain` for the numpy parts."""
    if isinstance(obj, dict):
        if set(obj) == {"__ndarray__"}:
            return obj["__ndarray__"].cpu().numpy()
        return {k: from_plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(from_plain(v) for v in obj)
    return obj


# ---------------------------------------------------------------------- RNG
def capture_rng(device: str | torch.device = "cpu") -> dict:
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    version, internal, gauss_next = random.getstate()
    state = {
        "torch": torch.get_rng_state(),
        "numpy": {"kind": kind, "keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos),
                  "has_gauss": int(has_gauss), "cached_gaussian": float(cached)},
        "python": {"version": version, "internal": list(internal), "gauss_next": gauss_next},
    }
    if torch.device(device).type == "cuda" and torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def restore_rng(state: dict) -> None:
    torch.set_rng_state(state["torch"].cpu())
    n = state["numpy"]
    np.random.set_state((n["kind"], n["keys"].cpu().numpy().astype(np.uint32), n["pos"], n["has_gauss"],
                         n["cached_gaussian"]))
    py = state["python"]
    random.setstate((py["version"], tuple(py["internal"]), py["gauss_next"]))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all([s.cpu() for s in state["cuda"]])


# ---------------------------------------------------------------------- compatibility
def state_dict_mismatches(name: str, saved: dict, current: dict) -> list[str]:
    """Human-readable differences between a saved and a current state_dict (keys and shapes)."""
    out = []
    missing = [k for k in current if k not in saved]
    unexpected = [k for k in saved if k not in current]
    if missing:
        out.append(f"{name}: missing {missing[:5]}{' ...' if len(missing) > 5 else ''}")
    if unexpected:
        out.append(f"{name}: unexpected {unexpected[:5]}{' ...' if len(unexpected) > 5 else ''}")
    for k in current:
        if k in saved and tuple(saved[k].shape) != tuple(current[k].shape):
            out.append(f"{name}.{k}: checkpoint {list(saved[k].shape)}, this model {list(current[k].shape)}")
    return out
