"""The APT locomotion environment: N Newton worlds behind rsl-rl 5.5's ``VecEnv``.

One policy step (:meth:`AptEnv.step`), all on the device, no host synchronisation:

1. split the 29-d action (latent 16, aux 12, gait logit 1); at the 2 Hz switch instants the gait
   output ``sigmoid(logit)`` selects the decoder (trot < 0.5 <= bound), held for 0.5 s;
2. the frozen decoder maps the latent to ``tau_dec``; ``QuadrupedSim.step`` applies the PD law
   at every 400 Hz substep (kernels/pd_torque.py);
3. height samples, LiDAR and terrain heights (Warp kernels), contact timers and averages (torch);
4. the fused S3 reward kernel (kernels/rewards.py), terminations, time-outs, the NaN guard;
5. masked resets (curriculum, commands, pose), then the post-reset observation groups.

The torch parts run as four segments (pre-physics, post-physics, reset, observations) through
``self.graphs``; with ``cfg.cuda_graphs`` on a GPU each is replayed as a CUDA graph
(apt_warp/graphs.py), so they touch persistent tensors only and draw no random numbers.

This module holds the step (actions, physics, sensors, terminations, rewards, observations); the
world build and randomisation (``world.py``), the resets (``resets.py``), the log scalars
(``env_log.py``) and the checkpointed state (``state.py``) are mixins of :class:`AptEnv`.
"""

from __future__ import annotations

import torch
import warp as wp
from tensordict import TensorDict

from apt_warp.env.buffers import EnvBuffers
from apt_warp.env.commands import CommandSampler
from apt_warp.env.config import EnvConfig, check_reference_init_share
from apt_warp.env.env_log import LogMixin
from apt_warp.env.observations import pack_observations, preprocess_depth, push_depth_, sanitize_
from apt_warp.env.resets import RESET_DRAWS, RESET_DRAWS_WITH_REFERENCE, ResetMixin
from apt_warp.env.rewards import compose_reward
from apt_warp.env.state import StateMixin
from apt_warp.env.world import WorldMixin
from apt_warp.graphs import StepGraphs
from apt_warp.layouts import ACTION, ACTION_CLIP, CRITIC, DEPTH_OBS_HW, ESTIMATOR_TARGET, EXTERO, POLICY
from apt_warp.warp_init import init_warp
from kernels.body_clearance import PART_KIND_OF_COLUMN, BodyClearance
from kernels.depth_camera import DepthCamera
from kernels.height_samples import HeightSampler, all_worlds
from kernels.lidar import Lidar2D
from kernels.rewards import REWARD_TERMS, SCHEDULED_TERMS, TERM_INDEX, reward_terms_kernel
from kernels.robot_state import roll_pitch_yaw_kernel
from kernels.sensor_layout import advance_scan_clocks, scan_phases
from kernels.terminations import (CLEARANCE_END_KEYS, EPISODE_END_KEYS, TERMINATION_REASONS, termination_kernel,
                                  termination_limits)
from kernels.terrain_heights import terrain_heights_kernel
from robots import load_robot_spec

try:  # rsl-rl is a dependency; the env is usable without it for tests of its own
    from rsl_rl.env import VecEnv
except ImportError:  # pragma: no cover
    VecEnv = object

CONTACT_THRESHOLD_N = 1.0


