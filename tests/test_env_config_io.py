"""``EnvConfig.to_dict`` / ``from_dict``: the env config a checkpoint records comes back as it was."""

import json

from apt_warp.env.config import CommandConfig, EnvConfig, config_differences, copy_fields
from apt_warp.sim.config import SimConfig


def _hand_set() -> EnvConfig:
    from terrains.config import TerrainConfig
    from terrains.curriculum import CurriculumConfig

    return EnvConfig(num_envs=3, episode_length_s=7.5,
                     sim=SimConfig(kp_Nm_per_rad=61.5, motor_speed_envelope=False, decimation=5),
                     commands=CommandConfig(vx_range_m_s=(-0.5, 3.25), vx_curriculum=True, vx_curriculum_init_max_m_s=1.0),
                     terrain=TerrainConfig(global_noise="uniform", types=("stairs", "gap"), levels=(0, 4)),
                     curriculum=CurriculumConfig(init_max_level=3))


def test_a_hand_set_config_survives_to_dict_json_and_from_dict():
    cfg = _hand_set()
    notes = []
    back = EnvConfig.from_dict(json.loads(json.dumps(cfg.to_dict())), notes)  # JSON turns tuples into lists
    assert back == cfg and notes == []
    assert back.sim.kp_Nm_per_rad == 61.5 and back.sim.motor_speed_envelope is False and back.sim.num_worlds == 3
    assert back.commands.vx_range_m_s == (-0.5, 3.25) and isinstance(back.commands.vx_range_m_s, tuple)
    assert back.terrain.global_noise == "uniform" and back.terrain.levels == (0, 4)
    assert back.curriculum.init_max_level == 3 and back.rewards.weights == cfg.rewards.weights


def test_unknown_and_missing_fields_are_reported_not_fatal():
    data = _hand_set().to_dict()
    data["sim"]["future_knob"] = 1.0  # a file from newer code
    del data["terminations"]["max_base_speed_m_s"]  # a file from older code
    data["shiny_new_group"] = {}
    notes = []
    back = EnvConfig.from_dict(data, notes)
    assert back.sim.kp_Nm_per_rad == 61.5 and back.terminations.max_base_speed_m_s == 30.0
    assert any(n.startswith("sim.future_knob: not a field") for n in notes)
    assert any(n.startswith("terminations.max_base_speed_m_s: not in the file") for n in notes)
    assert any(n.startswith("shiny_new_group: not a field") for n in notes) and len(notes) == 3


def test_differences_name_the_dotted_fields_and_copy_fields_takes_them():
    a, b = _hand_set(), EnvConfig(num_envs=3)
    diffs = {name: (x, y) for name, x, y in config_differences(a, b)}
    assert diffs["sim.kp_Nm_per_rad"] == (61.5, 80.0) and diffs["sim.motor_speed_envelope"] == (False, True)
    assert diffs["terrain"][1] is None and "num_envs" not in diffs
    c = copy_fields(a, b, ["sim.kp_Nm_per_rad", "terrain"])
    assert c.sim.kp_Nm_per_rad == 80.0 and c.sim.motor_speed_envelope is False and c.terrain is None
    assert c.commands == a.commands


def test_export_and_student_take_the_recorded_env_on_their_own_scene():
    """with_scene: the checkpoint's dynamics and rules, the caller's terrain, scale, sensors and eval
    friction; no record (an older file): the caller's config as it is."""
    from apt_warp.env.config import TerminationConfig
    from apt_warp.tasks.env_record import with_scene
    from kernels.sensor_layout import DepthCameraConfig

    trained = EnvConfig(num_envs=2, gait_switch_period_steps=40, sim=SimConfig(kp_Nm_per_rad=60.0),
                        terminations=TerminationConfig(max_roll_rad=0.9))
    base = EnvConfig.preset("obstacles", num_envs=4, evaluation=True, depth_camera=DepthCameraConfig())
    cfg = with_scene(trained, base)
    assert cfg.sim.kp_Nm_per_rad == 60.0 and cfg.terminations.max_roll_rad == 0.9 and cfg.gait_switch_period_steps == 40
    assert cfg.num_envs == 4 and cfg.sim.num_worlds == 4 and cfg.evaluation and cfg.terrain == base.terrain
    assert cfg.depth_camera == DepthCameraConfig() and with_scene(None, base) is base


def test_a_record_from_before_the_gait_mean_field_keeps_the_old_rule():
    """A checkpoint's env record without rewards.gait_diversity_mean trained under the filled history:
    it reads back as 'filled' (today's default is 'episode'), with a note saying so."""
    from apt_warp.env import EnvConfig

    data = EnvConfig().to_dict()
    assert EnvConfig().rewards.gait_diversity_mean == "episode"
    del data["rewards"]["gait_diversity_mean"]
    notes = []
    back = EnvConfig.from_dict(data, notes)
    assert back.rewards.gait_diversity_mean == "filled"
    assert notes == ["rewards.gait_diversity_mean: not in the file (the code before the field: 'filled')"]
