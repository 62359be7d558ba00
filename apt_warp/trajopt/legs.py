"""Sagittal 2-link legs: forward/inverse kinematics, Jacobians, foot paths and joint torques.

Conventions follow ``robots/hound.xml``: in the base frame the foot-sphere centre relative to the
HFE axis is ``p = -l1 (sin q1, cos q1) - l2 (sin(q1+q2), cos(q1+q2))`` in (x, z); q1 = HFE > 0
swings the thigh back, q2 = KFE < 0 folds the shank forward (knees point backwards). HAA = 0.

Torques. Stance: the leg is massless (as in the body model) and carries the ground reaction
force F on the foot: ``tau = -J^T F`` (the motors push the foot against the ground with -F).
Swing: planar recursive Newton-Euler of thigh and shank (MJCF masses, COM offsets, pitch
inertias, rotor armature) on the moving, pitching base, so the torques include gravity, the
leg's own inertia and the base acceleration; no ground force.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from apt_warp.physics import GRAVITY_M_S2


@dataclass(frozen=True)
class LegParams:
    thigh_m: float
    shank_m: float
    foot_radius_m: float
    hip_x_b_m: np.ndarray  # (4,) HFE x in the base frame [m]
    thigh_mass_kg: float
    thigh_com_m: float  # COM distance from HFE along the thigh [m]
    thigh_iyy_kgm2: float  # about the COM
    shank_mass_kg: float
    shank_com_m: float  # from KFE along the shank [m]
    shank_iyy_kgm2: float
    armature_kgm2: np.ndarray  # (2,) HFE, KFE
    q_lower_rad: np.ndarray  # (2,) HFE, KFE
    q_upper_rad: np.ndarray
    torque_limit_Nm: np.ndarray  # (2,)
    speed_limit_rad_s: np.ndarray  # (2,)

    @classmethod
    def from_robot(cls, spec) -> "LegParams":
        """Read the leg description from the RobotSpec and its MJCF (link inertials via MuJoCo)."""
        import mujoco

        m = mujoco.MjModel.from_xml_path(str(spec.mjcf_path))

        def link(name):
            b = m.body(name).id
            rot = np.zeros(9)
            mujoco.mju_quat2Mat(rot, m.body_iquat[b])
            rot = rot.reshape(3, 3)
            iyy = (rot @ np.diag(m.body_inertia[b]) @ rot.T)[1, 1]
            return float(m.body_mass[b]), float(-m.body_ipos[b][2]), float(iyy)

        tm, tc, ti = link("FL_thigh")
        sm, sc, si = link("FL_shank")
        hk = slice(1, 3)  # HFE, KFE of the first leg; all legs are equal
        return cls(
            thigh_m=spec.thigh_length_m, shank_m=spec.shank_length_m, foot_radius_m=spec.foot_radius_m,
            hip_x_b_m=np.asarray(spec.hfe_pos_b_m)[:, 0].copy(),
            thigh_mass_kg=tm, thigh_com_m=tc, thigh_iyy_kgm2=ti, shank_mass_kg=sm, shank_com_m=sc, shank_iyy_kgm2=si,
            armature_kgm2=np.asarray(spec.armature_kgm2)[hk].copy(), q_lower_rad=np.asarray(spec.q_lower_rad)[hk].copy(),
            q_upper_rad=np.asarray(spec.q_upper_rad)[hk].copy(), torque_limit_Nm=np.asarray(spec.torque_limit_Nm)[hk].copy(),
            speed_limit_rad_s=np.asarray(spec.speed_limit_rad_s)[hk].copy(),
        )


def fk(q1, q2, l1: float, l2: float):
    """Foot-sphere centre (px, pz) relative to the HFE axis in the base frame [m]."""
    return -l1 * np.sin(q1) - l2 * np.sin(q1 + q2), -l1 * np.cos(q1) - l2 * np.cos(q1 + q2)


def ik(px, pz, l1: float, l2: float):
    """(q1, q2) with the knee backwards (q2 < 0); NaN where the point is out of reach."""
    c2 = (px**2 + pz**2 - l1**2 - l2**2) / (2.0 * l1 * l2)
    q2 = -np.arccos(np.where(np.abs(c2) <= 1.0, c2, np.nan))
    phi = np.arctan2(-px, -pz)  # foot direction measured from -z towards -x
    q1 = phi - np.arctan2(l2 * np.sin(q2), l1 + l2 * np.cos(q2))
    return q1, q2


def jacobian(q1, q2, l1: float, l2: float) -> np.ndarray:
    """d(px, pz)/d(q1, q2), shape [..., 2, 2]."""
    c1, s1, c12, s12 = np.cos(q1), np.sin(q1), np.cos(q1 + q2), np.sin(q1 + q2)
    return np.stack(
        [np.stack([-l1 * c1 - l2 * c12, -l2 * c12], -1), np.stack([l1 * s1 + l2 * s12, l2 * s12], -1)], -2
    )


def solve2(J: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve J x = b for batches of 2x2 systems (closed form, no Python loop)."""
    det = J[..., 0, 0] * J[..., 1, 1] - J[..., 0, 1] * J[..., 1, 0]
    x0 = (J[..., 1, 1] * b[..., 0] - J[..., 0, 1] * b[..., 1]) / det
    x1 = (-J[..., 1, 0] * b[..., 0] + J[..., 0, 0] * b[..., 1]) / det
    return np.stack([x0, x1], -1)


