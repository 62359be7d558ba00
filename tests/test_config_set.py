"""``--set section.field=value`` (apt_warp/config_set.py): paths and values checked against the dataclass
field types, errors that name the valid fields, and the set values reaching the env and the run's files."""

import argparse
import enum
import json
import typing
from dataclasses import dataclass, field
from typing import Literal

import pytest
import torch

from apt_warp.cli import main
from apt_warp.config_set import SetError, set_fields
from apt_warp.tvae.frozen import FrozenDecoders

torch.set_num_threads(1)


class Mode(enum.Enum):
    FAST = "fast"
    SLOW = "slow"


@dataclass(frozen=True)
class Inner:
    gain: float = 1.0
    steps: int = 3


@dataclass(frozen=True)
class Outer:
    flag: bool = False
    name: str = "a"
    limit_m: float | None = None
    kind: Literal["sum", "exp"] = "sum"
    mode: Mode = Mode.FAST
    span: tuple[float, float] = (0.0, 1.0)
    terms: tuple[str, ...] = ()
    weights: dict[str, float] = field(default_factory=lambda: {"a": 1.0, "b": -2.0})
    inner: Inner = field(default_factory=Inner)

    def __post_init__(self):
        if self.span[0] > self.span[1]:
            raise ValueError(f"span must be (low, high), got {self.span}")


def test_text_is_read_against_each_field_type():
    got = set_fields(Outer(), {"flag": "true", "name": "b", "limit_m": "0.5", "kind": "exp", "mode": "SLOW",
                               "span": "0.5,2", "terms": "x,y", "weights.b": "3", "inner.gain": "2.5",
                               "inner.steps": "7"})
    assert got == Outer(flag=True, name="b", limit_m=0.5, kind="exp", mode=Mode.SLOW, span=(0.5, 2.0),
                        terms=("x", "y"), weights={"a": 1.0, "b": 3.0}, inner=Inner(gain=2.5, steps=7))
    assert set_fields(got, {"limit_m": "none", "span": "(1, 3)", "terms": ""}) == \
        Outer(flag=True, name="b", kind="exp", mode=Mode.SLOW, span=(1.0, 3.0), weights={"a": 1.0, "b": 3.0},
              inner=Inner(gain=2.5, steps=7))
    # typed values (an aliasing flag's) go through the same checks
    assert set_fields(Outer(), {"terms": ["x"], "inner.gain": 2}).inner.gain == 2.0
    with pytest.raises(SetError, match="expected str"):
        set_fields(Outer(), {"name": 3})


@pytest.mark.parametrize("change, message", [
    ({"inner.gian": "1"}, r"x\.inner\.gian: not a field of Inner \(did you mean 'gain'\?\); valid: gain, steps"),
    ({"weights.c": "1"}, r"not a key of x\.weights; valid: a, b"),
    ({"flag": "maybe"}, r"x\.flag='maybe': expected a bool"),
    ({"inner.steps": "1.5"}, r"expected int"),
    ({"limit_m": "far"}, r"expected float or None"),
    ({"kind": "max"}, r"expected one of 'sum', 'exp'"),
    ({"mode": "MEDIUM"}, r"expected one of FAST, SLOW"),
    ({"span": "1,2,3"}, r"expected 2 values"),
    ({"span": "2,1"}, r"span must be \(low, high\)"),  # the config's own check runs on the result
    ({"inner": "1"}, r"x\.inner is a config, not a value: set one of its fields"),
])
def test_a_bad_path_or_value_names_what_fits(change, message):
    with pytest.raises(SetError, match=message):
        set_fields(Outer(), change, "x.")


@dataclass(frozen=True)
class Optional_:
    inner: Inner | None = None  # None: Inner's defaults
    other: Inner | None = None  # None: off
    NONE_MEANS_DEFAULTS: typing.ClassVar[dict] = {"inner": Inner}


def test_a_none_that_means_defaults_is_set_on_the_defaults():
    got = set_fields(Optional_(), {"inner.steps": "7"})
    assert got.inner == Inner(gain=1.0, steps=7) and got.other is None
    with pytest.raises(SetError, match=r"other is None in this config"):
        set_fields(Optional_(), {"other.steps": "7"})


def _teacher_env(*sets, **flags):
    from apt_warp.tasks.teacher import make_config, make_env

    args = argparse.Namespace(preset="default", num_envs=2, seed=3, env_preset=None, fake_env=False, set=list(sets),
                              **flags)
    return make_env(args, make_config(args), FrozenDecoders.random_init(seed=0), "cpu")


def test_a_reward_weight_set_on_the_command_line_scales_its_column_of_the_reward():
    """One step from the same seed: the lin-vel tracking column of the env's weighted terms is
    2.5 / w0 times the default env's, every other column unchanged."""
    from kernels.rewards import REWARD_TERMS, TERM_INDEX

    w0, lin = dict(REWARD_TERMS)["lin_vel_tracking"], TERM_INDEX["lin_vel_tracking"]
    a, b = _teacher_env(), _teacher_env("env.rewards.weights.lin_vel_tracking=2.5")
    assert b.cfg.rewards.weights["lin_vel_tracking"] == 2.5
    assert float(b._term_scale[lin]) == pytest.approx(2.5 * b.cfg.policy_dt_s)
    for env in (a, b):
        env.step(torch.zeros(env.num_envs, env.num_actions))
    sa, sb = a.b.episode_sums.clone(), b.b.episode_sums.clone()
    assert float(sa[:, lin].abs().sum()) > 0
    torch.testing.assert_close(sb[:, lin], sa[:, lin] * (2.5 / w0))
    others = [i for i in range(sa.shape[1]) if i != lin]
    torch.testing.assert_close(sb[:, others], sa[:, others])


