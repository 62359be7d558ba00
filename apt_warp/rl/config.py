"""Configuration of the teacher stage (``train.py --task teacher``): one dataclass, table S4 defaults.

:func:`teacher_config` gives the named presets ("paper": table S4 at 4096 envs; "default": a small
CPU run); :meth:`TeacherConfig.train_cfg` turns a config into the dict rsl-rl's runner reads
(class names as ``"module:Class"`` strings, so the dict is plain data and goes into checkpoints).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

from apt_warp.env.config import RewardConfig

PAPER_SCHEDULE_ITERATIONS = int(RewardConfig().gait_schedule_iterations)  # S3: epoch / 50000

CURRICULA = ("staged", "full", "flat")
"""staged: the two flat levels only for ``flat_iterations``, then the full curriculum (one command);
full: the env's curriculum from the start; flat: the two flat levels for the whole run."""
GRAPH_CAPTURE_MODES = ("global", "thread_local", "relaxed")  # torch.cuda.graph's capture_error_mode


@dataclass(frozen=True)
class TeacherConfig:
    # rollout / batch (S4)
    num_envs: int = 4096  # S4: batch 204,800 = 4096 envs x 50
    num_steps_per_env: int = 50  # S4: horizon length (dt 0.01)
    max_iterations: int = 10_000  # not in the paper; our choice (docs/teacher.md)
    # PPO (S4)
    learning_rate: float = 3e-4  # S4
    schedule: str = "adaptive"  # S4: adaptive lr with a KL threshold
    desired_kl: float = 0.008  # S4: kl threshold
    gamma: float = 0.99  # S4: discount factor
    lam: float = 0.95  # GAE lambda; not in S4 (legged_gym / rsl-rl convention)
    clip_param: float = 0.2  # S4: clip ratio
    num_mini_batches: int = 5  # S4: minibatch 40,960 = 204,800 / 5
    num_learning_epochs: int = 5  # not in S4 (legged_gym / rsl-rl convention)
    value_loss_coef: float = 1.0  # rsl-rl default
    max_grad_norm: float = 1.0  # rsl-rl default
    use_clipped_value_loss: bool = True  # rsl-rl default
    # PPO epochs with the losses and the adaptive lr on the device (fused Adam): one host sync per update
    # instead of four per mini-batch; the same numbers as rsl-rl's loop (apt_warp/rl/ppo.py). Off until a
    # GPU has measured it (bench/teacher_update.py --loops rsl-rl sync-free)
    sync_free_update: bool = False
    # with sync_free_update: the mini-batch step captured once as a CUDA graph and replayed (CUDA only;
    # apt_warp/rl/minibatch_step.py). Off until a GPU has measured it (bench/teacher_update.py --loops graphed)
    graphed_update: bool = False
    # the policy side of each rollout step (act, time-out bootstrap, storage writes) as two CUDA graphs
    # (CUDA only; apt_warp/rl/rollout_step.py). Off until a GPU has measured it
    graphed_rollout: bool = False
    # torch.cuda.graph's capture_error_mode for the update and rollout graphs: "global" refuses an unsafe
    # CUDA call on any thread during a capture, "thread_local" only on the capturing one (the env's
    # segments use it), "relaxed" none. The GPU captures failed in every mode because of torch.normal's
    # host-side std check (experiments/results/graph_capture_probe_h100.json), not because of the mode
    graph_capture_mode: str = "global"
    # APT head (paper, "Actor and critic neural network" / "Reinforcement learning with APT")
    entropy_coef_latent: float = 1e-3  # S4 entropy coef, latent
    entropy_coef_aux: float = 1e-3  # S4 entropy coef, aux
    entropy_coef_gait: float = 0.0  # paper: zero for the gait logit
    mean_reg_coef_aux: float = 1e-5  # paper
    mean_reg_coef_gait: float = 5e-4  # paper
    latent_kl_coef: float = 2.5e-6  # paper
    init_var_latent: float = 1.0  # paper: log-variance 0
    init_var_aux: float = 1.0
    init_var_gait: float = 2.0  # paper: log-variance log 2
    # networks
    actor_hidden_dims: tuple[int, ...] = (512, 256, 128)  # paper
    critic_hidden_dims: tuple[int, ...] = (512, 256, 128)  # paper
    activation: str = "relu"  # paper
    extero_hidden_dims: tuple[int, ...] = (128, 64)  # paper: 128-64-32 with tanh out
    estimator_hidden_dims: tuple[int, ...] = (256, 128)  # our choice (Ji et al. 2022 use an MLP of this size)
    estimator_learning_rate: float = 1e-3  # our choice
    obs_normalization: bool = True  # rsl-rl EmpiricalNormalization on actor, estimator and critic inputs
    # curriculum schedule (docs/teacher.md, "Flat first, then obstacles")
    curriculum: str = "staged"
    flat_iterations: int = 500  # our choice: iterations on the two flat levels before the obstacles
    num_flat_levels: int = 2  # paper: two flat levels before the 10 curriculum levels
    # The reward composition, penalty curriculum, vx curriculum, CUDA graphs and reference-init share are
    # env settings (EnvConfig; --set env.*, or their teacher flags); the teacher's own env defaults are
    # ENV_CHANGES below. The env's S3 schedule length (rewards.gait_schedule_iterations) is this one:
    # the iteration at which S3's gait-diversity and gait-change coefficients reach their end values
    # (c_gd = 1 - it/N -> 0, c_gc -> 1/3); S3 writes N = 50,000 (PAPER_SCHEDULE_ITERATIONS), which no run
    # here reaches; 5,000 fits the lineages of 3,000-10,000 iterations (docs/teacher.md, "Gait schedules")
    schedule_iterations: int = 5_000
    # torch's float32 matmul precision for the run ('high' lets CUDA use TF32 in the networks; the PPO
    # update is 44 % of an iteration on an H100, docs/performance.md). Not measured on the losses yet
    matmul_precision: str = "highest"
    # initial mean aux action = the static stance offset (apt_warp.sim.stance.stance_aux_action): the
    # zero action stands instead of sagging. Not in the paper; off, as it trained worse in a CPU A/B
    # (docs/teacher.md, "Starting options")
    aux_stance_init: bool = False
    # motion-dataset frames per gait loaded for the env's reference-frame resets (reference state
    # initialisation, EnvConfig.randomization.reference_init_share > 0; apt_warp/env/reference.py)
    reference_frames_per_gait: int = 4096
    # actor weights to start from (a teacher policy file or checkpoint, e.g. the behaviour-cloned trot of
    # --task bc); the action std still starts at init_var_*, the critic fresh. Not in the paper
    init_policy: str | None = None
    # a policy file or checkpoint to continue from without an exact resume (actor with its std, critic,
    # learning rate, iteration; fresh optimiser and env): a run carried on in another session
    warm_start: str | None = None
    # after the warm start, set the gait logit's std back to sqrt(init_var_gait): the paper's zero
    # gait entropy lets it shrink (1.54 at iteration 179, 0.47 at 3053), and then one gait is sampled
    reset_gait_std: bool = False
    # bookkeeping
    save_interval: int = 100
    init_at_random_ep_len: bool = True  # legged_gym convention: desynchronise episode ends

    def __post_init__(self) -> None:
        if self.curriculum not in CURRICULA:
            raise ValueError(f"curriculum must be one of {CURRICULA}, got {self.curriculum!r}")
        if self.num_envs * self.num_steps_per_env < self.num_mini_batches:
            raise ValueError("num_envs * num_steps_per_env must be at least num_mini_batches")
        if self.matmul_precision not in ("highest", "high", "medium"):
            raise ValueError(f"matmul_precision must be highest, high or medium, got {self.matmul_precision!r}")
        if self.reset_gait_std and not self.warm_start:
            raise ValueError("reset_gait_std applies to a warm start (init_policy starts the std at init_var_gait already)")
        if self.init_policy and self.warm_start:
            raise ValueError("init_policy and warm_start exclude each other: warm_start already brings the actor")
        if min(self.init_var_latent, self.init_var_aux, self.init_var_gait) <= 0:
            raise ValueError("init_var_latent, init_var_aux and init_var_gait must be > 0")
        if self.graph_capture_mode not in GRAPH_CAPTURE_MODES:
            raise ValueError(f"graph_capture_mode must be one of {GRAPH_CAPTURE_MODES}, got {self.graph_capture_mode!r}")
        if self.schedule_iterations < 1:
            raise ValueError(f"schedule_iterations must be >= 1, got {self.schedule_iterations}")
        if self.flat_iterations < 0 or self.num_flat_levels < 1:
            raise ValueError("flat_iterations must be >= 0 and num_flat_levels >= 1")

    def train_cfg(self, run_name: str | None = None, stance_aux: list[float] | None = None) -> dict:
        """The rsl-rl ``OnPolicyRunner`` configuration dict; ``stance_aux`` (12 floats, from the env's
        robot and PD gains) becomes the actor's initial aux bias when ``aux_stance_init`` is on."""
        return {
            "num_steps_per_env": self.num_steps_per_env,
            "save_interval": self.save_interval,
            "run_name": run_name,
            "logger": "tensorboard",
            "check_for_nan": True,
            "obs_groups": {"actor": ["policy", "extero"], "critic": ["critic"]},
            "algorithm": {
                "class_name": "apt_warp.rl.ppo:AptPPO",
                "learning_rate": self.learning_rate,
                "schedule": self.schedule,
                "desired_kl": self.desired_kl,
                "gamma": self.gamma,
                "lam": self.lam,
                "clip_param": self.clip_param,
                "num_mini_batches": self.num_mini_batches,
                "num_learning_epochs": self.num_learning_epochs,
                "value_loss_coef": self.value_loss_coef,
                "max_grad_norm": self.max_grad_norm,
                "use_clipped_value_loss": self.use_clipped_value_loss,
                "estimator_learning_rate": self.estimator_learning_rate,
                "sync_free_update": self.sync_free_update,
                "graphed_update": self.graphed_update,
                "graphed_rollout": self.graphed_rollout,
                "graph_capture_mode": self.graph_capture_mode,
            },
            "actor": {
                "class_name": "apt_warp.rl.models:AptActor",
                "hidden_dims": list(self.actor_hidden_dims),
                "activation": self.activation,
                "obs_normalization": self.obs_normalization,
                "extero_hidden_dims": list(self.extero_hidden_dims),
                "estimator_hidden_dims": list(self.estimator_hidden_dims),
                "aux_init_bias": list(stance_aux) if self.aux_stance_init and stance_aux is not None else None,
                "distribution_cfg": {
                    "class_name": "apt_warp.rl.distribution:AptGaussianDistribution",
                    "init_var_latent": self.init_var_latent,
                    "init_var_aux": self.init_var_aux,
                    "init_var_gait": self.init_var_gait,
                    "entropy_coef_latent": self.entropy_coef_latent,
                    "entropy_coef_aux": self.entropy_coef_aux,
                    "entropy_coef_gait": self.entropy_coef_gait,
                    "mean_reg_coef_aux": self.mean_reg_coef_aux,
                    "mean_reg_coef_gait": self.mean_reg_coef_gait,
                    "latent_kl_coef": self.latent_kl_coef,
                },
            },
            "critic": {
                "class_name": "rsl_rl.models:MLPModel",
                "hidden_dims": list(self.critic_hidden_dims),
                "activation": self.activation,
                "obs_normalization": self.obs_normalization,
            },
        }

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "TeacherConfig":
        names = {f.name for f in fields(cls)}
        kw = {k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items() if k in names}
        return cls(**kw)


