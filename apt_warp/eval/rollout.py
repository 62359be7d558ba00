"""One evaluation run: a fixed command, a tau_dec scale and a gait mode, the deterministic teacher, flat
ground or lanes of one terrain type and level.

:func:`make_eval_env` builds a fresh :class:`~apt_warp.env.AptEnv` per run, or per :class:`CaseBatch` of runs
that share one env (the scorecard's lanes and flat cases on a GPU) (``evaluation=True``:
friction 0.85, no added mass; a flat plane, or :func:`eval_terrain`'s lanes; episodes longer than
the run, so no time-out ends one), whose command sampler can only draw the run's command; :func:`rollout` steps it for a fixed
number of policy steps and accumulates, per agent and on the device, what the metrics need
(:mod:`apt_warp.eval.metrics`). A gait mode other than ``auto`` overrides the policy's gait logit
(:class:`GaitOverride`): the paper's Auto vs fixed Trot vs fixed Bound comparison and its random
2 Hz gait switching.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import torch
from torch import nn

from apt_warp.eval.metrics import command_direction_w, positive_power_W
from apt_warp.layouts import ACTION

EPISODE_MARGIN_S = 1.0  # the env's episodes outlast the run by this much: no time-out inside a run
GAIT_MODES = ("auto", "trot", "bound", "random")
"""auto: the policy's own choice; trot / bound: that decoder at every switch instant; random: a fair
coin per agent at every 2 Hz switch instant, held until the next."""
FORCED_LOGIT = 8.0  # sigmoid(8) = 0.9997: a forced gait output reads as a clear choice in the observations


EVAL_LANES = 8  # at most this many replica lanes per terrain run: neighbouring robots see other obstacle draws


@dataclass(frozen=True)
class EvalCase:
    """One run: command (vx, vy) [m/s] in the base frame, heading [rad] in the world frame; on the flat
    plane, or with ``terrain`` (a ``terrains.config.TERRAIN_TYPES`` name) on lanes of that type at the
    paper's curriculum ``level`` (1..10)."""

    vx_m_s: float
    tau_dec_scale: float
    vy_m_s: float = 0.0
    heading_rad: float = 0.0
    gait: str = "auto"  # one of GAIT_MODES
    terrain: str | None = None
    level: int | None = None

    def __post_init__(self) -> None:
        from terrains.config import TERRAIN_TYPES, TerrainConfig

        if self.gait not in GAIT_MODES:
            raise ValueError(f"gait must be one of {GAIT_MODES}, got {self.gait!r}")
        if self.terrain is None:
            if self.level is not None:
                raise ValueError("a level needs a terrain type")
            return
        if self.terrain not in TERRAIN_TYPES:
            raise ValueError(f"terrain must be one of {', '.join(TERRAIN_TYPES)}, got {self.terrain!r}")
        top = TerrainConfig().num_curriculum_levels
        if self.level is None or not 1 <= self.level <= top:
            raise ValueError(f"level must be one of the paper's curriculum levels 1..{top}, got {self.level}")

    @property
    def terrain_label(self) -> str:
        return "flat plane" if self.terrain is None else f"{self.terrain} level {self.level}"

    @property
    def speed_m_s(self) -> float:
        return float(np.hypot(self.vx_m_s, self.vy_m_s))


