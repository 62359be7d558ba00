"""Configuration of the APT locomotion environment (SPEC sections 3, 6, 7; tables S1-S3)."""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field
from typing import ClassVar, Literal

from apt_warp.layouts import DEPTH_FRAMES
from apt_warp.sim.config import SimConfig
from kernels.rewards import REWARD_TERMS
from kernels.sensor_layout import DepthCameraConfig


@dataclass
class CommandConfig:
    """Velocity commands (paper Methods, SPEC 6). Sampled per episode and every ``resample_s``."""

    vx_range_m_s: tuple[float, float] = (-1.0, 7.0)
    vy_range_m_s: tuple[float, float] = (-1.0, 1.0)
    heading_range_rad: tuple[float, float] = (-1.4, 1.4)
    fast_vx_m_s: float = 2.0  # above it: vy = 0 and heading in fast_heading_range
    fast_heading_range_rad: tuple[float, float] = (-0.05, 0.05)
    high_stairs_vx_range_m_s: tuple[float, float] = (-1.0, 1.5)
    high_stairs_min_level: int = 7  # stairs lanes at this level index or above count as 'high stairs'
    heading_kp: float = 1.0  # yaw-rate command = kp * heading error [rad/s per rad]
    max_yaw_rate_rad_s: float = 1.5
    standing_probability: float = 0.1  # share of commands that are exactly zero (standing mode)
    standing_speed_m_s: float = 0.2  # |v_cmd_xy| below this (and no yaw) is standing mode
    resample_s: float | None = 10.0  # [s] new commands for running episodes this often (legged_gym); None: per episode
    # vx curriculum (legged_gym's command curriculum; not in the paper, which samples -1..7 m/s from the
    # first iteration): the top of the vx range starts at vx_curriculum_init_max_m_s and rises by
    # vx_curriculum_step_m_s, at most once per vx_curriculum_interval_s of simulated time, whenever the
    # episodes that ended since the last update tracked vx well (time-weighted mean of the lin-vel tracking
    # term above vx_curriculum_threshold of its maximum). Under the paper's range and a 0.25 tracking
    # kernel a standing robot earns almost nothing for most commands (exp(-(4 m/s)^2 / 0.25)), so there is
    # little signal towards walking; docs/teacher.md.
    vx_curriculum: bool = False
    vx_curriculum_init_max_m_s: float = 1.5
    vx_curriculum_step_m_s: float = 0.5
    vx_curriculum_threshold: float = 0.8
    vx_curriculum_interval_s: float = 20.0

    def __post_init__(self) -> None:
        lo, hi = self.vx_range_m_s
        if not lo <= hi:
            raise ValueError(f"vx_range_m_s must be (low, high) with low <= high, got {self.vx_range_m_s}")
        if self.resample_s is not None and not self.resample_s > 0:
            raise ValueError(f"resample_s must be > 0 seconds, or None (commands per episode only), got {self.resample_s}")
        if self.vx_curriculum:
            if not lo <= self.vx_curriculum_init_max_m_s <= hi:
                raise ValueError(f"vx_curriculum_init_max_m_s must lie in vx_range_m_s {self.vx_range_m_s}, "
                                 f"got {self.vx_curriculum_init_max_m_s}")
            if not self.vx_curriculum_step_m_s > 0 or not self.vx_curriculum_interval_s > 0:
                raise ValueError("vx_curriculum_step_m_s and vx_curriculum_interval_s must be > 0")
            if not 0.0 < self.vx_curriculum_threshold < 1.0:
                raise ValueError(f"vx_curriculum_threshold must be in (0, 1), got {self.vx_curriculum_threshold}")


RewardComposition = Literal["sum", "clip", "exp"]
REWARD_COMPOSITIONS = typing.get_args(RewardComposition)


