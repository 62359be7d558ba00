"""The batched PD torque kernel against a numpy transcription of SPEC section 3."""

import numpy as np
import warp as wp

from apt_warp.warp_init import init_warp
from kernels.pd_torque import pd_torque_kernel

N, J, COORDS, DOFS = 7, 12, 19, 18


def _numpy_reference(tau_dec, a_aux, q, qd, q_default, tau_max, kp, kd, a_scale):
    tau = tau_dec + kp * (q_default - q + a_scale * a_aux) - kd * qd
    return np.clip(tau, -tau_max, tau_max)


def test_pd_kernel_matches_numpy_including_clipping():
    init_warp()
    rng = np.random.default_rng(3)
    tau_dec = rng.normal(0, 60, (N, J)).astype(np.float32)
    a_aux = rng.normal(0, 2, (N, J)).astype(np.float32)
    joint_q = rng.normal(0, 1, N * COORDS).astype(np.float32)
    joint_qd = rng.normal(0, 10, N * DOFS).astype(np.float32)
    q_default = rng.normal(0, 0.5, J).astype(np.float32)
    tau_max = np.tile([160.0, 160.0, 240.0], 4).astype(np.float32)
    kp, kd, a_scale = 80.0, 2.0, 0.2

    joint_f = wp.zeros(N * DOFS, dtype=wp.float32, device="cpu")
    tau_out = wp.zeros((N, J), dtype=wp.float32, device="cpu")
    wp.launch(
        pd_torque_kernel,
        dim=(N, J),
        inputs=[wp.array(tau_dec), wp.array(a_aux), wp.array(joint_q), wp.array(joint_qd), wp.array(q_default),
                wp.array(tau_max), kp, kd, a_scale, COORDS, 7, DOFS, 6],
        outputs=[joint_f, tau_out],
        device="cpu",
    )
    q = joint_q.reshape(N, COORDS)[:, 7:]
    qd = joint_qd.reshape(N, DOFS)[:, 6:]
    expected = _numpy_reference(tau_dec, a_aux, q, qd, q_default, tau_max, kp, kd, a_scale)
    assert (np.abs(expected) >= tau_max).any(), "inputs should exercise the torque clamp"
    np.testing.assert_allclose(tau_out.numpy(), expected, rtol=1e-5, atol=1e-4)
    f = joint_f.numpy().reshape(N, DOFS)
    np.testing.assert_allclose(f[:, 6:], expected, rtol=1e-5, atol=1e-4)
    assert np.all(f[:, :6] == 0.0), "the free-joint (base) dofs must get no torque"