@dataclass(frozen=True)
class CaseBatch:
    """Several runs in one env, ``envs_per_case`` agents each: either all on the flat plane (any commands and
    gait modes; env ``i`` runs case ``i // envs_per_case``), or on terrain lanes, where the cases are every
    (type, level) of a product of types x levels at one command and gait mode (the env deals its agents over
    the lanes, :attr:`terrains.curriculum.CurriculumConfig.fixed_levels`, and :meth:`env_case` reads back
    which agent runs which case). Every case has the same tau_dec scale. Worlds do not interact, so an
    agent's run is the run it would have in an env of its case alone, up to the initial-state and obstacle
    draws."""

    cases: tuple[EvalCase, ...]
    envs_per_case: int

    def __post_init__(self) -> None:
        if not self.cases or self.envs_per_case < 1:
            raise ValueError(f"a batch needs cases and envs_per_case >= 1, got {len(self.cases)}, {self.envs_per_case}")
        if len(set(self.cases)) != len(self.cases):
            raise ValueError("a batch's cases must be distinct")
        if len({c.tau_dec_scale for c in self.cases}) != 1:
            raise ValueError("a batch's cases share one tau_dec scale (the env's decoders)")
        on_terrain = {c.terrain is not None for c in self.cases}
        if on_terrain == {True, False}:
            raise ValueError("a batch is either on the flat plane or on terrain lanes, not both")
        if self.on_terrain:
            if len({(c.vx_m_s, c.vy_m_s, c.heading_rad, c.gait) for c in self.cases}) != 1:
                raise ValueError("a terrain batch's cases share one command and gait mode")
            pairs = {(c.terrain, c.level) for c in self.cases}
            if len(pairs) != len(self.types) * len(self.levels):
                raise ValueError(f"a terrain batch covers every (type, level) of {self.types} x {self.levels}")

    @property
    def on_terrain(self) -> bool:
        return self.cases[0].terrain is not None

    @property
    def types(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(c.terrain for c in self.cases))

    @property
    def levels(self) -> tuple[int, ...]:
        return tuple(dict.fromkeys(c.level for c in self.cases))

    @property
    def num_envs(self) -> int:
        return len(self.cases) * self.envs_per_case

    @property
    def first(self) -> EvalCase:
        return self.cases[0]

    def env_case(self, env) -> np.ndarray:
        """(num_envs,) index into :attr:`cases` of the run each agent of ``env`` (built for this batch) is in."""
        if not self.on_terrain:
            return np.arange(self.num_envs) // self.envs_per_case
        cur = env.curriculum
        index = {(c.terrain, c.level): k for k, c in enumerate(self.cases)}
        offset = env.cfg.terrain.num_flat_levels - 1  # paper level L is level index num_flat_levels + L - 1
        types, levels = cur.env_type.cpu().numpy(), cur.env_level.cpu().numpy()
        return np.array([index[(cur.type_names[t], int(lv) - offset)] for t, lv in zip(types, levels)])

    @staticmethod
    def groups(cases, envs_per_case: int) -> list[CaseBatch]:
        """``cases`` (distinct :class:`EvalCase`) as few batches as can hold them, in the order of their first
        case: the flat-plane cases of one tau_dec scale together; terrain cases of one command, gait and
        scale together where they form a full product of types x levels, else one batch each."""
        keyed: dict = {}
        for c in cases:
            command = () if c.terrain is None else (c.vx_m_s, c.vy_m_s, c.heading_rad, c.gait)
            keyed.setdefault((c.terrain is None, c.tau_dec_scale, *command), []).append(c)
        out = []
        for (plane, *_), group in keyed.items():
            full = len(group) == len({c.terrain for c in group}) * len({c.level for c in group})
            out += [CaseBatch(tuple(group), envs_per_case)] if plane or full else \
                [CaseBatch((c,), envs_per_case) for c in group]
        return out


def as_batch(case: EvalCase | CaseBatch, num_envs: int) -> CaseBatch:
    """A single run as a batch of one (``num_envs`` agents)."""
    return case if isinstance(case, CaseBatch) else CaseBatch((case,), num_envs)


class ScaledDecoders(nn.Module):
    """``scale * decoders(latent, gait)``: the frozen decoder torque scaled before the PD law
    (the Fig. S9 ablation; 0 = PD with the auxiliary action alone)."""

    def __init__(self, decoders: nn.Module, scale: float) -> None:
        super().__init__()
        self.decoders = decoders
        self.scale = float(scale)

    def forward(self, latent: torch.Tensor, gait: torch.Tensor) -> torch.Tensor:
        return self.scale * self.decoders(latent, gait)