@dataclass
class RewardConfig:
    """Table S3 weights; rewards are per second, i.e. multiplied by the policy dt (legged_gym)."""

    weights: dict[str, float] = field(default_factory=lambda: dict(REWARD_TERMS))
    # N of S3's schedules, c_gd = 1 - it/N, c_gc = (1 - it/N) + it/(3N), both held at their end values past N;
    # S3's literal 50,000 here, the teacher's own N from TeacherConfig.schedule_iterations (--schedule-iterations)
    gait_schedule_iterations: float = 50000.0
    gait_diversity_mean: Literal["episode", "filled"] = "episode"
    """What psi_bar of the gait-diversity term averages. 'episode': this episode's gait choices so far,
    at most the newest T_psi^l = 10 (S2: 'its mean over time steps 1 to t'), so a robot that alternates
    from its first choice on is at 0.5 from its second. 'filled': all 10 entries of the history, which
    the episode's first choice fills, so that robot pays for 5 s (the code before 2026-12-23, under
    which the shipped lineage trained). The observed gait history is filled either way."""
    motor_phase_resistance_ohm: float = 0.57  # S2
    motor_torque_constant_Nm_A: float = 0.72  # S2
    velocity_average_s: float = 0.1  # time constant of the averaged body velocity v-bar (S2)
    composition: RewardComposition = "exp"
    """How a step's weighted terms (termination excluded) become its reward; the paper is silent.
    'sum': the plain sum. 'clip': the sum clipped at zero (legged_gym's only_positive_rewards).
    'exp': r_pos * exp(r_neg / exp_temperature_per_s), r_pos and r_neg being the sums of the positive
    and negative weighted terms per second, so the reward stays >= 0 and every penalty keeps a
    gradient while it outweighs tracking. The termination penalty is added after each. Unclipped,
    the S3 penalties outweigh tracking early in training and ending the episode is the best return
    (a 250-iteration CPU run, 64 envs on flat ground: episodes of about 5 policy steps); clipped, every
    step of the untrained policy scores 0 (docs/observations.md). Logged per-term sums are never composed."""
    exp_temperature_per_s: float = 25.0
    """T [reward/s]. d/dr_neg of r_pos exp(r_neg/T) peaks over T at T = |r_neg|; the untrained policy's
    penalties are about -30/s (experiments/results/reward_composition_cpu.json), hence 25."""
    penalty_curriculum_init: float = 1.0
    """k_0 of a penalty curriculum (Lee et al. 2020, Hwangbo et al. 2019): the regularisation and style
    penalties (negative S3 weights except termination and the gait terms, which have their own
    schedules) are multiplied by k = k_0 ** (decay ** iteration), rising from k_0 to 1. 1 = off
    (the S3 weights from the first iteration); the teacher's --penalty-curriculum sets it (docs/teacher.md)."""
    penalty_curriculum_decay: float = 0.997  # Lee et al. 2020: k_{c,t+1} = k_{c,t} ** 0.997
    additive_terms: tuple[str, ...] = ()
    """S3 terms added to the composed reward as they are, like the termination penalty, instead of being
    composed. Under 'exp' a penalty only damps the positive part: the gait-diversity term at a bound
    share of 0.13 (-15 x 0.37^2 = -2 /s) costs exp(-2/25) = 8 % of it, where the paper's plain sum makes
    it as large as the whole tracking reward. ('gait_diversity',) gives it that weight back, but a robot
    that keeps one gait then pays -3.75 /s, more than the rest of its reward, so ending the episode pays:
    a GPU run collapsed to 7-step episodes with it (docs/findings/teacher.md)."""

    def __post_init__(self) -> None:
        if self.composition not in REWARD_COMPOSITIONS:
            raise ValueError(f"composition must be one of {REWARD_COMPOSITIONS}, got {self.composition!r}")
        if self.gait_diversity_mean not in ("episode", "filled"):
            raise ValueError(f"gait_diversity_mean must be 'episode' or 'filled', got {self.gait_diversity_mean!r}")
        if not self.exp_temperature_per_s > 0:
            raise ValueError(f"exp_temperature_per_s must be > 0, got {self.exp_temperature_per_s}")
        if not 0.0 < self.penalty_curriculum_init <= 1.0:
            raise ValueError(f"penalty_curriculum_init must be in (0, 1], got {self.penalty_curriculum_init}")
        if not 0.0 < self.penalty_curriculum_decay <= 1.0:
            raise ValueError(f"penalty_curriculum_decay must be in (0, 1], got {self.penalty_curriculum_decay}")
        unknown = sorted(set(self.additive_terms) - set(self.weights))
        if unknown:
            raise ValueError(f"additive_terms: unknown S3 terms {unknown}; valid: {sorted(self.weights)}")
        self.additive_terms = tuple(self.additive_terms)

    def penalty_scale(self, iteration: int) -> float:
        """The curriculum factor k at a training iteration (closed form, so a resume lands on it)."""
        return float(self.penalty_curriculum_init ** (self.penalty_curriculum_decay ** max(int(iteration), 0)))


@dataclass
class TerminationConfig:
    max_roll_rad: float = 1.2
    max_pitch_rad: float = 1.2
    contact_force_N: float = 1.0  # trunk or thigh contact above this terminates (SimConfig.body_ground_contacts)
    body_clearance_m: float = 0.0  # trunk, thigh or shank lower than this above the terrain terminates (either setting)
    joint_limit_margin_rad: float = 0.0  # beyond the MJCF range by more than this terminates
    min_base_height_m: float = 0.15  # fell through or collapsed
    # Instability guard: a world beyond these speeds has blown up (5x the motors' 25-30 rad/s, 4x the
    # robot's top speed) and is treated like a non-finite one: reset, zero reward, no bootstrap.
    # The first H100 run logged episode means of -1.4e7 /s for joint acceleration from such worlds.
    max_joint_speed_rad_s: float = 150.0
    max_base_speed_m_s: float = 30.0


