"""Batched APT control law (SPEC section 3), one thread per (world, joint).

    tau = clip(tau_dec + kp * (q_default - q + a_scale * a_aux) - kd * qd, -tau_max, tau_max)

Evaluated at every physics substep with the latest q, qd while ``tau_dec`` and ``a_aux`` are held
for the whole policy step. The result is written straight into Newton's ``control.joint_f``
(SolverMuJoCo copies it to ``qfrc_applied`` and does not clamp it, so the clamp lives here).
"""

from __future__ import annotations

import warp as wp


@wp.func
def pd_law(tau_dec: float, a_aux: float, q: float, qd: float, q_default: float,
           kp: float, kd: float, a_scale: float, tau_max: float) -> float:
    """Feed-forward decoder torque plus PD around the shifted target, clipped [N m]."""
    tau = tau_dec + kp * (q_default - q + a_scale * a_aux) - kd * qd
    return wp.clamp(tau, -tau_max, tau_max)


@wp.kernel
def pd_torque_kernel(
    tau_dec: wp.array2d(dtype=wp.float32),  # [N, 12] decoder torque [N m]
    a_aux: wp.array2d(dtype=wp.float32),  # [N, 12] auxiliary action (unitless)
    joint_q: wp.array(dtype=wp.float32),  # Newton state, flat [N * coord_stride]
    joint_qd: wp.array(dtype=wp.float32),  # Newton state, flat [N * dof_stride]
    q_default: wp.array(dtype=wp.float32),  # [12] [rad]
    tau_max: wp.array(dtype=wp.float32),  # [12] [N m]
    kp: float,  # [N m / rad]
    kd: float,  # [N m s / rad]
    a_scale: float,  # [rad] per unit of a_aux
    coord_stride: int,
    coord_offset: int,
    dof_stride: int,
    dof_offset: int,
    joint_f: wp.array(dtype=wp.float32),  # Newton control, flat [N * dof_stride] (output)
    tau_out: wp.array2d(dtype=wp.float32),  # [N, 12] applied torque [N m] (output)
):
    world, j = wp.tid()
    q = joint_q[world * coord_stride + coord_offset + j]
    qd = joint_qd[world * dof_stride + dof_offset + j]
    tau = pd_law(tau_dec[world, j], a_aux[world, j], q, qd, q_default[j], kp, kd, a_scale, tau_max[j])
    joint_f[world * dof_stride + dof_offset + j] = tau
    tau_out[world, j] = tau
