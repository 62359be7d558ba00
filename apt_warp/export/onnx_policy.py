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
explicitly with ``torch.onnx.export(..., dynamo=False)``. The student graph (SPEC 8) has a hook,
:func:`export_student_onnx`, that says what it needs until ``--task student`` exists.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import torch
from torch import nn

from apt_warp.layouts import ACTION, DECODER_GAITS, EXTERO, POLICY, TORQUE_DIM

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
    """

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

    def forward(self, policy: torch.Tensor, extero: torch.Tensor):
        action = self.actor(policy, extero)
        latent, aux = action[:, ACTION["latent"]], action[:, ACTION["aux"]]
        a_gait = torch.sigmoid(action[:, ACTION["gait_logit"]])  # [N, 1]
        per_gait = self.decoders.all_gaits(latent)  # [N, G, 12]: every decoder once, stacked weights
        bound = a_gait >= GAIT_THRESHOLD  # [N, 1]
        tau_dec = torch.where(bound, per_gait[:, 1], per_gait[:, 0])
        q_target = self.q_default_rad + self.a_scale_rad * aux
        return tau_dec, q_target, a_gait, per_gait, action


def make_deployable(actor: nn.Module, decoders: nn.Module) -> DeployablePolicy:
    """Wrap an actor and the frozen decoders with the robot's default pose and a_scale (SPEC 3)."""
    from apt_warp.sim.config import SimConfig
    from robots import load_robot_spec

    spec = load_robot_spec()
    return DeployablePolicy(actor, decoders, spec.q_default_rad, SimConfig().a_scale_rad)


def policy_metadata(source: str | None = None) -> dict[str, str]:
    """What a deploying user needs next to the graph: layouts, the PD law, timing, joint order."""
    from apt_warp.sim.config import SimConfig
    from robots import JOINT_NAMES, load_robot_spec

    spec, sim = load_robot_spec(), SimConfig()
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
        "gait_switch_period_steps": 50,  # 2 Hz at 100 Hz (SPEC 2); EnvConfig.gait_switch_period_steps
        "pd_law": "tau = clip(tau_dec + kp * (q_target - q) - kd * qd, -torque_limit, torque_limit)",
    }
    if source is not None:
        meta["source"] = source
    return {k: v if isinstance(v, str) else json.dumps(v) for k, v in meta.items()}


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
    inputs = example_inputs(2)
    axes = {name: {0: "N"} for name in (*INPUT_NAMES, *OUTPUT_NAMES)}
    with warnings.catch_warnings(), torch.no_grad():
        warnings.filterwarnings("ignore", category=torch.jit.TracerWarning)
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        warnings.filterwarnings("ignore", category=FutureWarning)
        torch.onnx.export(module, inputs, str(path), input_names=list(INPUT_NAMES), output_names=list(OUTPUT_NAMES),
                          dynamic_axes=axes, opset_version=opset, dynamo=False, do_constant_folding=True)
    model = onnx.load(str(path))
    with torch.no_grad():  # the tracer leaves some non-batch output dims symbolic: pin them
        shapes = [tuple(t.shape[1:]) for t in module(*inputs)]
    for out, shape in zip(model.graph.output, shapes):
        for d, size in zip(out.type.tensor_type.shape.dim[1:], shape):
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


def onnx_session(path: str | Path, threads: int = 1):
    """An onnxruntime CPU session with ``threads`` intra-op threads (the robot runs one policy)."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    return ort.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])


def compare_with_torch(module: nn.Module, path: str | Path, num_envs: int = 64, seed: int = 1
                       ) -> dict[str, float]:
    """Max |onnxruntime - torch| per output on random observations (tau_dec only where both agree on the gait)."""
    policy, extero = example_inputs(num_envs, seed)
    with torch.no_grad():
        ref = [t.numpy() for t in module(policy, extero)]
    got = onnx_session(path).run(list(OUTPUT_NAMES), {"policy": policy.numpy(), "extero": extero.numpy()})
    return {name: float(np.max(np.abs(r - g))) for name, r, g in zip(OUTPUT_NAMES, ref, got)}


def export_student_onnx(student: nn.Module | None, path: str | Path) -> Path:
    """Hook for the second graph, the student encoder (SPEC 8): not available until ``--task student`` exists.

    Planned graph: inputs ``depth [N, 10, 58, 87]``, ``lidar [N, 45]``, ``proprio [N, 117]``,
    ``action_history``, ``h [1, N, 512]`` (GRU state) -> outputs ``extero_latent [N, 32]``, ``h_next``;
    the actor then needs an entry point that takes the 32-d latent in place of the 255-d extero
    input (``AptActorExport`` encodes extero itself today).
    """
    raise NotImplementedError(
        "the student encoder's ONNX graph is not exported yet (docs/export.md); "
        "export the teacher policy (--what onnx) meanwhile")