# The teacher's env settings that are not EnvConfig's defaults (dotted EnvConfig fields, as --set env.*
# takes them; applied before the teacher's flags and --set). Command curriculum: the top of the vx range
# grows from 1.5 m/s to the paper's 7 m/s as tracking allows (CommandConfig.vx_curriculum; not in the
# paper; docs/teacher.md).
ENV_CHANGES: dict[str, object] = {"commands.vx_curriculum": True}

# Where --preset paper is not tables S1-S5 read literally: setting -> (the paper's value, why we depart);
# "env.<field>" names an EnvConfig field, the others TeacherConfig fields.
PAPER_LITERAL: dict[str, tuple[object, str]] = {
    "env.rewards.composition": ("sum", "S3 lists weights only; a plain sum of them taught the untrained policy to end "
                                  "its episodes (docs/teacher.md, 'Reward composition')"),
    "env.commands.vx_curriculum": (False, "the paper samples vx in -1..7 m/s from the start; we open the top as tracking allows"),
    "curriculum": ("full", "we hold every env on the two flat levels for flat_iterations first"),
    "schedule_iterations": (PAPER_SCHEDULE_ITERATIONS, "S3's epoch/50000 ends its gait schedules after 50,000 "
                                                       "iterations, which no run here reaches"),
}