def joint_motion(rel, rel_d, rel_dd, l1: float, l2: float):
    """Joint angles, rates and accelerations [..., 2] from the foot position relative to the hip
    in the base frame and its first two time derivatives (each [..., 2])."""
    q1, q2 = ik(rel[..., 0], rel[..., 1], l1, l2)
    J = jacobian(q1, q2, l1, l2)
    qd = solve2(J, rel_d)
    w1, w12 = qd[..., 0], qd[..., 0] + qd[..., 1]
    jdqd = np.stack(
        [l1 * np.sin(q1) * w1**2 + l2 * np.sin(q1 + q2) * w12**2, l1 * np.cos(q1) * w1**2 + l2 * np.cos(q1 + q2) * w12**2], -1
    )
    qdd = solve2(J, rel_dd - jdqd)
    return np.stack([q1, q2], -1), qd, qdd, J


def stance_torque(J: np.ndarray, grf_b: np.ndarray) -> np.ndarray:
    """tau = -J^T F for the ground reaction force F on the foot in the base frame [N m]."""
    return -np.einsum("...ij,...i->...j", J, grf_b)


def _cross(a, b):
    """y component of a x b for (x, z) vectors [..., 2]."""
    return a[..., 1] * b[..., 0] - a[..., 0] * b[..., 1]


def swing_torque(leg: LegParams, theta, theta_d, theta_dd, hip_acc_w, q, qd, qdd, gravity_mps2: float = GRAVITY_M_S2):
    """Newton-Euler joint torques [..., 2] of a leg in the air on a moving base.

    theta* are the base pitch, rate, acceleration [...]; hip_acc_w [..., 2] is the world (x, z)
    acceleration of the HFE axis; q, qd, qdd [..., 2] the joint motion.
    """
    phi1, phi2 = theta + q[..., 0], theta + q[..., 0] + q[..., 1]
    w1, w2 = theta_d + qd[..., 0], theta_d + qd[..., 0] + qd[..., 1]
    a1, a2 = theta_dd + qdd[..., 0], theta_dd + qdd[..., 0] + qdd[..., 1]

    def u(phi):
        return np.stack([-np.sin(phi), -np.cos(phi)], -1)

    def du(phi):
        return np.stack([-np.cos(phi), np.sin(phi)], -1)

    u1, u2, du1, du2 = u(phi1), u(phi2), du(phi1), du(phi2)

    def point_acc(base, c, alpha, omega, uu, duu):
        return base + c * (alpha[..., None] * duu - (omega**2)[..., None] * uu)

    g = np.array([0.0, -gravity_mps2])
    acc_c1 = point_acc(hip_acc_w, leg.thigh_com_m, a1, w1, u1, du1)
    acc_k = point_acc(hip_acc_w, leg.thigh_m, a1, w1, u1, du1)
    acc_c2 = point_acc(acc_k, leg.shank_com_m, a2, w2, u2, du2)
    f_k = leg.shank_mass_kg * (acc_c2 - g)  # force of the thigh on the shank at the knee
    tau2 = leg.shank_iyy_kgm2 * a2 + _cross(leg.shank_com_m * u2, f_k)
    tau1 = (leg.thigh_iyy_kgm2 * a1 + tau2 + _cross(leg.thigh_com_m * u1, leg.thigh_mass_kg * (acc_c1 - g))
            + _cross(leg.thigh_m * u1, f_k))
    return np.stack([tau1, tau2], -1) + leg.armature_kgm2 * qdd


