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
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
import warp as wp
from tensordict import TensorDict

from apt_warp.env.buffers import EnvBuffers
from apt_warp.env.commands import RESAMPLE_DRAWS, CommandSampler
from apt_warp.env.config import EnvConfig, check_reference_init_share
from apt_warp.env.observations import pack_observations, preprocess_depth, push_depth_, sanitize_
from apt_warp.graphs import StepGraphs
from apt_warp.layouts import ACTION, ACTION_CLIP, CRITIC, DEPTH_OBS_HW, ESTIMATOR_TARGET, EXTERO, POLICY
from apt_warp.sim import QuadrupedSim
from apt_warp.warp_init import init_warp
from kernels.body_clearance import PART_KIND_OF_COLUMN, BodyClearance
from kernels.depth_camera import DepthCamera
from kernels.height_samples import HeightSampler, all_worlds, flat_grid, grid_from_terrain
from kernels.lidar import Lidar2D
from kernels.rewards import REWARD_TERMS, SCHEDULED_TERMS, TERM_INDEX, reward_terms_kernel
from kernels.robot_state import roll_pitch_yaw_kernel
from kernels.sensor_layout import advance_scan_clocks, scan_phases
from kernels.terminations import (CLEARANCE_END_KEYS, EPISODE_END_KEYS, TERMINATION_REASONS, termination_kernel,
                                  termination_limits)
from kernels.terrain_heights import terrain_heights_kernel
from robots import NUM_JOINTS, load_robot_spec
from terrains.config import TYPE_ID
from terrains.curriculum import LEVEL_BY_TYPE_PREFIX, LEVEL_SHARE_PREFIX

try:  # rsl-rl is a dependency; the env is usable without it for tests of its own
    from rsl_rl.env import VecEnv
except ImportError:  # pragma: no cover
    VecEnv = object

CONTACT_THRESHOLD_N = 1.0
EPISODE_REWARD_KEYS = tuple(f"Episode_Reward/{name}" for name, _ in REWARD_TERMS)
# uniform draws per env at every reset (AptEnv._reset), by use
U_WRAP, U_COMMANDS, U_YAW = 0, slice(1, 1 + RESAMPLE_DRAWS), 1 + RESAMPLE_DRAWS
U_JOINT_NOISE = slice(U_YAW + 1, U_YAW + 1 + NUM_JOINTS)
U_BASE_VEL = slice(U_JOINT_NOISE.stop, U_JOINT_NOISE.stop + 2)
RESET_DRAWS = U_BASE_VEL.stop
U_REF, U_REF_FRAME = RESET_DRAWS, RESET_DRAWS + 1  # drawn only with reference frames (the default stream stays)
RESET_DRAWS_WITH_REFERENCE = U_REF_FRAME + 1