def check_reference_init_share(share: float) -> float:
    """``RandomizationConfig.reference_init_share`` must be a share in [0, 1]; returns it."""
    if not 0.0 <= share <= 1.0:
        raise ValueError(f"reference_init_share must be in [0, 1], got {share}")
    return share


@dataclass
class RandomizationConfig:
    friction_range: tuple[float, float] = (0.5, 1.25)
    eval_friction: float = 0.85  # paper: friction 0.85 at evaluation
    added_mass_range_kg: tuple[float, float] = (-2.0, 5.0)
    init_joint_noise_rad: float = 0.1
    init_base_vel_noise_m_s: float = 0.2
    # Spawn no foot inside the ground: the joint noise (a foot moves up to ~5 cm) and the rough
    # noise under the feet (up to +-6 cm) can put one there, and the solver then throws the robot
    # out at hundreds of rad/s (seen on the CPU: 4.3 kN on one foot, 190 rad/s a step later). Each
    # reset world is lifted until its lowest foot clears the terrain by this much [m].
    spawn_foot_clearance_m: float = 0.005
    # Share of resets that start from a motion-dataset frame (apt_warp/env/reference.py; not in the
    # paper; needs AptEnv(reference=...)). 0 = every reset starts from the default stance.
    reference_init_share: float = 0.0
    init_yaw_range_rad: tuple[float, float] = (-0.3, 0.3)
    randomize_friction: bool = True
    randomize_mass: bool = True


@dataclass
class EnvConfig:
    num_envs: int = 16
    device: str = "cpu"
    seed: int = 0
    episode_length_s: float = 20.0
    gait_switch_period_steps: int = 50  # 2 Hz at 100 Hz policy; the chosen decoder is held 0.5 s
    terrain: object | None = None  # terrains.TerrainConfig, or None for a flat plane
    curriculum: object | None = None  # terrains.curriculum.CurriculumConfig of the lanes (None: its defaults)
    # for --set env.curriculum.FIELD: the nested configs whose None stands for their defaults
    NONE_MEANS_DEFAULTS: ClassVar[dict] = {"curriculum": lambda: _nested_types()[(EnvConfig, "curriculum")]()}
    evaluation: bool = False  # fixed friction (eval_friction), no mass randomisation
    # replay the torch parts of the step as CUDA graphs (GPU only, apt_warp/graphs.py): far fewer
    # host launches per step; config values read by those parts are frozen at capture
    cuda_graphs: bool = False
    sim: SimConfig = field(default_factory=SimConfig)
    commands: CommandConfig = field(default_factory=CommandConfig)
    rewards: RewardConfig = field(default_factory=RewardConfig)
    terminations: TerminationConfig = field(default_factory=TerminationConfig)
    randomization: RandomizationConfig = field(default_factory=RandomizationConfig)
    # the student's depth images: observation group "depth" [N, depth_frames, 58, 87], newest first,
    # rendered at every policy step (off by default: the teacher reads height samples instead)
    depth_camera: DepthCameraConfig | None = None
    depth_frames: int = DEPTH_FRAMES

    def __post_init__(self) -> None:
        if self.num_envs <= 0:
            raise ValueError(f"num_envs must be positive, got {self.num_envs}")
        if self.depth_frames < 1:
            raise ValueError(f"depth_frames must be >= 1, got {self.depth_frames}")
        unknown = set(self.rewards.weights) - {n for n, _ in REWARD_TERMS}
        if unknown:
            raise ValueError(f"unknown reward terms {sorted(unknown)}; known: {[n for n, _ in REWARD_TERMS]}")
        self.sim = dataclasses.replace(self.sim, num_worlds=self.num_envs, device=self.device)

    @property
    def policy_dt_s(self) -> float:
        return self.sim.policy_dt_s

    @property
    def max_episode_length(self) -> int:
        return int(round(self.episode_length_s / self.policy_dt_s))

    @classmethod
    def preset(cls, name: str = "default", num_envs: int | None = None, device: str = "cpu", **changes) -> EnvConfig:
        """'default': a few flat-plane worlds for CPU; 'obstacles': the small obstacle course;
        'paper': 4096 worlds on the paper-sized obstacle course (S4)."""
        from terrains.config import TerrainConfig

        if name == "default":
            cfg = dict(num_envs=num_envs or 16, terrain=None)
        elif name == "obstacles":
            cfg = dict(num_envs=num_envs or 16, terrain=TerrainConfig())
        elif name == "paper":
            cfg = dict(num_envs=num_envs or 4096, terrain=TerrainConfig.paper())
        else:
            raise ValueError(f"unknown env preset {name!r}; choose from 'default', 'obstacles', 'paper'")
        cfg.update(changes)
        return cls(device=device, **cfg)

    # ------------------------------------------------------------------ serialisation (checkpoints)
    def to_dict(self) -> dict:
        """Plain data (dicts, tuples, numbers, strings, None) of every field, the terrain, curriculum and
        depth-camera configs included: what a teacher checkpoint records as ``teacher_cfg["env_cfg"]``."""
        return _plain_fields(self)

    @classmethod
    def from_dict(cls, data: dict, notes: list[str] | None = None) -> EnvConfig:
        """The config :meth:`to_dict` wrote (lists read back as tuples, as from JSON). A key this code
        does not know (a file from newer or older code) is skipped, a field the file lacks keeps today's
        default; both are appended to ``notes`` as ``"<dotted.name>: ..."``."""
        return _from_plain(cls, data, notes if notes is not None else [], "")