class AptEnv(WorldMixin, ResetMixin, LogMixin, StateMixin, VecEnv):
    def __init__(self, cfg: EnvConfig, decoders: torch.nn.Module | None = None, reference=None):
        """``decoders``: the frozen torque decoders, ``(latent [N, 16], gait [N]) -> tau_dec [N, 12]`` [N m]
        (:class:`~apt_warp.tvae.frozen.FrozenDecoders`); required, random ones only on request
        (``FrozenDecoders.random_init``). ``reference``: :class:`~apt_warp.env.reference.ReferenceFrames`
        for the resets of ``cfg.randomization.reference_init_share``."""
        if decoders is None:  # random decoders train a policy that is worth nothing: never by default
            raise ValueError("AptEnv needs the frozen decoders: pass decoders=FrozenDecoders.from_artifact(path) "
                             "(the artefact of `python train.py --task tvae`, e.g. pretrained/tvae/apt_module.pt), or "
                             "decoders=FrozenDecoders.random_init(seed=...) to test the env alone "
                             "(apt_warp.tvae.frozen)")
        init_warp()
        self.cfg = cfg
        share = check_reference_init_share(cfg.randomization.reference_init_share)
        if share > 0 and reference is None:
            raise ValueError("randomization.reference_init_share > 0 needs reference frames (AptEnv(reference=...))")
        self.spec = load_robot_spec()
        self.num_envs = n = cfg.num_envs
        self.num_actions = ACTION.dim
        self.max_episode_length = cfg.max_episode_length
        self.device = torch.device(wp.device_to_torch(wp.get_device(cfg.device)))
        self.gen = torch.Generator(device=self.device)
        self.gen.manual_seed(cfg.seed)
        self.training_iteration = 0
        self.curriculum_max_level: int | None = None

        self._build_world()
        self.b = EnvBuffers(n, self.device, self.spec)
        self.b.friction.copy_(self._friction)
        self.b.added_mass.copy_(self._added_mass)
        self.commands = CommandSampler(cfg.commands, n, self.device, self.gen)
        self.decoders = decoders.to(self.device)
        self.height_sampler = HeightSampler(device=self.sim.device)
        self.lidar = Lidar2D(n, device=self.sim.device)
        self.body_clearance = BodyClearance(self.spec, self.sim.part_bodies, device=self.sim.device)
        self._weights = torch.tensor([cfg.rewards.weights.get(k, w) for k, w in REWARD_TERMS], device=self.device)
        self._curriculum_penalty = (self._weights < 0) & torch.tensor(
            [k not in SCHEDULED_TERMS for k, _ in REWARD_TERMS], device=self.device)
        # the lin-vel tracking term's weight: episode sums / weight = the kernel integrated over time [s]
        self._lin_weight = max(float(self._weights[TERM_INDEX["lin_vel_tracking"]]), 1e-12)
        self._policy_steps = 0
        self._vx_curriculum_every = max(1, round(cfg.commands.vx_curriculum_interval_s / cfg.policy_dt_s))
        rs = cfg.commands.resample_s
        self._resample_steps = None if rs is None else max(1, round(rs / cfg.policy_dt_s))
        outside = ("termination", *cfg.rewards.additive_terms)  # added after the composition
        self._composed = torch.tensor([float(k not in outside) for k, _ in REWARD_TERMS], device=self.device)
        self._term_scale = torch.zeros_like(self._weights)
        self._update_term_scale()
        self._episode_length = torch.zeros(n, dtype=torch.long, device=self.device)
        self._actions = torch.zeros(n, self.num_actions, device=self.device)
        self.graphs = StepGraphs(cfg.cuda_graphs, self.device)
        self.obs = {
            "policy": torch.zeros(n, POLICY.dim, device=self.device),
            "extero": torch.zeros(n, EXTERO.dim, device=self.device),
            "critic": torch.zeros(n, CRITIC.dim, device=self.device),
            "estimator_target": torch.zeros(n, ESTIMATOR_TARGET.dim, device=self.device),
        }
        dc = cfg.depth_camera
        self.depth_camera = None if dc is None else DepthCamera(dc, device=self.sim.device)
        self._depth_m = None if dc is None else torch.zeros(n, dc.height, dc.width, device=self.device)
        if dc is not None:
            self.obs["depth"] = torch.zeros(n, cfg.depth_frames, *DEPTH_OBS_HW, device=self.device)
        self._terminated_now = torch.zeros(n, dtype=torch.bool, device=self.device)
        self._nonfinite_now = torch.zeros(n, dtype=torch.bool, device=self.device)
        self._term_reason = torch.zeros(n, dtype=torch.int32, device=self.device)
        self._term_joint = torch.full((n,), -1, dtype=torch.int32, device=self.device)
        self._term_part = torch.full((n,), -1, dtype=torch.int32, device=self.device)
        self._reason_bits = torch.arange(len(TERMINATION_REASONS), dtype=torch.int32, device=self.device)
        self._part_kind = torch.tensor(PART_KIND_OF_COLUMN, dtype=torch.int32, device=self.device)
        self._kind_ids = torch.arange(len(CLEARANCE_END_KEYS), dtype=torch.int32, device=self.device)
        # why episodes end, then the leg-collision endings by part kind; kept while no episode ends
        self._end_shares = torch.zeros(len(EPISODE_END_KEYS) + len(CLEARANCE_END_KEYS), device=self.device)
        self._rewards_out = torch.zeros(n, device=self.device)
        self._done_out = torch.zeros(n, dtype=torch.bool, device=self.device)
        self._time_out = torch.zeros(n, dtype=torch.bool, device=self.device)
        self._log_keys: list[str] = []  # names of the _log_vec entries, set with them by _log_values
        self._log_vec = torch.zeros(0, device=self.device)  # sized at the first (plain) call, before any capture
        # LiDAR scan clocks (LidarConfig.scan_rate_hz): a world scans when its clock wraps
        self._scans_per_step = self.lidar.cfg.scans_per_step(cfg.policy_dt_s)
        self._scan_clock = torch.as_tensor(scan_phases(n), device=self.device)
        self._scan_due = torch.ones(n, dtype=torch.bool, device=self.device)
        self._reference = None if share == 0 else reference.to(self.device)
        draws = RESET_DRAWS if self._reference is None else RESET_DRAWS_WITH_REFERENCE
        self._reset_u = torch.zeros(n, draws, device=self.device)
        self._reset_mask = torch.zeros(n, dtype=torch.bool, device=self.device)
        levels = self.curriculum.num_levels if self.curriculum is not None else 1
        self._level_cap = torch.tensor(levels - 1, dtype=torch.long, device=self.device)  # set_curriculum_max_level
        self._all_worlds = all_worlds(n, self.sim.device)  # made here: the step graph's launches must not allocate
        self._wp_views()
        self.sim.add_post_step(lambda: self._launch_sensors(scan=self._wp["scan_due"]))
        self.sim.capture()
        self._reset(torch.ones(n, dtype=torch.bool, device=self.device), first=True)
        self._compute_observations()

    # ------------------------------------------------------------------ construction

    def get_observations(self) -> TensorDict:
        return TensorDict(dict(self.obs), batch_size=[self.num_envs], device=self.device)

    def set_training_iteration(self, iteration: int) -> None:
        """The gait-diversity and gait-change coefficients decay with the training iteration (S3), and the
        penalty curriculum grows with it."""
        self.training_iteration = int(iteration)
        self._update_term_scale()

    def _update_term_scale(self) -> None:
        """Per-term factor of this iteration (weight, schedules, policy dt) into a persistent tensor:
        the step reads it on the device, so graphed steps follow the schedules too."""
        c_gd, c_gc = self.gait_coefficients()
        scale = torch.where(self._curriculum_penalty, self._weights * self.penalty_scale(), self._weights)
        scale[TERM_INDEX["gait_diversity"]] *= c_gd
        scale[TERM_INDEX["gait_change"]] *= c_gc
        self._term_scale.copy_(scale * self.cfg.policy_dt_s)

    def gait_switch_due(self) -> torch.Tensor:
        """[N] bool: the worlds whose next step is a 2 Hz switch instant, at which the env reads the gait
        output (the first step of an episode and every ``gait_switch_period_steps`` after it)."""
        return self.episode_length_buf % self.cfg.gait_switch_period_steps == 0

    def gait_coefficients(self) -> tuple[float, float]:
        x = min(self.training_iteration / self.cfg.rewards.gait_schedule_iterations, 1.0)
        return 1.0 - x, (1.0 - x) + x / 3.0

    def penalty_scale(self) -> float:
        """Penalty-curriculum factor at the current training iteration (RewardConfig)."""
        return self.cfg.rewards.penalty_scale(self.training_iteration)

    def step(self, actions: torch.Tensor):
        self._actions.copy_(actions)  # the graphed segments read persistent tensors only
        self.graphs.run("pre_physics", self._pre_physics)
        self.sim.step()  # physics, contact sensing, base state and the sensor kernels: one graph
        self.graphs.run("post_physics", self._post_physics)
        done = self._done_out
        extras = {"time_outs": self._time_out.clone(), "log": self._log()}
        self._policy_steps += 1
        if self.cfg.commands.vx_curriculum and self._policy_steps % self._vx_curriculum_every == 0:
            self.commands.update_vx_curriculum()
        self._reset(done)
        self.graphs.run("observations", self._compute_observations)
        # copies: the step's buffers are rewritten by the next step (callers may keep these)
        return self.get_observations(), self._rewards_out.clone(), done.clone(), extras

    def _pre_physics(self) -> None:
        """Actions to the decoder torques and the gait schedule; the LiDAR worlds due this step."""
        b = self.b
        actions = torch.nan_to_num(self._actions, nan=0.0).clamp(-ACTION_CLIP, ACTION_CLIP)
        latent, aux, logit = actions[:, ACTION["latent"]], actions[:, ACTION["aux"]], actions[:, ACTION["gait_logit"]]
        b.gait_out.copy_(torch.sigmoid(logit).view(-1))
        b.is_switch.copy_(self.gait_switch_due())
        b.apply_gait_switch(self.cfg.rewards.gait_diversity_mean == "episode")
        b.push_actions(latent, aux)
        with torch.no_grad():
            self.sim.tau_dec.copy_(self.decoders(latent, b.psi.long()))
        self.sim.a_aux.copy_(aux)
        if self._scans_per_step is not None:  # which worlds' LiDAR scans at the end of this step
            self._scan_due.copy_(advance_scan_clocks(self._scan_clock, self._scans_per_step))

    def _post_physics(self) -> None:
        """Readout, histories, terminations, rewards; the step's results go to persistent buffers
        (``_rewards_out``, ``_done_out``, ``_time_out``, ``_nonfinite_now``) so that graphed and plain
        calls leave them in the same place."""
        b, cfg = self.b, self.cfg
        self._read_sensors(launch=False)
        self._advance_histories()
        self.episode_length_buf += 1
        terminated, nonfinite = self._terminations()
        time_out = self.episode_length_buf >= self.max_episode_length
        b.terminated_f.copy_((terminated & ~nonfinite).float())
        rewards = self._rewards(nonfinite)
        done = terminated | time_out | nonfinite
        if cfg.commands.vx_curriculum:
            self.commands.record_episodes(done, b.episode_sums[:, TERM_INDEX["lin_vel_tracking"]] / self._lin_weight,
                                          self.episode_length_buf.float() * cfg.policy_dt_s)
        self._rewards_out.copy_(rewards)
        self._done_out.copy_(done)
        self._time_out.copy_(time_out & ~terminated & ~nonfinite)
        self._log_values(done)

    # ------------------------------------------------------------------ per-step physics readout

    def _launch_sensors(self, scan: wp.array | None = None, moved: wp.array | None = None) -> None:
        """Height samples, LiDAR, terrain heights, body clearance, depth images (with ``cfg.depth_camera``):
        Warp launches, recorded in the sim's step graph. ``scan`` [W] wp.bool limits the LiDAR to the
        worlds due to scan; ``moved`` limits the height samples, body clearance and depth images to the
        worlds whose pose changed since the last launch (a reset's)."""
        sim = self.sim
        moved = self._all_worlds if moved is None else moved
        self.height_sampler.launch(self.grid, sim.base_pos_wp, sim.base_quat_wp, self._wp["height"], moved)
        self.lidar.launch(self.grid, sim.base_pos_wp, sim.base_quat_wp, self._wp["lidar"], scan)
        self._launch_terrain_heights()
        wp.launch(roll_pitch_yaw_kernel, dim=self.num_envs, inputs=[sim.base_quat_wp],
                  outputs=[self._wp["roll"], self._wp["pitch"], self._wp["yaw"]], device=sim.device)
        self.body_clearance.launch(self.grid, sim.state_0.body_q, sim.bodies_per_world, self._wp["body_clearance"], moved)
        if self.depth_camera is not None:
            self.depth_camera.launch(self.grid, sim.base_pos_wp, sim.base_quat_wp, self._wp["depth_m"], moved)

    def _launch_terrain_heights(self) -> None:
        """Base and foot heights above the terrain (``b.base_height``, ``b.foot_height``)."""
        sim = self.sim
        wp.launch(terrain_heights_kernel, dim=self.num_envs,
                  inputs=[self.grid, sim.base_pos_wp, sim._foot_pos_w, self.spec.foot_radius_m],
                  outputs=[self._wp["base_height"], self._wp["foot_height"]], device=sim.device)

    def _read_sensors(self, launch: bool = True, moved: wp.array | None = None) -> None:
        """Idempotent readout of the current state (also run right after a reset, with ``moved`` the
        reset worlds: the others' sensors are this step's already)."""
        sim, b = self.sim, self.b
        if launch:
            self._launch_sensors(scan=moved, moved=moved)
        b.lin_vel_b.copy_(sim.base_lin_vel_b)
        b.ang_vel_b.copy_(sim.base_ang_vel_b)
        b.gravity_b.copy_(sim.projected_gravity_b)
        b.q_rel.copy_(sim.q - b.q_default)
        b.foot_force.copy_(sim.foot_force_w.norm(dim=-1))
        b.foot_force_z.copy_(sim.foot_force_w[..., 2])
        self._read_commands()

    def _read_commands(self) -> None:
        """The command inputs of the observations (the yaw rate from the heading, the command, standing)."""
        b = self.b
        self.commands.update_yaw_rate(b.yaw)  # b.roll, b.pitch, b.yaw: roll_pitch_yaw_kernel
        b.command.copy_(self.commands.vel)
        b.standing_f.copy_(self.commands.standing_mode().float())

    def _advance_histories(self) -> None:
        """Once per policy step: joint histories, foot timers, the averaged velocity."""
        sim, b, dt = self.sim, self.b, self.cfg.policy_dt_s
        b.push_joint_state(sim.q, sim.qd, sim.torque, dt)
        b.update_feet(sim.foot_pos_w, b.foot_force > CONTACT_THRESHOLD_N, dt)
        b.commanded_distance += self.commands.vel[:, :2].norm(dim=1) * dt
        alpha = min(dt / self.cfg.rewards.velocity_average_s, 1.0)
        now = torch.stack([b.lin_vel_b[:, 0], b.lin_vel_b[:, 1], b.ang_vel_b[:, 2]], dim=1)
        b.v_avg.lerp_(now, alpha)

    def _terminations(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(terminated, non-finite) [N] bool, from one kernel (kernels/terminations.py); valid until the next step.
        The limits are read from ``cfg.terminations`` at every call, so a change takes effect at once
        (with ``cfg.cuda_graphs``, at the next ``graphs.reset()``)."""
        w, sim = self._wp, self.sim
        feet, thighs = sim.foot_force_w.shape[1], sim.thigh_force_w.shape[1]  # CONTACT_SHAPES: feet, trunk, thighs
        wp.launch(termination_kernel, dim=self.num_envs,
                  inputs=[termination_limits(self.cfg.terminations), w["joint_q"], w["joint_qd"], w["contact_force"],
                          feet, feet + 1, thighs, w["body_clearance"], w["roll"], w["pitch"], w["base_height"],
                          w["q_lower"], w["q_upper"]],
                  outputs=[w["terminated_now"], w["nonfinite_now"], w["term_reason"], w["term_joint"], w["term_part"]],
                  device=sim.device)
        self.b.nonfinite_count += self._nonfinite_now.sum()
        return self._terminated_now, self._nonfinite_now

    @property
    def termination_reason(self) -> torch.Tensor:
        """[N] int32: the termination rules that fired at the latest step, bit k for
        ``kernels.terminations.TERMINATION_REASONS[k]`` (0: none; a time-out sets no bit). Valid until
        the next step; a world reset by that step keeps the bits of the state that ended it."""
        return self._term_reason

    @property
    def termination_joint(self) -> torch.Tensor:
        """[N] int32: at the latest step, the joint (``robots.JOINT_NAMES`` order) furthest beyond its range
        where the joint-limit rule fired, else -1."""
        return self._term_joint

    @property
    def termination_part(self) -> torch.Tensor:
        """[N] int32: at the latest step, the body part (``kernels.body_clearance.PART_NAMES`` order: trunk,
        thighs, shanks) deepest below ``body_clearance_m`` where the leg-collision rule fired, else -1."""
        return self._term_part

    @property
    def composed_terms(self) -> torch.Tensor:
        """[K] 1 for the S3 terms that the reward composition takes, 0 for those added after it."""
        return self._composed

    def _rewards(self, nonfinite: torch.Tensor) -> torch.Tensor:
        b, w = self.b, self._wp
        r = self.cfg.rewards
        torque_coef = r.motor_phase_resistance_ohm / r.motor_torque_constant_Nm_A**2
        wp.launch(
            reward_terms_kernel, dim=self.num_envs,
            inputs=[w["cmd"], w["v_avg"], w["lin_vel_b"], w["ang_vel_b"], w["latent_hist"], w["aux_hist"], w["torque"],
                    w["qdd"], w["q_rel"], w["terminated"], w["psi_hist"], w["gait_mean_count"], w["contact"], w["foot_height"],
                    w["foot_vel"], w["foot_force"], w["air"], w["stance"], w["first"], w["roll"], w["standing"],
                    float(torque_coef)],
            outputs=[w["terms"]], device=self.sim.device,
        )
        weighted = torch.nan_to_num(b.terms, nan=0.0) * self._term_scale
        weighted = torch.where(nonfinite.view(-1, 1), torch.zeros_like(weighted), weighted)
        b.episode_sums += weighted
        return compose_reward(weighted, self._composed, r.composition, r.exp_temperature_per_s, self.cfg.policy_dt_s)

    # ------------------------------------------------------------------ resets

    def commands_written(self) -> None:
        """The commands were written from outside since the last step (an evaluation that holds a command per
        agent, ``apt_warp.eval.rollout.hold_commands``): re-read them into the observations as the next step
        would. The depth stack is left as it is."""
        self._read_commands()
        self._compute_observations(push_depth=False)

    def _compute_observations(self, push_depth: bool = True) -> None:
        o = self.obs
        # the flag is for the step this observation is the input of: 1 where its gait logit is read
        self.b.is_switch.copy_(self.gait_switch_due())
        pack_observations(o, self.b)
        if self.depth_camera is not None and push_depth:  # this step's image; a reset world's whole stack is its first image
            push_depth_(o["depth"], preprocess_depth(self._depth_m, self.depth_camera.cfg.far_m), self._reset_mask)
        for v in o.values():
            sanitize_(v)

    # ------------------------------------------------------------------ curriculum stages and checkpoints

    def set_curriculum_max_level(self, level: int | None) -> None:
        """Cap the terrain level an env may hold (the staged schedule's flat stage); None lifts the cap."""
        self.curriculum_max_level = None if level is None else int(level)
        if self.curriculum is not None:
            top = self.curriculum.num_levels - 1
            self._level_cap.fill_(top if level is None else min(int(level), top))
            self.curriculum.env_level.clamp_(max=self._level_cap)