def setting_of(cfg: "TeacherConfig", env_cfg, name: str):
    """The value of a :data:`PAPER_LITERAL` setting: ``env.<field>`` of ``env_cfg``, else of ``cfg``."""
    from apt_warp.env.config import get_field

    return get_field(env_cfg, name[4:]) if name.startswith("env.") else getattr(cfg, name)


def paper_departures(cfg: "TeacherConfig", env_cfg) -> list[dict]:
    """The settings of ``cfg`` and its env's ``env_cfg`` that differ from the paper's literal values, each
    with both values and why; an S3 weight other than the table's is one (set by the command)."""
    rows = [{"setting": k, "ours": setting_of(cfg, env_cfg, k), "paper": paper, "why": why}
            for k, (paper, why) in PAPER_LITERAL.items() if setting_of(cfg, env_cfg, k) != paper]
    weights = env_cfg.rewards.weights
    return rows + [{"setting": f"env.rewards.weights.{name}", "ours": weights.get(name), "paper": paper,
                    "why": "set by this command (--set)"}
                   for name, paper in RewardConfig().weights.items() if weights.get(name) != paper]


def teacher_env_changes(preset: str) -> dict[str, object]:
    """The env fields a teacher preset sets (:data:`ENV_CHANGES`; 'paper-literal': the paper's values)."""
    literal = {k[4:]: paper for k, (paper, _) in PAPER_LITERAL.items() if k.startswith("env.")}
    return {**ENV_CHANGES, **(literal if preset == "paper-literal" else {})}


PRESETS: dict[str, dict] = {
    "paper": {},
    # tables S3/S4 as written, where the paper preset departs from them (PAPER_LITERAL)
    "paper-literal": {k: paper for k, (paper, _) in PAPER_LITERAL.items() if not k.startswith("env.")},
    # A CPU laptop run in minutes: 16 envs, horizon 24, a few iterations, paper-sized networks.
    "default": {"num_envs": 16, "num_steps_per_env": 24, "max_iterations": 4, "num_mini_batches": 4,
                "flat_iterations": 2, "save_interval": 2},
}


def teacher_config(preset: str = "default", **overrides) -> TeacherConfig:
    if preset not in PRESETS:
        raise ValueError(f"unknown teacher preset {preset!r}; choose from {tuple(PRESETS)}")
    return replace(TeacherConfig(**PRESETS[preset]), **{k: v for k, v in overrides.items() if v is not None})