class GaitOverride:
    """Replaces the gait-logit column of the policy's actions by the case's gait mode. ``random``
    draws (from ``generator``, on the env's device) at the env's switch instants only
    (``env.gait_switch_due()`` before the step), so between them the observed gait output stays the
    held choice."""

    def __init__(self, mode, num_envs: int, device, generator: torch.Generator | None = None) -> None:
        """``mode``: one of :data:`GAIT_MODES` for every agent, or a sequence of them, one per agent (a
        :class:`CaseBatch`; then :attr:`mode` is that mode where all agree, else ``"mixed"``)."""
        modes = [mode] * num_envs if isinstance(mode, str) else list(mode)
        bad = sorted(set(modes) - set(GAIT_MODES))
        if bad or len(modes) != num_envs:
            raise ValueError(f"gait modes must be {num_envs} of {GAIT_MODES}, got {bad or len(modes)}")
        self.mode = modes[0] if len(set(modes)) == 1 else "mixed"
        self.generator = generator
        def where(name: str) -> torch.Tensor:
            return torch.as_tensor([m == name for m in modes], dtype=torch.bool, device=device)

        self.auto, self.random = where("auto"), where("random")
        self.any_random = "random" in modes
        self.logit = torch.where(where("bound"), FORCED_LOGIT, -FORCED_LOGIT).to(torch.float32)

    def __call__(self, actions: torch.Tensor, env) -> torch.Tensor:
        if self.mode == "auto":
            return actions
        if self.any_random:
            switch = env.gait_switch_due() & self.random
            coin = torch.rand(self.logit.shape, generator=self.generator, device=self.logit.device) < 0.5
            drawn = torch.where(coin, FORCED_LOGIT, -FORCED_LOGIT).to(self.logit.dtype)
            self.logit.copy_(torch.where(switch, drawn, self.logit))
        out = actions.clone()
        col = ACTION["gait_logit"]
        out[:, col] = torch.where(self.auto.view(-1, 1), actions[:, col], self.logit.view(-1, 1).to(actions.dtype))
        return out


def fixed_commands(base, case: EvalCase):
    """A ``CommandConfig`` whose sampler can only return the command of ``case`` (standing exactly when
    the case commands zero speed)."""
    v, vy, h = float(case.vx_m_s), float(case.vy_m_s), float(case.heading_rad)
    return replace(base, vx_range_m_s=(v, v), vy_range_m_s=(vy, vy), heading_range_rad=(h, h),
                   fast_heading_range_rad=(h, h), high_stairs_vx_range_m_s=(v, v),
                   standing_probability=1.0 if case.speed_m_s == 0.0 else 0.0, vx_curriculum=False)


def hold_commands(env, case) -> None:
    """Write the run's command into the env's sampler (after every step, i.e. after its resets): an
    :class:`EvalCase`, or :func:`batch_commands`' per-agent tensors. The yaw-rate column ``vel[:, 2]`` is
    the env's heading tracking and is left to it."""
    c = env.commands
    if isinstance(case, EvalCase):
        vx, vy, heading, standing = case.vx_m_s, case.vy_m_s, case.heading_rad, case.speed_m_s == 0.0
    else:
        vx, vy, heading, standing = case["vx"], case["vy"], case["heading"], case["standing"]
    c.vel[:, 0] = vx
    c.vel[:, 1] = vy
    c.heading[:] = heading
    c.standing[:] = standing  # a zero command is the env's standing mode (no yaw rate)


def case_direction(case: EvalCase) -> np.ndarray:
    """The unit vector in the world plane along which a run's distance counts: the command's direction, or
    the commanded heading for a zero command (standing has no direction)."""
    if case.speed_m_s > 0:
        return command_direction_w(case.vx_m_s, case.vy_m_s, case.heading_rad)
    return np.array([np.cos(case.heading_rad), np.sin(case.heading_rad)])