def _nested_types() -> dict[tuple[type, str], type]:
    """The dataclass of each config-valued field (terrain and curriculum are typed ``object``)."""
    from kernels.sensor_layout import DepthCameraConfig
    from terrains.config import TerrainConfig
    from terrains.curriculum import CurriculumConfig

    return {(EnvConfig, "sim"): SimConfig, (EnvConfig, "commands"): CommandConfig,
            (EnvConfig, "rewards"): RewardConfig, (EnvConfig, "terminations"): TerminationConfig,
            (EnvConfig, "randomization"): RandomizationConfig, (EnvConfig, "terrain"): TerrainConfig,
            (EnvConfig, "curriculum"): CurriculumConfig, (EnvConfig, "depth_camera"): DepthCameraConfig}


def _plain_fields(obj) -> dict:
    def plain(v):
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            return _plain_fields(v)
        if isinstance(v, (list, tuple)):
            return tuple(plain(x) for x in v)
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        return v

    return {f.name: plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}


def _tuples(v):
    if isinstance(v, (list, tuple)):
        return tuple(_tuples(x) for x in v)
    if isinstance(v, dict):
        return {k: _tuples(x) for k, x in v.items()}
    return v


# Fields whose behaviour older code had without the field: a record that lacks one trained under this
# value, not under today's default ((config class, field) -> value)
BEFORE_THE_FIELD = {(RewardConfig, "gait_diversity_mean"): "filled"}


def _from_plain(cls: type, data: dict, notes: list[str], prefix: str):
    nested = _nested_types()
    names = {f.name for f in dataclasses.fields(cls)}
    notes += [f"{prefix}{k}: not a field of today's {cls.__name__} (ignored)" for k in data if k not in names]
    values = {}
    for k in sorted(names - set(data)):
        if (cls, k) in BEFORE_THE_FIELD:
            values[k] = BEFORE_THE_FIELD[(cls, k)]
            notes.append(f"{prefix}{k}: not in the file (the code before the field: {values[k]!r})")
        else:
            notes.append(f"{prefix}{k}: not in the file (today's default)")
    for k in names & set(data):
        v, sub = data[k], nested.get((cls, k))
        values[k] = _from_plain(sub, v, notes, f"{prefix}{k}.") if sub is not None and isinstance(v, dict) else _tuples(v)
    return cls(**values)


def config_differences(a, b, prefix: str = "") -> list[tuple[str, object, object]]:
    """(dotted field name, value in ``a``, value in ``b``) of every leaf where two configs (dataclasses or
    :meth:`EnvConfig.to_dict` dicts) differ; a sub-config that is None in one of them is one entry."""
    da = _plain_fields(a) if dataclasses.is_dataclass(a) else a
    db = _plain_fields(b) if dataclasses.is_dataclass(b) else b
    out = []
    for k in list(dict.fromkeys([*da, *db])):
        va, vb = _tuples(da.get(k)), _tuples(db.get(k))
        if isinstance(va, dict) and isinstance(vb, dict):
            out += config_differences(va, vb, f"{prefix}{k}.")
        elif va != vb:
            out.append((f"{prefix}{k}", va, vb))
    return out


def get_field(cfg, name: str):
    """The value of dotted field ``name`` ("sim.kp_Nm_per_rad") of a config; None below a None sub-config."""
    for part in name.split("."):
        if cfg is None:
            return None
        cfg = getattr(cfg, part)
    return cfg


def copy_fields(cfg, source, names) -> object:
    """``cfg`` with the dotted fields ``names`` taken from ``source`` (a config of the same class); a
    sub-config that is None in ``cfg`` is taken from ``source`` whole."""
    for name in names:
        head, _, rest = name.partition(".")
        sub_src = getattr(source, head)
        if not rest or getattr(cfg, head) is None or sub_src is None:
            cfg = dataclasses.replace(cfg, **{head: sub_src})
        else:
            cfg = dataclasses.replace(cfg, **{head: copy_fields(getattr(cfg, head), sub_src, [rest])})
    return cfg