def test_nested_fields_and_aliasing_flags_reach_the_env():
    env = _teacher_env("env.terminations.max_roll_rad=0.9", "env.randomization.friction_range=0.6,1.1",
                       "env.sim.kp_Nm_per_rad=60", "env.rewards.composition=sum", reward_composition="clip",
                       penalty_curriculum=0.5)
    c = env.cfg
    assert c.terminations.max_roll_rad == 0.9 and c.randomization.friction_range == (0.6, 1.1)
    assert c.sim.kp_Nm_per_rad == 60.0 and c.sim.num_worlds == 2
    # the flag is an alias of its field; a --set of the same field comes later and wins
    assert c.rewards.composition == "sum" and c.rewards.penalty_curriculum_init == 0.5


def test_command_line_errors_name_the_valid_fields_and_sections(capsys):
    common = ["--task", "teacher", "--fake-env", "--stub-decoders", "--max-iterations", "1"]
    assert main([*common, "--set", "env.rewards.wieghts.lin_vel_tracking=2"]) == 2
    err = capsys.readouterr().err
    assert "env.rewards.wieghts: not a field of RewardConfig (did you mean 'weights'?)" in err
    assert "valid: weights, gait_schedule_iterations" in err
    assert main([*common, "--set", "env.terminations.max_roll_rad=steep"]) == 2
    assert "env.terminations.max_roll_rad='steep': expected float" in capsys.readouterr().err
    assert main([*common, "--set", "evn.seed=1"]) == 2
    assert "no config section 'evn' (did you mean 'env'?); it takes env, teacher" in capsys.readouterr().err
    assert main([*common, "--set", "env.num_envs=8"]) == 2
    assert "env.num_envs is set by --num-envs" in capsys.readouterr().err
    assert main([*common, "--set", "teacher.learning_rate"]) == 2
    assert "expected SECTION.FIELD=VALUE" in capsys.readouterr().err
    assert main(["--task", "dataset", "--set", "env.seed=1"]) == 2
    assert "it takes no --set" in capsys.readouterr().err


def test_the_run_directory_stores_the_resolved_config_the_checkpoint_records(tmp_path, capsys):
    from apt_warp.env.config import EnvConfig
    from apt_warp.rl.checkpoint import read_checkpoint
    from apt_warp.rl.config import TeacherConfig

    out = tmp_path / "t"
    assert main(["--task", "teacher", "--stub-decoders", "--num-envs", "2", "--max-iterations", "1", "--no-plots",
                 "--out", str(out), "--set", "env.rewards.weights.foot_airtime=0.5",
                 "--set", "env.commands.heading_range_rad=(-1.0, 1.0)", "--set", "teacher.learning_rate=2e-4"]) == 0
    text = capsys.readouterr().out
    assert "resolved config ->" in text and "rewards.weights.foot_airtime=0.5" in text
    resolved = json.loads((out / "resolved_config.json").read_text())
    assert resolved["set"][0] == "env.rewards.weights.foot_airtime=0.5"
    env, teacher = EnvConfig.from_dict(resolved["env"]), TeacherConfig.from_dict(resolved["teacher"])
    assert env.rewards.weights["foot_airtime"] == 0.5 and env.commands.heading_range_rad == (-1.0, 1.0)
    assert teacher.learning_rate == 2e-4
    recorded = read_checkpoint(out / "model_0.pt")["teacher_cfg"]
    assert EnvConfig.from_dict(recorded["env_cfg"]) == env and recorded["learning_rate"] == 2e-4


def test_teacher_flag_aliases_name_real_fields_and_flags():
    """Every flag alias of the teacher is a flag of its parser and a field of the config it sets (a
    renamed field would otherwise drop the flag silently: make_config skips a dest argparse lacks)."""
    import dataclasses

    from apt_warp.env import EnvConfig
    from apt_warp.rl.config import TeacherConfig
    from apt_warp.tasks.command import build_parser
    from apt_warp.tasks.registry import get_task
    from apt_warp.tasks.teacher import ENV_FLAGS, TEACHER_FLAGS

    dests = {a.dest for a in build_parser(get_task("teacher"))._actions}
    assert set(TEACHER_FLAGS) | set(ENV_FLAGS) <= dests
    assert set(TEACHER_FLAGS) <= {f.name for f in dataclasses.fields(TeacherConfig)}
    for path in ENV_FLAGS.values():
        node = EnvConfig()
        for part in path.split("."):
            assert hasattr(node, part), path
            node = getattr(node, part)


def test_teacher_flags_and_set_reach_the_config():
    from apt_warp.tasks.command import parse_args
    from apt_warp.tasks.teacher import make_config

    _, args = parse_args(["--task", "teacher", "--num-envs", "8", "--warm-start", "w.pt", "--reset-gait-std", "--init-var-aux", "0.5",
                          "--set", "teacher.init_var_aux=0.25"])
    cfg = make_config(args)
    assert (cfg.num_envs, cfg.warm_start, cfg.reset_gait_std, cfg.init_var_aux) == (8, "w.pt", True, 0.25)  # --set last