def batch_commands(batch: CaseBatch, env_case: np.ndarray, device) -> dict[str, torch.Tensor]:
    """Per-agent tensors of a batch's commands (``vx``, ``vy``, ``heading``, ``standing``) and the direction
    its distance counts along (``direction``, [N, 2]), from ``env_case`` (:meth:`CaseBatch.env_case`)."""
    cases = [batch.cases[k] for k in env_case]

    def per_agent(values, dtype=torch.float32) -> torch.Tensor:
        return torch.as_tensor(np.asarray(values), dtype=dtype, device=device)

    return {"vx": per_agent([c.vx_m_s for c in cases]), "vy": per_agent([c.vy_m_s for c in cases]),
            "heading": per_agent([c.heading_rad for c in cases]),
            "standing": per_agent([c.speed_m_s == 0.0 for c in cases], torch.bool),
            "direction": per_agent(np.stack([case_direction(c) for c in cases]))}


def eval_terrain(case: EvalCase | CaseBatch, num_envs: int, duration_s: float, seed: int = 0):
    """(TerrainConfig, CurriculumConfig) of a terrain run: lanes of the case's type, only its level (a
    terrain :class:`CaseBatch`: its types and levels), up to :data:`EVAL_LANES` replicas (per case), long
    enough for the commanded run plus 20 %; every env stays on its lane."""
    import math

    from terrains.config import TerrainConfig
    from terrains.curriculum import CurriculumConfig

    batch = as_batch(case, num_envs)
    tc = TerrainConfig()
    indices = tuple(tc.num_flat_levels + lv - 1 for lv in batch.levels)
    run_m = 1.2 * batch.first.speed_m_s * duration_s + 0.5 * tc.spawn_length_m
    sections = max(tc.num_sections, math.ceil(run_m / tc.section_length_m))
    tc = tc.replace(types=batch.types, levels=tuple(sorted(indices)),
                    replicas=max(1, min(batch.envs_per_case, EVAL_LANES)), num_sections=sections, seed=seed)
    return tc, CurriculumConfig(fixed_levels=indices)


def make_eval_env(case: EvalCase | CaseBatch, decoders: nn.Module, *, num_envs: int, duration_s: float, device: str,
                  seed: int = 0, depth_camera=None, depth_frames: int | None = None,
                  motor_speed_envelope: bool | None = None, trained=None, env_changes: dict | None = None):
    """The run's env. ``trained``: the ``EnvConfig`` the policy was trained in (the checkpoint's record,
    :func:`apt_warp.tasks.env_record.checkpoint_env_config`; None: today's defaults), which gives the
    dynamics and what the policy observes: sim (PD gains, motor envelope, physics rate, contacts),
    terminations, gait switch period, command shaping (heading gain, yaw-rate limit), rewards and the
    randomisation of the initial state. The evaluation sets the rest: the case's fixed command, the flat
    plane or :func:`eval_terrain`'s lanes, episodes that outlast the run, ``evaluation=True`` (today's
    ``eval_friction``, the paper's 0.85, no added mass), no reference-frame resets, no CUDA graphs, the
    env count, device and seed. ``depth_camera`` (a ``DepthCameraConfig``) adds the student's "depth"
    group of ``depth_frames`` images; ``motor_speed_envelope`` (not None) replaces
    ``SimConfig.motor_speed_envelope``. ``env_changes`` ({dotted EnvConfig field: value}, ``--set env.*``)
    come last and replace any of these (apt_warp/config_set.py). A :class:`CaseBatch` builds its
    ``num_envs`` (its own count) for all its runs and holds its first case's command until :func:`rollout`
    writes each agent's."""
    from apt_warp.env import AptEnv, EnvConfig
    from apt_warp.env.config import RandomizationConfig

    batch = as_batch(case, num_envs)
    case, num_envs = batch.first, batch.num_envs

    base = trained if trained is not None else EnvConfig()
    sim = base.sim if motor_speed_envelope is None else replace(base.sim, motor_speed_envelope=motor_speed_envelope)
    randomization = replace(base.randomization, eval_friction=RandomizationConfig().eval_friction,
                            reference_init_share=0.0)
    extra = {"terrain": None, "curriculum": None, "depth_camera": depth_camera}
    if depth_camera is not None:
        extra["depth_frames"] = depth_frames
    if batch.on_terrain:
        extra["terrain"], extra["curriculum"] = eval_terrain(batch, num_envs, duration_s, seed)
    cfg = replace(base, num_envs=num_envs, device=device, seed=seed, evaluation=True, cuda_graphs=False,
                  episode_length_s=duration_s + EPISODE_MARGIN_S, commands=fixed_commands(base.commands, case),
                  sim=sim, randomization=randomization, **extra)
    if env_changes:
        from apt_warp.config_set import set_fields

        cfg = set_fields(cfg, env_changes, "env.")
    env = AptEnv(cfg, decoders=ScaledDecoders(decoders, case.tau_dec_scale))
    hold_commands(env, case)
    return env