class AptEnv(VecEnv):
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
    def _build_world(self) -> None:
        cfg, n = self.cfg, self.cfg.num_envs
        r = cfg.randomization
        rng = np.random.default_rng(cfg.seed)
        if cfg.evaluation or not r.randomize_friction:
            friction = np.full(n, r.eval_friction)
        else:
            friction = rng.uniform(*r.friction_range, n)
        added = rng.uniform(*r.added_mass_range_kg, n) if (r.randomize_mass and not cfg.evaluation) else np.zeros(n)
        self._friction = torch.as_tensor(friction, dtype=torch.float32)
        self._added_mass = torch.as_tensor(added, dtype=torch.float32)

        self.terrain = None
        self.curriculum = None
        terrain_fn = None
        if cfg.terrain is not None:
            from terrains.curriculum import LaneCurriculum
            from terrains.newton_terrain import add_terrain
            from terrains.terrain import generate_terrain

            self.terrain = generate_terrain(cfg.terrain, device=cfg.device)
            self.curriculum = LaneCurriculum(self.terrain, n, device=self.device, cfg=cfg.curriculum, seed=cfg.seed)
            terrain_fn = lambda builder: add_terrain(builder, self.terrain)  # noqa: E731
            from terrains.newton_terrain import contact_budget

            ncon, nj = contact_budget()
            cfg.sim = dataclasses.replace(cfg.sim, nconmax=max(cfg.sim.nconmax, ncon), njmax=max(cfg.sim.njmax, nj))
        self.grid = grid_from_terrain(self.terrain) if self.terrain is not None else flat_grid(cfg.device)
        self.sim = QuadrupedSim(cfg.sim, terrain_fn=terrain_fn, spec=self.spec, model_fn=self._randomize_model,
                                ground_grid=self.grid)

    def _randomize_model(self, model) -> None:
        """Per-world foot friction and trunk mass, written before the solver copies the model."""
        n = self.cfg.num_envs
        labels = [lbl.rsplit("/", 1)[-1] for lbl in model.shape_label]
        worlds = model.shape_world.numpy()
        mu = model.shape_material_mu.numpy()
        friction = self._friction.numpy()
        ground_mu = float(friction.min())
        for i, name in enumerate(labels):
            if name.endswith("_foot") and worlds[i] >= 0:
                mu[i] = friction[worlds[i]]
            elif worlds[i] < 0:
                mu[i] = ground_mu  # MuJoCo takes the larger coefficient of a pair: the foot's rules
        model.shape_material_mu.assign(mu)
        mass = model.body_mass.numpy()
        per_world = model.body_count // n
        base = np.arange(n) * per_world
        mass[base] += self._added_mass.numpy()
        model.body_mass.assign(mass)
        inv = model.body_inv_mass.numpy()
        inv[base] = 1.0 / mass[base]
        model.body_inv_mass.assign(inv)

    def _wp_views(self) -> None:
        """Zero-copy Warp views of the torch buffers the kernels read and write."""
        b, f = self.b, wp.from_torch
        self._wp = {
            "height": f(b.height_samples), "lidar": f(b.lidar), "base_height": f(b.base_height),
            "foot_height": f(b.foot_height), "cmd": f(self.commands.vel, dtype=wp.vec3),
            "v_avg": f(b.v_avg, dtype=wp.vec3), "lin_vel_b": self.sim._lin_vel_b, "ang_vel_b": self.sim._ang_vel_b,
            "latent_hist": f(b.latent_hist), "aux_hist": f(b.aux_hist), "torque": f(b.torque_hist[:, 0]),
            "qdd": f(b.qdd), "q_rel": f(b.q_rel), "terminated": f(b.terminated_f), "psi_hist": f(b.psi_hist),
            "contact": f(b.contact), "foot_vel": f(b.foot_vel, dtype=wp.vec3), "foot_force": f(b.foot_force),
            "air": f(b.air_time), "stance": f(b.stance_time), "first": f(b.first_contact), "roll": f(b.roll),
            "pitch": f(b.pitch), "yaw": f(b.yaw),
            "standing": f(b.standing_f), "terms": f(b.terms), "body_clearance": f(b.body_clearance),
            "scan_due": f(self._scan_due, dtype=wp.bool),
            "joint_q": f(self.sim.joint_q), "joint_qd": f(self.sim.joint_qd),
            "contact_force": f(self.sim.contact_force_w, dtype=wp.vec3), "q_lower": f(b.q_lower), "q_upper": f(b.q_upper),
            "terminated_now": f(self._terminated_now, dtype=wp.bool), "nonfinite_now": f(self._nonfinite_now, dtype=wp.bool),
            "term_reason": f(self._term_reason, dtype=wp.int32), "term_joint": f(self._term_joint, dtype=wp.int32),
            "term_part": f(self._term_part, dtype=wp.int32),
        }
        if self._depth_m is not None:
            self._wp["depth_m"] = f(self._depth_m)

    # ------------------------------------------------------------------ VecEnv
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
        b.apply_gait_switch()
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

    def _rewards(self, nonfinite: torch.Tensor) -> torch.Tensor:
        b, w = self.b, self._wp
        r = self.cfg.rewards
        torque_coef = r.motor_phase_resistance_ohm / r.motor_torque_constant_Nm_A**2
        wp.launch(
            reward_terms_kernel, dim=self.num_envs,
            inputs=[w["cmd"], w["v_avg"], w["lin_vel_b"], w["ang_vel_b"], w["latent_hist"], w["aux_hist"], w["torque"],
                    w["qdd"], w["q_rel"], w["terminated"], w["psi_hist"], w["contact"], w["foot_height"],
                    w["foot_vel"], w["foot_force"], w["air"], w["stance"], w["first"], w["roll"], w["standing"],
                    float(torque_coef)],
            outputs=[w["terms"]], device=self.sim.device,
        )
        weighted = torch.nan_to_num(b.terms, nan=0.0) * self._term_scale
        weighted = torch.where(nonfinite.view(-1, 1), torch.zeros_like(weighted), weighted)
        b.episode_sums += weighted
        others = weighted * self._composed  # every term but termination and the additive ones
        added = (weighted - others).sum(dim=1)
        if r.composition == "exp":  # positive part damped by the penalties: >= 0 and smooth
            neg_per_s = others.clamp(max=0.0).sum(dim=1) / self.cfg.policy_dt_s
            rest = others.clamp(min=0.0).sum(dim=1) * torch.exp(neg_per_s / r.exp_temperature_per_s)
        else:  # 'clip' is legged_gym's only_positive_rewards
            rest = others.sum(dim=1)
            if r.composition == "clip":
                rest = rest.clamp(min=0.0)
        return rest + added  # the termination penalty is never composed

    # ------------------------------------------------------------------ resets
    def _reset(self, mask: torch.Tensor, first: bool = False) -> None:
        """Reset the envs where ``mask`` [N] bool is true (``first``: the constructor's reset of all,
        which has no episode to score). The random numbers are drawn here, the rest is graphable."""
        torch.rand(self._reset_u.shape, generator=self.gen, device=self.device, out=self._reset_u)
        self._reset_mask.copy_(mask)
        if first:
            self._reset_masked(score=False)
        else:
            self.graphs.run("reset", self._reset_masked)

    def _reset_masked(self, score: bool = True) -> None:
        """Curriculum (``score``: move the envs' levels by their episode), commands, pose of the envs in
        ``_reset_mask``, from the draws in ``_reset_u``; then their sensors and fresh buffers."""
        b, cfg, n, mask, u = self.b, self.cfg, self.num_envs, self._reset_mask, self._reset_u
        r = cfg.randomization
        high_stairs = None
        if self.curriculum is not None:
            if score:
                displacement = self.sim.base_pos_w[:, :2] - b.spawn_xy
                self.curriculum.update_masked(mask, displacement, b.commanded_distance, u[:, U_WRAP])
                self.curriculum.env_level.clamp_(max=self._level_cap)
            origins = self.curriculum.origins()
            high_stairs = (self.curriculum.env_type_id == TYPE_ID["stairs"]) & (
                self.curriculum.env_level >= cfg.commands.high_stairs_min_level)
        else:
            origins = torch.zeros(n, 3, device=self.device)
        new_commands = mask
        if self._resample_steps is not None:  # running episodes get new commands every resample_s
            due = (self.episode_length_buf % self._resample_steps == 0) & (self.episode_length_buf > 0)
            new_commands = mask | due
        self.commands.resample(new_commands, high_stairs, u[:, U_COMMANDS])

        q = self.sim.default_joint_q.expand(n, -1).clone()
        q[:, :3] = origins
        q[:, 2] += self.spec.nominal_base_height_m
        yaw = r.init_yaw_range_rad[0] + (r.init_yaw_range_rad[1] - r.init_yaw_range_rad[0]) * u[:, U_YAW]
        q[:, 3:7] = torch.stack([torch.zeros_like(yaw), torch.zeros_like(yaw), torch.sin(yaw / 2), torch.cos(yaw / 2)], 1)
        noise = r.init_joint_noise_rad * (2 * u[:, U_JOINT_NOISE] - 1)
        q[:, 7:] = torch.clamp(q[:, 7:] + noise, b.q_lower, b.q_upper)
        qd = torch.zeros(n, self.sim.dof_stride, device=self.device)
        qd[:, :2] = r.init_base_vel_noise_m_s * (2 * u[:, U_BASE_VEL] - 1)
        if self._reference is not None:
            self._reference_state(mask, u, yaw, origins, q, qd)
        # lift each reset world so that its lowest foot (after the joint noise) clears the terrain
        self.sim.place(mask, q)
        self._launch_terrain_heights()
        lift = (r.spawn_foot_clearance_m - b.foot_height.amin(dim=1)).clamp(min=0.0)
        q[:, 2] += torch.where(mask, lift, torch.zeros_like(lift))
        self.sim.reset_worlds(mask, q, qd)
        b.spawn_xy.copy_(torch.where(mask.view(-1, 1), q[:, :2], b.spawn_xy))
        self._read_sensors(moved=self.sim.reset_mask_wp)
        b.reset(mask, self.sim.q, self.sim.foot_pos_w)
        self.episode_length_buf.masked_fill_(mask, 0)

    def _reference_state(self, mask, u, yaw, origins, q, qd) -> None:
        """The share ``reference_init_share`` of the reset worlds starts from a random dataset frame
        (those whose frame is faster than the command range allows keep the default stance); their
        command becomes the frame's speed, straight ahead."""
        f, c, b = self._reference, self.commands, self.b
        k = (u[:, U_REF_FRAME] * f.count).long().clamp(max=f.count - 1)
        speed = f.speed[k]
        ref = mask & (u[:, U_REF] < self.cfg.randomization.reference_init_share) & (speed <= c.vx_max)
        ref_q, ref_qd = f.sim_state(k, yaw, origins)
        ref_q[:, 7:] = torch.clamp(ref_q[:, 7:], b.q_lower, b.q_upper)
        q.copy_(torch.where(ref.view(-1, 1), ref_q, q))
        qd.copy_(torch.where(ref.view(-1, 1), ref_qd, qd))
        c.vel[:, 0] = torch.where(ref, speed, c.vel[:, 0])
        c.vel[:, 1] = torch.where(ref, torch.zeros_like(speed), c.vel[:, 1])
        c.heading.copy_(torch.where(ref, yaw, c.heading))
        c.standing.copy_(c.standing & ~ref)

    def _log_values(self, done: torch.Tensor) -> None:
        """The step's log scalars into ``_log_vec`` (names: ``_log_keys``), on the device: part of the
        graphed post-physics segment. Episode means of every reward term are per second of episode and
        change only when episodes end."""
        b = self.b
        count = done.float().sum()
        seconds = torch.clamp(self.episode_length_buf.float() * self.cfg.policy_dt_s, min=self.cfg.policy_dt_s)
        per_s = (b.episode_sums * done.float().view(-1, 1) / seconds.view(-1, 1)).sum(dim=0) / torch.clamp(count, min=1)
        b.episode_term_means.copy_(torch.where(count > 0, per_s, b.episode_term_means))
        rules = (self._term_reason.unsqueeze(1) >> self._reason_bits) & 1
        hit = self._term_part >= 0
        kind = (self._part_kind[self._term_part.clamp(min=0)].unsqueeze(1) == self._kind_ids) & hit.unsqueeze(1)
        ends = torch.cat([self._time_out.unsqueeze(1), rules.bool(), kind], dim=1) & done.unsqueeze(1)
        self._end_shares.copy_(torch.where(count > 0, ends.float().sum(dim=0) / torch.clamp(count, min=1),
                                           self._end_shares))
        # |tau_dec| against |tau_dec| + |rest of the applied torque| (PD part and clipping), per env
        tau_dec = self.sim.tau_dec.abs().sum(dim=1)
        tau_rest = (self.sim.torque - self.sim.tau_dec).abs().sum(dim=1)
        scalars = {
            "Gait/bound_fraction": b.psi.mean(),
            "Torque/decoder_share": (tau_dec / torch.clamp(tau_dec + tau_rest, min=1e-6)).mean(),
            "Env/nonfinite_resets_total": b.nonfinite_count.float(),
            "Env/terminated_fraction": b.terminated_f.mean(),
            # worlds whose last policy step dropped contacts or hit a solver limit (SimConfig.print_solver_warnings)
            "Env/solver_overflow_fraction": (self.sim.overflow_mask != 0).float().mean(),
            "Curriculum/command_vx_max_m_s": self.commands.vx_max,
        }
        if self.curriculum is not None:
            scalars["Curriculum/terrain_mean_level"] = self.curriculum.mean_level()
            # of the envs that reset most recently, the shares the rule promoted / demoted (level-0 demotions count)
            scalars["Curriculum/promoted_share"] = self.curriculum.promoted_share
            scalars["Curriculum/demoted_share"] = self.curriculum.demoted_share
            # where the envs are: per type (mean level index) and over the levels (shares), for the ledger
            c = self.curriculum
            scalars.update(zip((f"{LEVEL_BY_TYPE_PREFIX}{t}" for t in c.type_names), c.type_mean_levels().unbind()))
            scalars.update(zip((f"{LEVEL_SHARE_PREFIX}{k}" for k in range(c.num_levels)), c.level_shares().unbind()))
        scalars.update(zip((*EPISODE_END_KEYS, *CLEARANCE_END_KEYS), self._end_shares.unbind()))
        self._log_keys = [*EPISODE_REWARD_KEYS, *scalars]
        torch.cat([b.episode_term_means, torch.stack(list(scalars.values()))], out=self._log_vec)

    def _log(self) -> dict:
        """``extras["log"]``: this step's scalars, as views of one fresh copy (the logger keeps every step's)."""
        log = dict(zip(self._log_keys, self._log_vec.clone().unbind()))
        log["Curriculum/penalty_scale"] = self.penalty_scale()
        return log

    def _compute_observations(self) -> None:
        o = self.obs
        # the flag is for the step this observation is the input of: 1 where its gait logit is read
        self.b.is_switch.copy_(self.gait_switch_due())
        pack_observations(o, self.b)
        if self.depth_camera is not None:  # this step's image; a reset world's whole stack is its first image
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

    @property
    def episode_length_buf(self) -> torch.Tensor:
        """Policy steps since each env's episode began, [num_envs] int64."""
        return self._episode_length

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        # rsl-rl assigns a new tensor (init_at_random_ep_len); the captured CUDA graphs read this one
        self._episode_length.copy_(value)

    def state_dict(self) -> dict:
        """Everything a resumed run needs to continue the same episodes: robots, buffers, commands,
        episode counters, RNG, curriculum, MuJoCo's solver warm start."""
        tensors = {k: v.clone() for k, v in vars(self.b).items() if isinstance(v, torch.Tensor)}
        return {
            "training_iteration": self.training_iteration,
            "generator": self.gen.get_state(),
            "curriculum": None if self.curriculum is None else self.curriculum.state_dict(),
            "curriculum_max_level": self.curriculum_max_level,
            "joint_q": self.sim.joint_q.clone(),
            "joint_qd": self.sim.joint_qd.clone(),
            "tau_dec": self.sim.tau_dec.clone(),
            "a_aux": self.sim.a_aux.clone(),
            "solver": self.sim.solver_state(),
            "buffers": tensors,
            "commands": self.commands.state_dict(),
            "policy_steps": self._policy_steps,
            "episode_length_buf": self.episode_length_buf.clone(),
            "lidar_scan_clock": self._scan_clock.clone(),
            "obs": {k: v.clone() for k, v in self.obs.items()},
        }

    def load_state_dict(self, state: dict) -> None:
        if (state["curriculum"] is None) != (self.curriculum is None):
            raise ValueError("checkpoint and env disagree on whether a terrain curriculum is used")
        if state["joint_q"].shape != self.sim.joint_q.shape:
            raise ValueError(f"checkpoint env state is for {state['joint_q'].shape[0]} envs, not {self.num_envs}")
        self.set_training_iteration(int(state["training_iteration"]))
        self.gen.set_state(state["generator"])
        if self.curriculum is not None:
            self.curriculum.load_state_dict(state["curriculum"])
        self.set_curriculum_max_level(state["curriculum_max_level"])
        dev = self.device
        everyone = torch.ones(self.num_envs, dtype=torch.bool, device=dev)
        self.sim.reset_worlds(everyone, state["joint_q"].to(dev), state["joint_qd"].to(dev))
        self.sim.tau_dec.copy_(state["tau_dec"])
        self.sim.a_aux.copy_(state["a_aux"])
        self.sim.load_solver_state(state["solver"])
        for k, v in state["buffers"].items():
            buf = getattr(self.b, k)
            if buf.shape != v.shape:  # e.g. the body-clearance columns before the shank points
                raise ValueError(f"env buffer {k}: checkpoint {tuple(v.shape)}, this env {tuple(buf.shape)}; a "
                                 "checkpoint of older code cannot resume exactly: carry the run on with "
                                 "--warm-start from its policy file")
            buf.copy_(v)
        self.commands.load_state_dict(state["commands"])
        self._policy_steps = int(state.get("policy_steps", 0))
        self.episode_length_buf.copy_(state["episode_length_buf"])
        if "lidar_scan_clock" in state:  # checkpoints from before the 40 Hz LiDAR scanned every step
            self._scan_clock.copy_(state["lidar_scan_clock"])
        for k, v in state["obs"].items():
            self.obs[k].copy_(v)
