"""Closed-form static stance torques: what holds the standing robot up.

Used as the feed-forward ``tau_dec`` of the standing check (the paper's kp = 80 N m/rad alone lets a
45 kg robot sag; in the method the decoders supply this feed-forward). HAA = 0 is assumed, as in
the standing keyframe.
"""

from __future__ import annotations

import numpy as np

from apt_warp.physics import GRAVITY_M_S2
from robots import LEGS, NUM_JOINTS, RobotSpec


def static_stance_torque(spec: RobotSpec, q_rad: np.ndarray | None = None) -> np.ndarray:
    """Joint torques [N m] (12,) that balance the robot's weight on its four feet.

    The weight is split front/hind by the lever rule about the centre of mass (the legs' mass sits
    behind the hips, so the hind feet carry more) and equally left/right. A joint must supply
    ``tau = -(r x F) . axis`` where r runs from the joint axis to the foot centre.
    """
    q = spec.q_default_rad if q_rad is None else np.asarray(q_rad, dtype=np.float64)
    x_front, x_hind = spec.hfe_pos_b_m[0, 0], spec.hfe_pos_b_m[2, 0]
    front_share = (spec.com_b_m[0] - x_hind) / (x_front - x_hind)
    weight = spec.total_mass_kg * GRAVITY_M_S2
    tau = np.zeros(NUM_JOINTS)
    for leg in range(len(LEGS)):
        fz = 0.5 * weight * (front_share if LEGS[leg].startswith("F") else 1.0 - front_share)
        hfe, kfe = q[3 * leg + 1], q[3 * leg + 2]
        knee_x = -spec.thigh_length_m * np.sin(hfe)
        foot_x = knee_x - spec.shank_length_m * np.sin(hfe + kfe)
        # HAA axis (x) sits at the hip; the leg plane is offset laterally by the hip-to-HFE distance.
        lateral_m = spec.hfe_pos_b_m[leg, 1] - spec.haa_pos_b_m[leg, 1]
        tau[3 * leg + 0] = -lateral_m * fz
        tau[3 * leg + 1] = foot_x * fz
        tau[3 * leg + 2] = (foot_x - knee_x) * fz
    return tau


def stance_aux_action(spec: RobotSpec, kp_Nm_per_rad: float, a_scale_rad: float) -> np.ndarray:
    """The auxiliary action (12,) whose PD target offset supplies :func:`static_stance_torque` at the
    default pose: ``kp * a_scale * a_aux = tau_stance``. With it and no other torque the robot stands
    (tests/test_stance_aux.py); with a_aux = 0 the paper's gains let it sag and fall."""
    return static_stance_torque(spec) / (kp_Nm_per_rad * a_scale_rad)
