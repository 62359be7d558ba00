"""N replicated HOUND worlds in Newton, stepped by SolverMuJoCo with the batched PD torque law.

Data flow per policy step (:meth:`QuadrupedSim.step`), all on the device and graph-captured:

    for each of ``decimation`` physics substeps:
        pd_torque_kernel(tau_dec, a_aux, q, qd) -> control.joint_f      (kernels/pd_torque.py; within
                                                  the torque-speed envelope, SimConfig.motor_speed_envelope)
        foot_contacts_kernel(body_q, heightfield) -> ground contacts    (kernels/foot_contacts.py;
                                                  SimConfig.ground_contacts "warp", the default)
        SolverMuJoCo.step(state_0 -> state_1)
    or_into_kernel(solver overflow bits) -> overflow_mask               (every substep)
    SensorContact.update -> per-foot contact force                     (last substep only)
    base_state_kernel -> body-frame velocities, gravity, foot positions (kernels/robot_state.py)

The caller writes the held inputs ``tau_dec`` and ``a_aux`` (torch views) before :meth:`step` and
reads the state views after; no host synchronisation happens inside the step. Torch views stay
valid for the life of the object (the substep count keeps the same State objects current).
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import nullcontext

import numpy as np
import torch
import warp as wp

from apt_warp.sim.config import SimConfig
from apt_warp.warp_init import init_warp
from kernels.foot_contacts import contact_writer, foot_contacts_kernel
from kernels.height_samples import HeightGrid, flat_grid
from kernels.pd_torque import pd_torque_kernel
from kernels.robot_state import base_state_kernel, or_into_kernel
from robots import (FOOT_SHAPE_NAMES, LEGS, NUM_JOINTS, SHANK_BODY_NAMES, THIGH_BODY_NAMES, THIGH_SHAPE_NAMES,
                    TRUNK_SHAPE_NAME, RobotSpec, load_robot_spec)
from terrains.newton_terrain import coarse_heightfield_meshes

FREE_COORDS = 7  # position (3) + quaternion xyzw (4)
FREE_DOFS = 6  # linear (3) + angular (3) velocity, world frame
# Collision shapes whose contact force is sensed, in this order (MJCF geom names).
BODY_SHAPES = (TRUNK_SHAPE_NAME,) + THIGH_SHAPE_NAMES
CONTACT_SHAPES = FOOT_SHAPE_NAMES + BODY_SHAPES


def _robot_builder(spec: RobotSpec, spawn_height_m: float, body_ground_contacts: bool):
    import newton

    robot = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(robot)
    robot.add_mjcf(str(spec.mjcf_path), floating=True, enable_self_collisions=False)
    if not body_ground_contacts:  # the feet alone collide (SimConfig.body_ground_contacts)
        off = ~int(newton.ShapeFlags.COLLIDE_SHAPES | newton.ShapeFlags.COLLIDE_PARTICLES)
        for i, label in enumerate(robot.shape_label):
            if label.rsplit("/", 1)[-1] in BODY_SHAPES:
                robot.shape_flags[i] &= off
    # The importer leaves joints at zero; the standing keyframe of the MJCF is the default pose.
    robot.joint_q[2] = spawn_height_m
    robot.joint_q[FREE_COORDS:] = [float(v) for v in spec.q_default_rad]
    return robot


class QuadrupedSim:
    """Batched HOUND simulation. ``terrain_fn(builder)`` adds shared ground (default: a plane);
    ``model_fn(model)`` may edit the finalized model (per-world friction, mass) before the solver
    is built from it. ``ground_grid`` is the heightfield that ``terrain_fn`` adds, as the kernels
    see it (``kernels.height_samples.height_grid``); the Warp ground contacts need it with a
    ``terrain_fn`` (without one the ground is the plane z = 0)."""

    def __init__(self, cfg: SimConfig, terrain_fn: Callable | None = None, spec: RobotSpec | None = None,
                 model_fn: Callable | None = None, ground_grid: HeightGrid | None = None):
        import newton

        self.cfg = cfg
        self.spec = spec or load_robot_spec()
        init_warp()
        self.device = wp.get_device(cfg.device)
        self.torch_device = wp.device_to_torch(self.device)
        if self.device.is_cuda:
            # Warp launches and torch ops on the same buffers must be ordered: torch joins Warp's stream
            # (not the other way round: graphs cannot be captured on torch's legacy default stream).
            torch.cuda.set_stream(wp.stream_to_torch(wp.get_stream(self.device)))
        n = cfg.num_worlds
        spawn_h = cfg.spawn_height_m if cfg.spawn_height_m is not None else self.spec.nominal_base_height_m

        robot = _robot_builder(self.spec, spawn_h, cfg.body_ground_contacts)
        foot_links = [self._body_index(robot.body_label, f"{leg}_shank") for leg in LEGS]
        self.part_bodies = [self._body_index(robot.body_label, name)
                            for name in ("base",) + THIGH_BODY_NAMES + SHANK_BODY_NAMES]
        """Body index within a world of the base, the four thighs and the four shanks (kernels/body_clearance.py)."""
        builder = newton.ModelBuilder()
        newton.solvers.SolverMuJoCo.register_custom_attributes(builder)
        builder.replicate(robot, n)
        if terrain_fn is None:
            builder.add_ground_plane()
        else:
            terrain_fn(builder)
        with wp.ScopedDevice(self.device), (nullcontext() if cfg.heightfield_mesh else coarse_heightfield_meshes()):
            self.model = builder.finalize(device=self.device)

        m = self.model
        if model_fn is not None:
            model_fn(m)
        self.coord_stride = m.joint_coord_count // n
        self.dof_stride = m.joint_dof_count // n
        self.bodies_per_world = m.body_count // n
        assert self.coord_stride == FREE_COORDS + NUM_JOINTS and self.dof_stride == FREE_DOFS + NUM_JOINTS

        self.ground_contacts = None
        """newton.Contacts the Warp ground-contact kernel fills at every substep (None: MuJoCo's own)."""
        warp_contacts = cfg.ground_contacts == "warp"
        if warp_contacts:
            if terrain_fn is not None and ground_grid is None:
                raise ValueError("ground_contacts='warp' on a custom terrain needs its ground_grid")
            self._setup_ground_contacts(ground_grid)
        self.solver = newton.solvers.SolverMuJoCo(
            m,
            use_mujoco_contacts=not warp_contacts,
            njmax=cfg.njmax,
            nconmax=max(cfg.nconmax, self._contacts_per_world) if warp_contacts else cfg.nconmax,
            iterations=cfg.solver_iterations,
            ls_iterations=cfg.ls_iterations,
            solver="newton",
            integrator="implicitfast",
            cone="pyramidal",
        )
        if not cfg.print_solver_warnings:
            self.solver.mjw_model.opt.warn_overflow = 0  # read when its kernels are built: before any step
        self.state_0 = m.state()
        self.state_1 = m.state()
        self.control = m.control()
        newton.eval_fk(m, self.state_0.joint_q, self.state_0.joint_qd, self.state_0)
        self.state_1.assign(self.state_0)

        dev = self.device
        self._q_default = wp.array(self.spec.q_default_rad.astype(np.float32), dtype=wp.float32, device=dev)
        self._tau_max = wp.array(self.spec.torque_limit_Nm.astype(np.float32), dtype=wp.float32, device=dev)
        # an infinite corner speed leaves the peak torque at every speed (envelope off)
        corner = self.spec.speed_limit_rad_s if cfg.motor_speed_envelope else np.full(NUM_JOINTS, np.inf)
        self._corner_speed = wp.array(corner.astype(np.float32), dtype=wp.float32, device=dev)
        self._no_load_speed = wp.array(self.spec.no_load_speed_rad_s.astype(np.float32), dtype=wp.float32, device=dev)
        self._foot_links = wp.array(np.array(foot_links, dtype=np.int32), dtype=wp.int32, device=dev)
        self._foot_offset = wp.vec3(0.0, 0.0, -self.spec.shank_length_m)
        self._tau_dec = wp.zeros((n, NUM_JOINTS), dtype=wp.float32, device=dev)
        self._a_aux = wp.zeros((n, NUM_JOINTS), dtype=wp.float32, device=dev)
        self._tau = wp.zeros((n, NUM_JOINTS), dtype=wp.float32, device=dev)
        self.base_pos_wp = wp.zeros(n, dtype=wp.vec3, device=dev)
        self.base_quat_wp = wp.zeros(n, dtype=wp.quat, device=dev)
        self._lin_vel_b = wp.zeros(n, dtype=wp.vec3, device=dev)
        self._ang_vel_b = wp.zeros(n, dtype=wp.vec3, device=dev)
        self._gravity_b = wp.zeros(n, dtype=wp.vec3, device=dev)
        self._foot_pos_w = wp.zeros((n, len(LEGS)), dtype=wp.vec3, device=dev)
        # Newton's reset masks carry one extra entry for global (world -1) entities; it stays false.
        self._world_mask = wp.zeros(n + 1, dtype=wp.bool, device=dev)
        self._articulation_mask = self._world_mask[:n]

        self._setup_contact_sensing(newton)
        self._overflow_obs = self.solver.observables({self.solver.ObservableKind.OVERFLOW})
        self._overflow = wp.zeros(n, dtype=wp.int32, device=dev)
        self._bind_views()
        self.default_joint_q = self.joint_q[0].clone()
        self.default_joint_q[:2] = 0.0
        self.default_joint_qd = torch.zeros_like(self.joint_qd[0])

        self.graph = None
        self._post_step: list[Callable[[], None]] = []
        self._simulate()  # warm-up: compiles kernels and lets the solver allocate lazily
        self.reset_all()
        self.capture()

    def add_post_step(self, fn: Callable[[], None]) -> None:
        """Run ``fn`` (Warp launches on persistent arrays only) at the end of every step, inside the
        captured graph; call :meth:`capture` afterwards to re-record the graph."""
        self._post_step.append(fn)

    def capture(self) -> None:
        """(Re-)record the decimated step, post-step launches included, as one graph (CPU or CUDA)."""
        self.graph = None
        if not self.cfg.use_cuda_graph:
            return
        for fn in self._post_step:  # compile outside the capture
            fn()
        with wp.ScopedCapture(device=self.device) as capture:
            self._simulate()
        self.graph = capture.graph

    # ------------------------------------------------------------------ construction helpers
    @staticmethod
    def _body_index(labels: list[str], name: str) -> int:
        hits = [i for i, lbl in enumerate(labels) if lbl.rsplit("/", 1)[-1] == name]
        if len(hits) != 1:
            raise ValueError(f"expected exactly one body named {name!r} in the robot, found {len(hits)}")
        return hits[0]

    def _setup_ground_contacts(self, grid: HeightGrid | None) -> None:
        """Buffers of kernels/foot_contacts.py: the foot spheres of every world and the ground shape."""
        import newton

        m, n = self.model, self.cfg.num_worlds
        self.ground_grid = grid = grid if grid is not None else flat_grid(self.device)
        labels = [lbl.rsplit("/", 1)[-1] for lbl in m.shape_label]
        worlds = m.shape_world.numpy()
        body = m.shape_body.numpy()
        collides = (m.shape_flags.numpy() & int(newton.ShapeFlags.COLLIDE_SHAPES)) != 0
        ground = [i for i in range(len(labels)) if worlds[i] < 0 and body[i] < 0 and collides[i]]
        if len(ground) != 1:
            raise RuntimeError(f"ground_contacts='warp' needs exactly one colliding ground shape, found {len(ground)}")
        index = {(int(worlds[i]), name): i for i, name in enumerate(labels)}
        feet = np.array([index[(w, name)] for w in range(n) for name in FOOT_SHAPE_NAMES], dtype=np.int32)
        xf = m.shape_transform.numpy()[feet]
        radius = m.shape_scale.numpy()[feet, 0]
        if not np.allclose(radius, radius[0]):
            raise RuntimeError("ground_contacts='warp' expects one foot radius")
        margin = m.shape_margin.numpy()
        # Contacts per foot at most: two triangles per grid cell under the sphere's footprint.
        cells = int(np.ceil(2.0 * radius[0] / grid.res)) + 1
        self._contacts_per_world = len(FOOT_SHAPE_NAMES) * 2 * cells * cells
        dev = self.device
        self._foot_shape = wp.array(feet, dtype=wp.int32, device=dev)
        self._foot_body = wp.array(body[feet].astype(np.int32), dtype=wp.int32, device=dev)
        self._foot_center_b = wp.array(xf[:, :3].astype(np.float32), dtype=wp.vec3, device=dev)
        self.ground_contacts = newton.Contacts(n * self._contacts_per_world, 0, device=dev)
        self._contact_writer = contact_writer(self.ground_contacts, ground[0], radius[0], margin[ground[0]],
                                              margin[feet[0]])

    def _find_ground_contacts(self, state) -> None:
        self.ground_contacts.clear()
        wp.launch(foot_contacts_kernel, dim=self._foot_shape.shape[0],
                  inputs=[self.ground_grid, state.body_q, self._foot_body, self._foot_shape, self._foot_center_b,
                          self._contact_writer], device=self.device)

    def _setup_contact_sensing(self, newton) -> None:
        """Total contact force on the feet, the trunk and the thighs, in that order, per world."""
        self.contact_sensor = None
        self.contacts = None
        self.observables = None
        n = self.cfg.num_worlds
        if not self.cfg.contact_sensing:
            self._contact_force_w = wp.zeros(n * len(CONTACT_SHAPES), dtype=wp.vec3, device=self.device)
            return
        from newton.sensors import SensorContact

        labels = self.model.shape_label
        worlds = self.model.shape_world.numpy()
        index = {(int(worlds[i]), lbl.rsplit("/", 1)[-1]): i for i, lbl in enumerate(labels)}
        try:
            shapes = [index[(w, name)] for w in range(n) for name in CONTACT_SHAPES]
        except KeyError as e:
            raise RuntimeError(f"collision shape {e.args[0][1]!r} not found in world {e.args[0][0]}") from None
        self.contact_sensor = SensorContact(self.model, sensing_shapes=shapes, request_contact_attributes=False)
        if self.ground_contacts is not None:  # the solver reads its contacts from there and reports their forces
            self.contacts = self.ground_contacts
        else:
            pipeline = newton.CollisionPipeline(
                self.model, rigid_contact_max=self.solver.get_max_contact_count(), soft_contact_max=0
            )
            self.contacts = pipeline.contacts()
        kinds = set(self.contact_sensor.solver_observable_kinds) | {self.solver.ObservableKind.OVERFLOW}
        self.observables = self.solver.observables(kinds=kinds, contacts=self.contacts)
        self._contact_force_w = self.contact_sensor.total_force

    def _bind_views(self) -> None:
        n = self.cfg.num_worlds
        t = wp.to_torch
        self.joint_q = t(self.state_0.joint_q).view(n, self.coord_stride)
        """[N, 19] base position [m], quaternion xyzw, 12 joint angles [rad] (zero-copy)."""
        self.joint_qd = t(self.state_0.joint_qd).view(n, self.dof_stride)
        """[N, 18] base linear [m/s] and angular [rad/s] velocity (world), 12 joint rates [rad/s]."""
        self.tau_dec = t(self._tau_dec)
        """[N, 12] decoder torque input [N m], held over the policy step (write before step())."""
        self.a_aux = t(self._a_aux)
        """[N, 12] auxiliary action input, held over the policy step (write before step())."""
        self.torque = t(self._tau)
        """[N, 12] torque applied on the last substep, after clipping to the motor envelope [N m]."""
        self.base_lin_vel_b = t(self._lin_vel_b)
        self.base_ang_vel_b = t(self._ang_vel_b)
        self.projected_gravity_b = t(self._gravity_b)
        self.foot_pos_w = t(self._foot_pos_w)
        """[N, 4, 3] foot-sphere centres [m]."""
        forces = t(self._contact_force_w).view(n, len(CONTACT_SHAPES), 3)
        self.contact_force_w = forces
        """[N, C, 3] contact force on each sensed shape (CONTACT_SHAPES order: feet, trunk, thighs) [N]."""
        self.foot_force_w = forces[:, : len(LEGS)]
        """[N, 4, 3] total contact force on each foot on the last substep [N] (zeros if sensing is off)."""
        self.base_force_w = forces[:, len(LEGS)]
        """[N, 3] contact force on the trunk [N]."""
        self.thigh_force_w = forces[:, len(LEGS) + 1 :]
        """[N, 4, 3] contact force on each thigh [N]."""
        self.world_mask = t(self._articulation_mask)
        self.overflow_mask = t(self._overflow)
        """[N] int32 OR of the solver's overflow bits (``SolverMuJoCo.OverflowBits``: contacts dropped,
        constraint buffer full, iteration limits) over the substeps of the last policy step; 0 = none."""

    # ------------------------------------------------------------------ views
    @property
    def base_pos_w(self) -> torch.Tensor:
        return self.joint_q[:, 0:3]

    @property
    def base_quat_w(self) -> torch.Tensor:
        """[N, 4] xyzw."""
        return self.joint_q[:, 3:7]

    @property
    def q(self) -> torch.Tensor:
        return self.joint_q[:, FREE_COORDS:]

    @property
    def qd(self) -> torch.Tensor:
        return self.joint_qd[:, FREE_DOFS:]

    @property
    def base_lin_vel_w(self) -> torch.Tensor:
        return self.joint_qd[:, 0:3]

    @property
    def base_ang_vel_w(self) -> torch.Tensor:
        return self.joint_qd[:, 3:6]

    @property
    def reset_mask_wp(self) -> wp.array:
        """[N] wp.bool: the worlds the last :meth:`reset_worlds` call set."""
        return self._articulation_mask

    @property
    def num_worlds(self) -> int:
        return self.cfg.num_worlds

    # ------------------------------------------------------------------ stepping
    def _simulate(self) -> None:
        cfg = self.cfg
        n = cfg.num_worlds
        self._overflow.zero_()
        for k in range(cfg.decimation):
            s0 = self.state_0
            wp.launch(
                pd_torque_kernel,
                dim=(n, NUM_JOINTS),
                inputs=[
                    self._tau_dec, self._a_aux, s0.joint_q, s0.joint_qd, self._q_default, self._tau_max,
                    self._corner_speed, self._no_load_speed,
                    cfg.kp_Nm_per_rad, cfg.kd_Nms_per_rad, cfg.a_scale_rad,
                    self.coord_stride, FREE_COORDS, self.dof_stride, FREE_DOFS,
                ],
                outputs=[self.control.joint_f, self._tau],
                device=self.device,
            )
            last = k == cfg.decimation - 1
            obs = self.observables if last and self.observables is not None else self._overflow_obs
            if self.ground_contacts is not None:
                self._find_ground_contacts(s0)
                contacts = self.ground_contacts
            else:
                contacts = self.contacts if last else None
            self.solver.step(s0, self.state_1, self.control, contacts, cfg.physics_dt_s, observables=obs)
            wp.launch(or_into_kernel, dim=n, inputs=[obs.overflow], outputs=[self._overflow], device=self.device)
            if last and cfg.decimation % 2 == 1:
                self.state_0.assign(self.state_1)  # keep the State that the torch views alias
            else:
                self.state_0, self.state_1 = self.state_1, self.state_0
        if self.contact_sensor is not None:
            self.contact_sensor.update(self.state_0, self.contacts, observables=self.observables)
        self.update_derived()
        for fn in self._post_step:
            fn()

    def update_derived(self) -> None:
        """Recompute base-frame velocities, gravity, foot positions from the current state."""
        s0 = self.state_0
        wp.launch(
            base_state_kernel,
            dim=self.cfg.num_worlds,
            inputs=[s0.joint_q, s0.joint_qd, s0.body_q, self.coord_stride, self.dof_stride, self.bodies_per_world,
                    self._foot_links, self._foot_offset],
            outputs=[self.base_pos_wp, self.base_quat_wp, self._lin_vel_b, self._ang_vel_b, self._gravity_b,
                     self._foot_pos_w],
            device=self.device,
        )

    def step(self) -> None:
        """Advance one policy step (``decimation`` physics substeps)."""
        if self.graph is not None:
            wp.capture_launch(self.graph)
        else:
            self._simulate()

    # ------------------------------------------------------------------ resets
    def _set_pose(self, mask: torch.Tensor, joint_q: torch.Tensor) -> None:
        """Write the masked worlds' joint coordinates and their body poses (forward kinematics)."""
        import newton

        self.joint_q.copy_(torch.where(mask.to(torch.bool).view(-1, 1), joint_q, self.joint_q))
        self.world_mask.copy_(mask.to(torch.bool))
        # One articulation per world, so the world mask is the articulation mask.
        newton.eval_fk(self.model, self.state_0.joint_q, self.state_0.joint_qd, self.state_0, mask=self._articulation_mask)

    def place(self, mask: torch.Tensor, joint_q: torch.Tensor) -> None:
        """Put the worlds where ``mask`` is true at ``joint_q`` [N, 19] kinematically (body poses, foot
        positions, base-state views), without touching the solver: a look before :meth:`reset_worlds`,
        which must follow for those worlds."""
        self._set_pose(mask, joint_q)
        self.update_derived()

    def reset_worlds(self, mask: torch.Tensor, joint_q: torch.Tensor, joint_qd: torch.Tensor) -> None:
        """Set the state of the worlds where ``mask`` [N] bool is true; others stay bit-identical.

        ``joint_q`` [N, 19] and ``joint_qd`` [N, 18] hold the new rows (rows outside the mask are ignored).
        No host synchronisation: selection is done with ``torch.where`` and Warp masks.
        """
        m = mask.to(torch.bool).view(-1, 1)
        self.joint_qd.copy_(torch.where(m, joint_qd, self.joint_qd))  # before the kinematics, which read it
        self.tau_dec.masked_fill_(m, 0.0)
        self.a_aux.masked_fill_(m, 0.0)
        self._set_pose(mask, joint_q)
        self.solver.reset(self.state_0, world_mask=self._world_mask, flags=0)
        self.state_1.assign(self.state_0)
        self.update_derived()

    def solver_state(self) -> dict:
        """MuJoCo's state carried across steps beyond joint q/qd: the acceleration warm start
        [N, nv]. With it a restored run continues bit for bit (see :meth:`load_solver_state`)."""
        return {"qacc_warmstart": wp.to_torch(self.solver.mjw_data.qacc_warmstart).clone()}

    def load_solver_state(self, state: dict) -> None:
        """Restore :meth:`solver_state` (after :meth:`reset_worlds`, which clears the warm start)."""
        wp.to_torch(self.solver.mjw_data.qacc_warmstart).copy_(state["qacc_warmstart"])

    def reset_all(self) -> None:
        n = self.cfg.num_worlds
        mask = torch.ones(n, dtype=torch.bool, device=self.torch_device)
        self.reset_worlds(mask, self.default_joint_q.expand(n, -1), self.default_joint_qd.expand(n, -1))
        self.control.joint_f.zero_()
