"""From a solved body trajectory to feet, joints and torques at arbitrary times of the cycle.

Foot paths (world, foot-sphere centre): in stance the foot rests at its contact point (sphere
centre one radius above it); in swing it moves from the lift-off point to the next touchdown
point, one stride ``v T`` ahead, with :func:`~apt_warp.trajopt.legs.swing_profile` in x (zero world velocity at both ends) and a ``64 s^3 (1-s)^3``
clearance bump in z, so positions and velocities are continuous at contact changes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from apt_warp.trajopt.legs import LegParams, clearance, joint_motion, swing_profile, stance_torque, swing_torque
from apt_warp.trajopt.srb import BodyBatch


@dataclass
class Motion:
    """Everything at times t [N, K]; legs on axis 2 (FL, FR, HL, HR), (x, z) or (HFE, KFE) last."""

    t: np.ndarray
    com_pos: np.ndarray  # [N, K, 3] COM x [m], z [m], pitch theta [rad]
    com_vel: np.ndarray  # [N, K, 3] world xd, zd [m/s], thd [rad/s]
    com_acc: np.ndarray  # [N, K, 3]
    base_pos: np.ndarray  # [N, K, 3] base origin x, z [m] and theta [rad]
    base_vel: np.ndarray  # [N, K, 3] base origin world velocity [m/s] and thd [rad/s]
    contact: np.ndarray  # [N, K, 4] bool
    grf: np.ndarray  # [N, K, 4, 2] ground reaction force on the foot, world (Fx, Fz) [N]
    foot_pos: np.ndarray  # [N, K, 4, 2] foot-sphere centre, world [m]
    foot_vel: np.ndarray  # [N, K, 4, 2] [m/s]
    foot_rel_b: np.ndarray  # [N, K, 4, 2] foot centre relative to the HFE axis, base frame [m]
    foot_rel_b_vel: np.ndarray  # its time derivative [m/s]
    q: np.ndarray  # [N, K, 4, 2] [rad]
    qd: np.ndarray  # [rad/s]
    qdd: np.ndarray  # [rad/s^2]
    tau: np.ndarray  # [N, K, 4, 2] [N m]


def foot_paths(body: BodyBatch, t: np.ndarray, swing_height_m: float, foot_radius_m: float, profile_c: float,
               lift_power: int):
    """World foot-sphere centre position, velocity, acceleration [N, K, 4, 2] and contact [N, K, 4]."""
    T = body.period[:, None, None]
    td = np.asarray(body.phase)[None, None, :] * T
    since = t[:, :, None] - td
    cycles = np.floor(since / T)
    tl = since - cycles * T  # time since this leg's last touchdown, in [0, T)
    stride = (body.speed[:, None, None] * T)
    base = body.foot_x()[:, None, :] + cycles * stride  # contact point of the last stance
    contact = tl < body.stance[:, None, None]
    sw = body.swing[:, None, None]
    s = np.clip((tl - body.stance[:, None, None]) / sw, 0.0, 1.0)
    mx, mxd, mxdd = swing_profile(s, profile_c)
    cz, czd, czdd = clearance(s, lift_power)
    air = ~contact
    px = base + np.where(air, stride * mx, 0.0)
    pz = foot_radius_m + np.where(air, swing_height_m * cz, 0.0)
    vx = np.where(air, stride * mxd / sw, 0.0)
    vz = np.where(air, swing_height_m * czd / sw, 0.0)
    ax = np.where(air, stride * mxdd / sw**2, 0.0)
    az = np.where(air, swing_height_m * czdd / sw**2, 0.0)
    st = lambda a, b: np.stack([a, b], -1)  # noqa: E731
    return st(px, pz), st(vx, vz), st(ax, az), contact


def _rot_t(theta, v):
    """R(theta)^T v for pitch theta about +y, (x, z) components: base-frame coordinates of v."""
    c, s = np.cos(theta)[..., None], np.sin(theta)[..., None]
    return np.stack([c[..., 0] * v[..., 0] - s[..., 0] * v[..., 1], s[..., 0] * v[..., 0] + c[..., 0] * v[..., 1]], -1)


def _j2(v):
    """[[0, -1], [1, 0]] v: d(R^T)/dtheta R."""
    return np.stack([-v[..., 1], v[..., 0]], -1)


def evaluate(body: BodyBatch, u: np.ndarray, t: np.ndarray, leg: LegParams, swing_height_m: float,
             profile_c: float, lift_power: int) -> Motion:
    """The whole motion of N solved trajectories (decision variables u [N, 3]) at times t [N, K]."""
    m, g = body.params.mass_kg, body.params.gravity_mps2
    zd0, th0, thd0 = u[:, 0:1], u[:, 1:2], u[:, 2:3]
    th_f, om_f = body.pitch(t, u[:, 0])
    theta, theta_d = th0 + thd0 * t + th_f, thd0 + om_f
    x, xd = body.x(t), body.xd(t)
    z = body.z_a(t) + zd0 * (t - 0.5 * body.period[:, None])
    zd = zd0 + body.zd_a(t)
    fz, fx = body.leg_forces(t)  # [N, K, 4]
    foot, foot_v, foot_a, contact = foot_paths(body, t, swing_height_m, leg.foot_radius_m, profile_c, lift_power)
    grf = np.stack([fx, fz], -1)
    xdd, zdd = fx.sum(-1) / m, fz.sum(-1) / m - g
    # pitch torque about the COM from the stance contact points (sphere bottom on the ground)
    cx = foot[..., 0]
    tau_pitch = (-z[..., None] * fx - (cx - x[..., None]) * fz).sum(-1)
    theta_dd = tau_pitch / body.params.pitch_inertia_kgm2
    com = np.stack([x, z], -1)[:, :, None, :]
    com_v = np.stack([xd, zd], -1)[:, :, None, :]
    com_a = np.stack([xdd, zdd], -1)[:, :, None, :]
    th, thd, thdd = theta[..., None], theta_d[..., None], theta_dd[..., None]
    w, wd, wdd = foot - com, foot_v - com_v, foot_a - com_a
    bp = body.params
    hip_b = np.stack([bp.hip_x_b_m, bp.hip_z_b_m], -1)  # [4, 2] relative to the COM
    bw, bwd, bwdd = _rot_t(th, w), _rot_t(th, wd), _rot_t(th, wdd)
    rel = bw - hip_b
    rel_d = bwd + thd[..., None] * _j2(bw)
    rel_dd = bwdd + 2.0 * thd[..., None] * _j2(bwd) + thdd[..., None] * _j2(bw) - (thd**2)[..., None] * bw
    q, qd, qdd, J = joint_motion(rel, rel_d, rel_dd, leg.thigh_m, leg.shank_m)
    # hip world acceleration: p_h = p_c + R(th) (Lx, Lz), R(th) (a, b) = (c a + s b, -s a + c b)
    lx, lz = bp.hip_x_b_m[None, None, :], bp.hip_z_b_m[None, None, :]
    c, s = np.cos(th), np.sin(th)
    d1 = np.stack([-s * lx + c * lz, -c * lx - s * lz], -1)  # dR/dth (L)
    hip_acc = com_a + thdd[..., None] * d1 - (thd**2)[..., None] * np.stack([c * lx + s * lz, -s * lx + c * lz], -1)
    tau_air = swing_torque(leg, th, thd, thdd, hip_acc, q, qd, qdd, g)
    tau_st = stance_torque(J, _rot_t(th, grf))
    tau = np.where(contact[..., None], tau_st, tau_air)
    # base origin = COM - R(th) com_b; its velocity adds - thd dR/dth com_b
    cbx, cbz = bp.com_b_m
    ct, st = np.cos(theta), np.sin(theta)
    bx, bz = x - (ct * cbx + st * cbz), z - (-st * cbx + ct * cbz)
    bxd, bzd = xd - theta_d * (-st * cbx + ct * cbz), zd - theta_d * (-ct * cbx - st * cbz)
    return Motion(
        t=t, com_pos=np.stack([x, z, theta], -1), com_vel=np.stack([xd, zd, theta_d], -1),
        com_acc=np.stack([xdd, zdd, theta_dd], -1), base_pos=np.stack([bx, bz, theta], -1),
        base_vel=np.stack([bxd, bzd, theta_d], -1), contact=contact, grf=grf, foot_pos=foot, foot_vel=foot_v,
        foot_rel_b=rel, foot_rel_b_vel=rel_d, q=q, qd=qd, qdd=qdd, tau=tau,
    )
