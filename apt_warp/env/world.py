"""Building the env's Newton worlds: the robot and the ground (plane or course), the per-world
randomisation of the model (friction, added mass), and the Warp views of the env's torch buffers
that its kernels read and write. A mixin of :class:`apt_warp.env.env.AptEnv`."""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
import warp as wp

from apt_warp.sim import QuadrupedSim
from kernels.height_samples import flat_grid, grid_from_terrain


class WorldMixin:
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
            "gait_mean_count": f(b.gait_mean_count),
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
