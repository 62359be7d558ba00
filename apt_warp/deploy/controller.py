"""An exported graph (``policy.onnx`` or ``student_policy.onnx``) driving N robots: the 100 Hz graph
call with its observation, the 2 Hz gait hold, the GRU state, and the 400 Hz torque law.

    ctl = Controller("policy.onnx", num_robots=1)
    ctl.reset()
    every 10 ms:   ctl.act(readings)                  # apt_warp.deploy.Readings
    every 2.5 ms:  tau = ctl.torque(q, qd)            # [N, 12] N m, send to the motors
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from apt_warp.deploy.motor import pd_torque
from apt_warp.deploy.observation import ObservationBuilder, Readings
from apt_warp.deploy.spec import PolicySpec
from apt_warp.layouts import ACTION


def onnx_session(path: str | Path, threads: int = 1):
    """An onnxruntime CPU session, one sequential intra-op thread by default (docs/export.md, latency)."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    return ort.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])


class Controller:
    """Runs the graph at ``path`` for ``num_robots`` robots; :attr:`spec` comes from its metadata."""

    def __init__(self, path: str | Path, num_robots: int = 1, threads: int = 1) -> None:
        self.session = onnx_session(path, threads)
        self.spec = PolicySpec.from_metadata(self.session.get_modelmeta().custom_metadata_map)
        self.input_names = [i.name for i in self.session.get_inputs()]
        self.num_robots = n = int(num_robots)
        self.builder = ObservationBuilder(self.spec, n)
        self.h = np.zeros((1, n, self.spec.gru_hidden_dim), dtype=np.float32) if "h" in self.input_names else None
        self.tau_dec_Nm = np.zeros((n, len(self.spec.q_default_rad)))  # held for the policy step
        self.a_aux = np.zeros_like(self.tau_dec_Nm)
        self.latent_clipped_steps = 0
        """Robot-steps whose latent exceeded the action clamp: the graph's decoders saw it unclamped."""
        self.last_outputs: dict[str, np.ndarray] = {}

    @property
    def psi(self) -> np.ndarray:
        """[N] the held gait (0 trot, 1 bound)."""
        return self.builder.gait.psi

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Robots in ``mask`` (default all) start an episode: fresh observation state, zero GRU state."""
        m = np.ones(self.num_robots, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        self.builder.reset(m)
        if self.h is not None:
            self.h[:, m] = 0.0

    def act(self, readings: Readings) -> None:
        """One 100 Hz step: observation, graph, gait schedule; holds ``tau_dec_Nm`` (the decoder of the
        held gait) and the clamped ``a_aux`` for the torque law until the next call."""
        inputs = self.builder.observe(readings)
        if self.h is not None:
            inputs["h"] = self.h
        missing = [k for k in self.input_names if k not in inputs]
        if missing:
            raise ValueError(f"the graph needs {missing}: give the matching readings (docs/deploy.md)")
        names = [o.name for o in self.session.get_outputs()]
        out = dict(zip(names, self.session.run(names, {k: inputs[k] for k in self.input_names})))
        self.last_outputs = out
        action = self.builder.record_action(out["action_mean"])
        raw_latent = out["action_mean"][:, ACTION["latent"]]
        self.latent_clipped_steps += int((np.abs(raw_latent) > self.spec.action_clip).any(axis=1).sum())
        if self.h is not None:
            self.h = out["h_next"]
        psi = self.builder.gait.psi.astype(np.int64)
        self.tau_dec_Nm = out["tau_dec_per_gait"][np.arange(self.num_robots), psi].astype(np.float64)
        self.a_aux = action[:, ACTION["aux"]]

    def torque(self, q_rad: np.ndarray, qd_rad_s: np.ndarray) -> np.ndarray:
        """The 400 Hz law [N, 12] [N m] at the joints' current angles and rates (within the motor envelope)."""
        return pd_torque(self.tau_dec_Nm, self.a_aux, np.asarray(q_rad), np.asarray(qd_rad_s), self.spec)