def load_policy(path, env, device: str, student: nn.Module | None = None):
    """The deterministic actor (action mean) of a teacher checkpoint, through rsl-rl's
    ``get_inference_policy`` (:func:`apt_warp.rl.runner.runner_from_checkpoint`); with a
    ``student`` (:class:`~apt_warp.rl.student.StudentEncoder`) the actor acts on the student's latent
    (:class:`~apt_warp.rl.distill.StudentPolicy`)."""
    from apt_warp.rl.runner import runner_from_checkpoint

    runner, info = runner_from_checkpoint(path, env, device)
    if student is None:
        return runner.get_inference_policy(device), info
    from apt_warp.rl.distill import StudentPolicy

    return StudentPolicy(runner.alg.actor, student.to(env.device)), info


def rollout(env, policy, case: EvalCase | CaseBatch, num_steps: int, seed: int = 0) -> dict[str, np.ndarray]:
    """``num_steps`` policy steps of one run (or of a :class:`CaseBatch`'s runs: each agent under its case's
    command and gait mode, ``env_case`` in the result); per agent [N]: ``survived``, ``time_survived_s``, ``distance_m``
    (along the command; along the heading for a zero command), ``displacement_m`` (the horizontal
    distance from the spawn point in any direction), ``energy_J``, ``bound_steps`` (the steps with the bound decoder selected),
    ``bound_prob_steps`` (the sum of the policy's own bound probability sigmoid(gait logit), before any
    gait override: how close a trot-only policy is to choosing the bound), ``bound_prob_read`` / ``gait_reads``
    (the same sum over the steps whose gait output the env reads, the 2 Hz switch instants with the episode's
    first, and their count: between them the output has no effect and may sit anywhere),
    ``alive_steps``, ``gait_switches`` / ``gait_changes`` (the 2 Hz switch instants after the first that the
    agent lived through, and those at which its gait changed: a policy that picks the gait by the state
    changes it rarely on a steady run, one that plays a schedule often), ``tau_dec_abs_Nm`` (mean |tau_dec|
    per joint over the alive steps, a check of the scaling), ``end_reason`` (the bit mask of the termination rules that ended the agent,
    ``AptEnv.termination_reason``; 0 while it lives), ``end_joint`` (the joint furthest beyond its range
    where that ended it, ``AptEnv.termination_joint``; -1 otherwise), ``end_part`` (the body part deepest below the clearance limit
where the leg-collision rule ended it, ``AptEnv.termination_part``; -1 otherwise).

    Step ``t`` counts for an agent while it has not terminated at ``t`` or before; the env resets a
    terminated agent inside ``step()``, so the terminating step itself is not counted (its state is
    already the reset one) and the agent is frozen from then on. Energy is sampled at the policy
    rate: the torque of the last physics substep times the joint velocity after the step, times
    the policy dt. ``seed`` seeds the coin of the ``random`` gait mode."""
    sim, dev, n, dt = env.sim, env.device, env.num_envs, env.cfg.policy_dt_s
    batch = as_batch(case, n)
    if batch.num_envs != n:
        raise ValueError(f"the batch has {batch.num_envs} agents, the env {n}")
    env_case = batch.env_case(env)
    held = batch_commands(batch, env_case, dev)
    direction = held["direction"]
    if len(batch.cases) > 1:
        hold_commands(env, held)
        env.commands_written()  # the first observation was packed with the first case's command
    alive = torch.ones(n, dtype=torch.bool, device=dev)
    steps = torch.zeros(n, device=dev)
    energy = torch.zeros(n, dtype=torch.float64, device=dev)
    bound = torch.zeros(n, device=dev)
    bound_prob = torch.zeros(n, device=dev)
    tau_dec_abs = torch.zeros(n, device=dev)
    switches = torch.zeros(n, device=dev)
    changes = torch.zeros(n, device=dev)
    reads = torch.zeros(n, device=dev)
    bound_prob_read = torch.zeros(n, device=dev)
    end_reason = torch.zeros(n, dtype=torch.int32, device=dev)
    end_joint = torch.full((n,), -1, dtype=torch.int32, device=dev)
    end_part = torch.full((n,), -1, dtype=torch.int32, device=dev)
    start_xy = sim.base_pos_w[:, :2].clone()
    last_xy = start_xy.clone()
    override = GaitOverride([batch.cases[k].gait for k in env_case], n, dev, torch.Generator(device=dev).manual_seed(seed))
    obs = env.get_observations()
    if hasattr(policy, "reset"):  # a policy reused from an earlier run starts afresh
        policy.reset(torch.ones(n, dtype=torch.bool, device=dev))
    for _ in range(num_steps):
        # the instants after the episode's first (where psi leaves its reset value) that the step about to run reads
        read = env.gait_switch_due()
        switch = read & (env.episode_length_buf > 0)
        psi_before = env.b.psi.clone()
        with torch.no_grad():
            actions = policy(obs)
        obs, _, done, _ = env.step(override(actions, env))
        if hasattr(policy, "reset"):  # rsl-rl's hook: a no-op for the teacher's MLP, clears the student's GRU
            policy.reset(done)
        hold_commands(env, held)
        end_reason = torch.where(alive & done, env.termination_reason, end_reason)
        end_joint = torch.where(alive & done, env.termination_joint, end_joint)
        end_part = torch.where(alive & done, env.termination_part, end_part)
        alive &= ~done
        ok = alive.float()
        switches += switch * ok
        changes += (switch & (env.b.psi != psi_before)) * ok
        energy += (positive_power_W(sim.torque, sim.qd) * ok * dt).double()
        bound += env.b.psi * ok
        p_bound = torch.sigmoid(actions[:, ACTION["gait_logit"]].reshape(n))
        bound_prob += p_bound * ok
        reads += read * ok
        bound_prob_read += p_bound * read * ok
        tau_dec_abs += sim.tau_dec.abs().mean(dim=1) * ok
        last_xy = torch.where(alive.view(-1, 1), sim.base_pos_w[:, :2], last_xy)
        steps += ok
    distance = ((last_xy - start_xy) * direction).sum(dim=1)
    out = {"survived": alive, "distance_m": distance, "displacement_m": (last_xy - start_xy).norm(dim=1),
           "energy_J": energy, "bound_steps": bound,
           "bound_prob_steps": bound_prob, "alive_steps": steps, "gait_switches": switches, "gait_changes": changes,
           "bound_prob_read": bound_prob_read, "gait_reads": reads,
           "tau_dec_abs_Nm": tau_dec_abs / steps.clamp(min=1)}
    out = {k: v.detach().cpu().numpy().astype(np.float64) for k, v in out.items()}
    out["end_reason"] = end_reason.cpu().numpy().astype(np.int64)
    out["end_joint"] = end_joint.cpu().numpy().astype(np.int64)
    out["end_part"] = end_part.cpu().numpy().astype(np.int64)
    out["time_survived_s"] = out["alive_steps"] * dt
    out["env_case"] = env_case.astype(np.int64)
    return out