def swing_profile(s, c: float = 30.0):
    """Forward swing profile f(s) = 10 s^3 - 15 s^4 + 6 s^5 + c s^3 (1-s)^3 (1-2s) and its first two
    derivatives per unit s: f(0) = 0, f(1) = 1, zero rate and acceleration at both ends (so joint
    torques do not jump at lift-off and touchdown), point-symmetric, monotone for c <= 60.

    A foot that leaves the ground at rest keeps falling behind the moving hip until it is faster
    than the body; the lift-off jerk f^(3)(0) = 60 + 6c sets how far. At swing/cycle = 0.55 the
    overshoot is 5.6 % of a stride for c = 0 (minimum jerk) and 3.0 % for c = 30 (the default),
    and the peak foot speed drops from 1.88 to 1.45 stride/swing."""
    a, b = s * (1.0 - s), 1.0 - 2.0 * s  # a' = b, b' = -2
    f = s**3 * (10.0 - 15.0 * s + 6.0 * s**2) + c * a**3 * b
    fd = 30.0 * a**2 + c * (3.0 * a**2 * b**2 - 2.0 * a**3)
    fdd = 60.0 * a * b + c * (6.0 * a * b**3 - 18.0 * a**2 * b)
    return f, fd, fdd


def swing_overshoot(period_s, swing_s, c: float = 30.0, iterations: int = 6):
    """How far [s of hip travel] the swing foot falls behind its lift-off point relative to a hip
    moving at constant speed: max over s of (swing s - period f(s)); times the speed it is [m].

    The maximum is where the foot first moves as fast as the hip, f'(s) = swing / period; Newton's
    method from below on that equation (f' is convex there) finds it in a few steps."""
    rho = np.asarray(swing_s, dtype=np.float64) / np.asarray(period_s, dtype=np.float64)
    s = np.sqrt(rho / (30.0 + 3.0 * c)) * 0.5  # below the root: f'(s) ~ (30 + 3c) s^2 near 0
    for _ in range(iterations):
        _, fd, fdd = swing_profile(s, c)
        s = np.clip(s - (fd - rho) / np.where(fdd > 0, fdd, 1.0), 0.0, 0.5)
    f = swing_profile(s, c)[0]
    return np.maximum(swing_s * s - period_s * f, 0.0)


def clearance(s, power: int = 3):
    """Swing lift profile (4 s (1-s))^power: peak 1 at s = 1/2, zero rate at the ends; power 2 lifts
    off faster than power 3 (which also has zero acceleration at the ends)."""
    a, b = 4.0 * s * (1.0 - s), 4.0 * (1.0 - 2.0 * s)  # a and da/ds; d2a/ds2 = -8
    k = power
    return a**k, k * a ** (k - 1) * b, k * (k - 1) * a ** max(k - 2, 0) * b**2 - 8.0 * k * a ** (k - 1)
