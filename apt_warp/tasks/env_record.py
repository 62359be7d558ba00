"""The env config a teacher checkpoint records (``teacher_cfg["env_cfg"]``, :meth:`EnvConfig.to_dict`) and
how ``--resume``, ``--task eval``, ``--task export`` and ``--task student`` rebuild their envs from it
(docs/eval.md, "Which env a checkpoint is evaluated in"; docs/teacher.md, "Runner, logging, checkpoints,
resume"). Older checkpoints, without the record, load with today's defaults and a note.
"""

from __future__ import annotations

from pathlib import Path

# The env settings of a resumed run: from the checkpoint's record, except the run's own (RUN_LOCAL), the
# ones this command resolves against the checkpoint itself (FROM_COMMAND: the S3 schedule length, see
# match_checkpoint_schedule; the reference-init share, whose frames the command loads), and the fields the
# command sets itself (its env flags and --set env.*, apt_warp.tasks.teacher.env_fields_given), which
# replace the record with a warning.
# sim.nconmax / sim.njmax: AptEnv raises the contact budget for a terrain on the config it is given
RUN_LOCAL = ("num_envs", "device", "seed", "cuda_graphs", "sim.num_worlds", "sim.device", "sim.nconmax", "sim.njmax")
FROM_COMMAND = ("rewards.gait_schedule_iterations", "randomization.reference_init_share")


def checkpoint_env_config(teacher_cfg: dict | None, checkpoint: str | Path, tag: str = "teacher"):
    """The ``EnvConfig`` a checkpoint's teacher was trained in (``teacher_cfg["env_cfg"]``), or None, with a
    note, for a file from before the record; fields that today's code and the file do not share are
    named in one line. A record today's code refuses is a UsageError."""
    from apt_warp.usage import UsageError
    from apt_warp.env.config import EnvConfig

    recorded = (teacher_cfg or {}).get("env_cfg")
    if not isinstance(recorded, dict):
        print(f"[{tag}] {checkpoint} records no env config (older file): using today's defaults")
        return None
    notes: list[str] = []
    try:
        cfg = EnvConfig.from_dict(recorded, notes)
    except (TypeError, ValueError) as e:
        raise UsageError(f"{checkpoint}: its recorded env config does not build with this code ({e})") from None
    if notes:
        print(f"[{tag}] {checkpoint}: its env config and today's EnvConfig differ in {len(notes)} fields: "
              + "; ".join(notes))
    return cfg


# What export's rollout and the student's env set themselves (their scene, scale and sensors); every
# other env setting comes from the teacher checkpoint's record (with_scene).
SCENE_FIELDS = ("num_envs", "device", "seed", "evaluation", "cuda_graphs", "terrain", "curriculum", "depth_camera",
                "depth_frames", "randomization.eval_friction", "randomization.reference_init_share")


def with_scene(trained, base):
    """``base`` (the caller's ``EnvConfig``: its preset's terrain, env count, device, sensors) with every
    other setting from ``trained`` (a checkpoint's record, :func:`checkpoint_env_config`); ``base``
    itself where there is no record (an older file)."""
    from apt_warp.env.config import copy_fields

    return base if trained is None else copy_fields(trained, base, SCENE_FIELDS)


def format_differences(rows) -> str:
    """'name (recorded a, now b), ...' of :func:`apt_warp.env.config.config_differences` rows."""
    return ", ".join(f"{name} (recorded {a!r}, now {b!r})" for name, a, b in rows)


def resumed_env_config(env_cfg, trained, given: list[str], checkpoint: str | Path):
    """The env of ``--resume``: ``trained`` (the checkpoint's record) with the fields of RUN_LOCAL,
    FROM_COMMAND and ``given`` (the dotted fields this command sets itself) from ``env_cfg`` (what this
    command builds); prints the replaced recorded values, and the recorded values kept where this
    command's defaults differ."""
    from apt_warp.env.config import config_differences, copy_fields

    taken = [*RUN_LOCAL, *FROM_COMMAND, *given]
    cfg = copy_fields(trained, env_cfg, taken)

    def under(name, fields):
        return any(name == f or name.startswith(f + ".") for f in fields)

    diffs = config_differences(trained, env_cfg)
    replaced = [d for d in diffs if under(d[0], [*FROM_COMMAND[1:], *given])]
    kept = [d for d in diffs if not under(d[0], taken)]
    if replaced:
        print(f"[teacher] warning: --resume {checkpoint}: this command replaces its recorded env settings "
              f"{format_differences(replaced)}")
    if kept:
        print(f"[teacher] --resume {checkpoint}: keeping its recorded env settings where this command's defaults "
              f"differ: {format_differences(kept)}")
    return cfg
