"""The deployable policy as one ONNX graph: observations -> what the robot's joint controller needs.

Graph ``policy.onnx`` (opset 17, batch axis ``N`` dynamic, float32)::

    inputs   policy [N, 171]   POLICY layout; the estimated slots are ignored (the estimator fills them)
             extero [N, 255]   EXTERO layout: 210 height samples + 45 LiDAR bins
    outputs  tau_dec          [N, 12]     decoder torque [N m] of the gait picked by a_gait (>= 0.5: bound)
             q_target         [N, 12]     PD target q_default + a_scale * a_aux [rad] (absolute angles)
             a_gait           [N, 1]      gait output sigmoid(gait logit) in [0, 1]
             tau_dec_per_gait [N, 2, 12]  both decoders' torques [N m], index 0 trot, 1 bound
             action_mean      [N, 29]     the actor's mean action (latent 16, aux 12, gait logit 1)

Inside: the actor (observation normalisation, concurrent estimator, extero encoder, MLP; see
:class:`apt_warp.rl.models.AptActorExport`) and the frozen decoders. The robot then applies, at
every physics tick, ``tau = clip(tau_dec + kp (q_target - q) - kd qd)`` (SPEC 3, kp 80, kd 2; the
numbers are in the model's metadata). ``tau_dec`` follows the *current* gait output; the env (and
the paper) only switch gait at 2 Hz and hold it for 0.5 s, which the robot does by reading
``tau_dec_per_gait[:, psi]`` with its held gait ``psi`` (see ``docs/export.md``).

The actor is anything with ``forward(policy [N,171], extero [N,255]) -> action_mean [N,29]``; the
stock rsl-rl exporters would drop our encoder and estimator, so every module is exported here
explicitly with ``torch.onnx.export(..., dynamo=False)``.

Graph ``student_policy.onnx`` (SPEC 8, 10; :class:`DeployableStudentPolicy`): what the robot runs,
with the student encoder in place of the height samples::

    inputs   depth  [N, 10, 58, 87]  depth stack, newest first, preprocessed (metadata ``depth_preprocessing``);
                                     absent in the ``lidar`` variant
             lidar  [N, 45]          EXTERO's LiDAR bins; absent in the ``depth`` variant
             policy [N, 171]         as above
             h      [1, N, 512]      the student's GRU state: zeros at an episode's start, else last step's h_next
    outputs  the five above, then extero_latent [N, 32] and h_next [1, N, 512]
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import torch
from torch import nn

from apt_warp.deploy.controller import onnx_session
from apt_warp.layouts import ACTION, DECODER_GAITS, EXTERO, POLICY, TORQUE_DIM
from apt_warp.rl.models import estimated_slots_mask

FORMAT = "apt_warp.policy/1"
OPSET = 17
INPUT_NAMES: tuple[str, ...] = ("policy", "extero")
OUTPUT_NAMES: tuple[str, ...] = ("tau_dec", "q_target", "a_gait", "tau_dec_per_gait", "action_mean")
GAIT_THRESHOLD = 0.5  # a_gait >= 0.5 -> bound (SPEC 3)


class DeployablePolicy(nn.Module):
    """``forward(policy [N,171], extero [N,255]) -> (tau_dec, q_target, a_gait, tau_dec_per_gait, action_mean)``.

    ``actor``: ``(policy, extero) -> action_mean [N, 29]`` (deterministic); ``decoders``:
    ``(latent [N,16], gait [N] int64) -> torque [N,12]`` (:class:`apt_warp.tvae.frozen.FrozenDecoders`);
    ``q_default_rad`` [12] and ``a_scale_rad`` define the PD target. Shapes and units as in the module doc.
    ``input_names``, ``output_names``, ``batch_axes`` and :meth:`example_inputs` describe the graph.
    """

    input_names: tuple[str, ...] = INPUT_NAMES
    output_names: tuple[str, ...] = OUTPUT_NAMES
    batch_axes: dict[str, int] = {}
    """The batch axis of inputs and outputs where it is not 0."""

    def __init__(self, actor: nn.Module, decoders: nn.Module, q_default_rad, a_scale_rad: float) -> None:
        super().__init__()
        self.actor = actor
        self.decoders = decoders
        q0 = torch.as_tensor(np.asarray(q_default_rad, dtype=np.float32)).view(1, TORQUE_DIM)
        self.register_buffer("q_default_rad", q0.clone())
        self.a_scale_rad = float(a_scale_rad)
        self.num_gaits = len(DECODER_GAITS)
        self.requires_grad_(False)
        self.eval()

    def controls(self, action: torch.Tensor):
        """(tau_dec, q_target, a_gait, tau_dec_per_gait, action) of an action mean [N, 29]."""
        latent, aux = action[:, ACTION["latent"]], action[:, ACTION["aux"]]
        a_gait = torch.sigmoid(action[:, ACTION["gait_logit"]])  # [N, 1]
        per_gait = self.decoders.all_gaits(latent)  # [N, G, 12]: every decoder once, stacked weights
        bound = a_gait >= GAIT_THRESHOLD  # [N, 1]
        tau_dec = torch.where(bound, per_gait[:, 1], per_gait[:, 0])
        q_target = self.q_default_rad + self.a_scale_rad * aux
        return tau_dec, q_target, a_gait, per_gait, action

    def forward(self, policy: torch.Tensor, extero: torch.Tensor):
        return self.controls(self.actor(policy, extero))

    def example_inputs(self, num_envs: int = 2, seed: int = 0) -> tuple[torch.Tensor, ...]:
        return example_inputs(num_envs, seed)


class DeployableStudentPolicy(DeployablePolicy):
    """``forward([depth], [lidar], policy, h)`` (inputs as in ``input_names``, by variant) -> the teacher
    graph's five outputs, ``extero_latent`` [N, 32] and ``h_next`` [1, N, 512].

    ``actor``: :class:`apt_warp.rl.models.AptActorExport` (its ``act_from_extero_latent``); ``student``:
    :class:`apt_warp.rl.student.StudentEncoderExport`. The student reads the policy group with the
    estimated slots zeroed, as the env gives it in training, so they are ignored here too.
    """

    output_names = (*OUTPUT_NAMES, "extero_latent", "h_next")
    batch_axes = {"h": 1, "h_next": 1}

    def __init__(self, actor: nn.Module, student: nn.Module, decoders: nn.Module, q_default_rad,
                 a_scale_rad: float) -> None:
        super().__init__(actor, decoders, q_default_rad, a_scale_rad)
        self.student = student
        c = student.cfg
        self.input_names = (*(("depth",) if c.use_depth else ()), *(("lidar",) if c.use_lidar else ()), "policy", "h")
        self.register_buffer("keep", (~estimated_slots_mask()).float())
        self.requires_grad_(False)
        self.eval()

    def forward(self, *inputs: torch.Tensor):
        x = dict(zip(self.input_names, inputs))
        latent, h_next = self.student(x.get("depth"), x.get("lidar"), x["policy"] * self.keep, x["h"])
        return (*self.controls(self.actor.act_from_extero_latent(x["policy"], latent)), latent, h_next)

    def example_inputs(self, num_envs: int = 2, seed: int = 0) -> tuple[torch.Tensor, ...]:
        """Random float32 inputs of plausible scale: depth in [-0.5, 0.5], a GRU state in (-1, 1)."""
        c = self.student.cfg
        policy, extero = example_inputs(num_envs, seed)
        g = torch.Generator().manual_seed(seed + 1)
        x = {"depth": torch.rand(num_envs, c.depth_frames, *c.depth_hw, generator=g) - 0.5,
             "lidar": extero[:, EXTERO["lidar"]], "policy": policy,
             "h": torch.tanh(torch.randn(1, num_envs, c.gru_hidden_dim, generator=g))}
        return tuple(x[name] for name in self.input_names)


def _trained_sim(env_cfg=None):
    """The ``SimConfig`` of the env the policy was trained in (a checkpoint's recorded ``EnvConfig``;
    None: today's defaults)."""
    from apt_warp.sim.config import SimConfig

    return SimConfig() if env_cfg is None else env_cfg.sim


def _robot_pd(env_cfg=None):
    """(q_default_rad [12], a_scale_rad) of the robot and the trained sim config (SPEC 3)."""
    from robots import load_robot_spec

    return load_robot_spec().q_default_rad, _trained_sim(env_cfg).a_scale_rad


def make_deployable(actor: nn.Module, decoders: nn.Module, env_cfg=None) -> DeployablePolicy:
    """Wrap an actor and the frozen decoders with the robot's default pose and the a_scale of
    ``env_cfg`` (the checkpoint's recorded ``EnvConfig``; None: today's default) (SPEC 3)."""
    return DeployablePolicy(actor, decoders, *_robot_pd(env_cfg))


def make_deployable_student(actor: nn.Module, student: nn.Module, decoders: nn.Module,
                            env_cfg=None) -> DeployableStudentPolicy:
    """The student graph: an ``AptActorExport``, a ``StudentEncoderExport`` and the frozen decoders."""
    return DeployableStudentPolicy(actor, student, decoders, *_robot_pd(env_cfg))


def policy_metadata(source: str | None = None, env_cfg=None) -> dict[str, str]:
    """What a deploying user needs next to the graph: layouts, the PD law, timing, joint order; the gains,
    rates and gait switch period of ``env_cfg`` (the checkpoint's recorded ``EnvConfig``; None: today's
    defaults)."""
    from robots import JOINT_NAMES, load_robot_spec

    import dataclasses

    from apt_warp.env.config import CommandConfig
    from apt_warp.layouts import ACTION_CLIP
    from kernels.sensor_layout import LidarConfig, sample_points_b

    spec, sim = load_robot_spec(), _trained_sim(env_cfg)
    switch = 50 if env_cfg is None else int(env_cfg.gait_switch_period_steps)
    commands = CommandConfig() if env_cfg is None else env_cfg.commands
    meta = {
        "format": FORMAT,
        "policy_fields": POLICY.fields,
        "extero_fields": EXTERO.fields,
        "action_fields": ACTION.fields,
        "joint_names": list(JOINT_NAMES),
        "gaits": list(DECODER_GAITS),
        "q_default_rad": [float(v) for v in spec.q_default_rad],
        "torque_limit_Nm": [float(v) for v in spec.torque_limit_Nm],
        "kp_Nm_per_rad": sim.kp_Nm_per_rad,
        "kd_Nms_per_rad": sim.kd_Nms_per_rad,
        "a_scale_rad": sim.a_scale_rad,
        "policy_dt_s": sim.policy_dt_s,
        "physics_dt_s": sim.physics_dt_s,
        "gait_threshold": GAIT_THRESHOLD,
        "gait_switch_period_steps": switch,  # 2 Hz at 100 Hz (SPEC 2); EnvConfig.gait_switch_period_steps
        "motor_speed_envelope": bool(sim.motor_speed_envelope),
        # the envelope's corner (peak torque up to it) and no-load speed (zero driving torque), per joint
        "speed_limit_rad_s": [float(v) for v in spec.speed_limit_rad_s],
        "no_load_speed_rad_s": [float(v) for v in spec.no_load_speed_rad_s],
        "action_clip": ACTION_CLIP,  # the env clamps action_mean to +-this; q_target and tau_dec here do not
        "heading_kp": commands.heading_kp,  # yaw-rate command = clip(kp * heading error, +-max_yaw_rate)
        "max_yaw_rate_rad_s": commands.max_yaw_rate_rad_s,
        "height_sample_points_b": sample_points_b().tolist(),  # [210, 2] in the yaw frame [m], x-major
        "lidar": dataclasses.asdict(LidarConfig()),  # the scan geometry and binning (docs/deploy.md)
        "pd_law": ("tau = clip(tau_dec + kp * (q_target - q) - kd * qd, -torque_limit, torque_limit); with "
                   "motor_speed_envelope, a torque driving the joint (tau * qd > 0) is further limited to "
                   "torque_limit * clip((no_load_speed - |qd|) / (no_load_speed - speed_limit), 0, 1); braking keeps torque_limit"),
    }
    if source is not None:
        meta["source"] = source
    return {k: v if isinstance(v, str) else json.dumps(v) for k, v in meta.items()}


def student_metadata(student_cfg, camera, source: str | None = None, env_cfg=None) -> dict[str, str]:
    """:func:`policy_metadata` plus what the student graph's inputs need: the encoder config, the depth
    camera (``kernels.sensor_layout.DepthCameraConfig``), the image preprocessing and the GRU reset."""
    import dataclasses

    meta = policy_metadata(source, env_cfg)
    extra = {
        "student_cfg": dataclasses.asdict(student_cfg),
        "depth_camera": dataclasses.asdict(camera),
        "depth_preprocessing": (f"forward depth [m] clipped to [0, {camera.far_m}] (no return: {camera.far_m}), bilinear "
                                f"resize (half-pixel centres) from {camera.height}x{camera.width} to "
                                f"{student_cfg.depth_hw[0]}x{student_cfg.depth_hw[1]}, then d / {camera.far_m} - 0.5; "
                                f"{student_cfg.depth_frames} images at the policy rate, newest first; at an episode's "
                                f"start every slot holds the first image"),
        "h_reset": f"zeros [1, N, {student_cfg.gru_hidden_dim}] at an episode's start, else the previous step's h_next",
    }
    meta.update({k: json.dumps(v) if not isinstance(v, str) else v for k, v in extra.items()})
    return meta


def example_inputs(num_envs: int = 2, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Random float32 observations (policy, extero) of plausible scale, for tracing and checks."""
    g = torch.Generator().manual_seed(seed)
    policy = torch.randn(num_envs, POLICY.dim, generator=g)
    extero = torch.rand(num_envs, EXTERO.dim, generator=g) * 2.0 - 1.0
    return policy, extero


def export_policy_onnx(module: nn.Module, path: str | Path, metadata: dict[str, str] | None = None,
                       opset: int = OPSET) -> Path:
    """Trace ``module`` (a :class:`DeployablePolicy`) into ``path``; checks the graph, adds metadata."""
    import onnx

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    module = module.eval()
    inputs = module.example_inputs(2)
    names = (*module.input_names, *module.output_names)
    axes = {name: {module.batch_axes.get(name, 0): "N"} for name in names}
    with warnings.catch_warnings(), torch.no_grad():
        warnings.filterwarnings("ignore", category=torch.jit.TracerWarning)
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        warnings.filterwarnings("ignore", category=FutureWarning)
        warnings.filterwarnings("ignore", message=".*batch_size other than 1.*", category=UserWarning)
        torch.onnx.export(module, inputs, str(path), input_names=list(module.input_names),
                          output_names=list(module.output_names), dynamic_axes=axes, opset_version=opset,
                          dynamo=False, do_constant_folding=True)
    model = onnx.load(str(path))
    with torch.no_grad():  # the tracer leaves some non-batch output dims symbolic: pin them
        shapes = [tuple(t.shape) for t in module(*inputs)]
    for out, shape in zip(model.graph.output, shapes):
        batch = module.batch_axes.get(out.name, 0)
        for axis, (d, size) in enumerate(zip(out.type.tensor_type.shape.dim, shape)):
            if axis != batch:
                d.Clear()
                d.dim_value = int(size)
    del model.metadata_props[:]
    for k, v in sorted((metadata or {}).items()):
        entry = model.metadata_props.add()
        entry.key, entry.value = k, v
    model.producer_name = "apt_warp"
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


def compare_with_torch(module: nn.Module, path: str | Path, num_envs: int = 64, seed: int = 1
                       ) -> dict[str, float]:
    """Max |onnxruntime - torch| per output on random inputs (``module.example_inputs``)."""
    inputs = module.example_inputs(num_envs, seed)
    with torch.no_grad():
        ref = [t.numpy() for t in module(*inputs)]
    feed = {name: t.numpy() for name, t in zip(module.input_names, inputs)}
    got = onnx_session(path).run(list(module.output_names), feed)
    return {name: float(np.max(np.abs(r - g))) for name, r, g in zip(module.output_names, ref, got)}
