"""The 400 Hz joint torque law of the exported policy (SPEC 3) within the motors' torque-speed
envelope; numpy twin of kernels/pd_torque.py (tests/test_deploy_parity.py pins them equal)."""

from __future__ import annotations

import numpy as np


def speed_limited_torque(tau_Nm, qd_rad_s, tau_max_Nm, corner_rad_s, no_load_rad_s) -> np.ndarray:
    """``tau`` clipped to +-tau_max and, where it drives the joint along its motion (tau qd > 0),
    to ``tau_max (w_0 - |qd|) / (w_0 - w_c)`` above the corner speed w_c (0 beyond the no-load speed
    w_0); a torque braking the motion keeps the peak. Infinite corners: the plain peak clip."""
    s = np.abs(qd_rad_s)
    with np.errstate(invalid="ignore"):  # inf corner: the fall-off branch is never taken
        fall = tau_max_Nm * np.maximum(no_load_rad_s - s, 0.0) / (no_load_rad_s - corner_rad_s)
    drive = np.where(s > corner_rad_s, fall, tau_max_Nm)
    hi = np.where(qd_rad_s > 0.0, drive, tau_max_Nm)
    lo = np.where(qd_rad_s < 0.0, -drive, -tau_max_Nm)
    return np.clip(tau_Nm, lo, hi)


def pd_torque(tau_dec_Nm, a_aux, q_rad, qd_rad_s, spec) -> np.ndarray:
    """``tau_dec + kp (q_default - q + a_scale a_aux) - kd qd`` [N, 12] [N m] within the envelope of
    ``spec`` (a :class:`~apt_warp.deploy.spec.PolicySpec`); ``a_aux`` is the clamped aux action."""
    tau = tau_dec_Nm + spec.kp_Nm_per_rad * (spec.q_default_rad - q_rad + spec.a_scale_rad * a_aux) \
        - spec.kd_Nms_per_rad * qd_rad_s
    return speed_limited_torque(tau, qd_rad_s, spec.torque_limit_Nm, spec.corner_speed_rad_s, spec.no_load_speed_rad_s)
