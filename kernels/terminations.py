"""Episode terminations (SPEC 6, table S3 "termination"), one thread per world.

A world terminates on trunk or thigh contact (sensed force above ``contact_force_N`` or a part
below ``body_clearance_m`` above the terrain), roll or pitch beyond their limits, a joint beyond its
range by more than ``joint_limit_margin_rad``, or a base lower than ``min_base_height_m``. It is
*non-finite* (blown up) when a coordinate or velocity is NaN/inf or, still finite, a joint turns
faster than ``max_joint_speed_rad_s`` or the base moves faster than ``max_base_speed_m_s``; such a
world terminates too. Comparisons with NaN are false, as in torch.
"""

from __future__ import annotations

import warp as wp


@wp.struct
class TerminationLimits:
    contact_force_N: float
    body_clearance_m: float
    max_roll_rad: float
    max_pitch_rad: float
    joint_limit_margin_rad: float
    min_base_height_m: float
    max_joint_speed_rad_s: float
    max_base_speed_m_s: float


def termination_limits(cfg) -> TerminationLimits:
    """The Warp struct of a ``TerminationConfig``."""
    s = TerminationLimits()
    for name in TerminationLimits.vars:  # the struct's fields, named as in TerminationConfig
        setattr(s, name, float(getattr(cfg, name)))
    return s


@wp.kernel
def termination_kernel(
    lim: TerminationLimits,
    joint_q: wp.array2d(dtype=wp.float32),  # [N, 7 + J] base position, xyzw quaternion, joint angles [rad]
    joint_qd: wp.array2d(dtype=wp.float32),  # [N, 6 + J] base linear [m/s], angular [rad/s] (world), joint rates
    contact_force: wp.array2d(dtype=wp.vec3),  # [N, C] sensed contact force per shape [N]
    base_shape: int,  # column of the trunk in contact_force
    thigh_start: int,  # first thigh column; thigh_count columns follow
    thigh_count: int,
    body_clearance: wp.array2d(dtype=wp.float32),  # [N, P] trunk/thigh height above the terrain [m]
    roll: wp.array(dtype=wp.float32),  # [N] [rad]
    pitch: wp.array(dtype=wp.float32),  # [N] [rad]
    base_height: wp.array(dtype=wp.float32),  # [N] above the terrain [m]
    q_lower: wp.array(dtype=wp.float32),  # [J] [rad]
    q_upper: wp.array(dtype=wp.float32),  # [J] [rad]
    terminated: wp.array(dtype=wp.bool),  # [N] (output) any termination, non-finite included
    nonfinite: wp.array(dtype=wp.bool),  # [N] (output)
):
    w = wp.tid()
    nj = q_lower.shape[0]
    bad = bool(False)  # non-finite or blown up
    for k in range(joint_q.shape[1]):
        if not wp.isfinite(joint_q[w, k]):
            bad = True
    for k in range(joint_qd.shape[1]):
        if not wp.isfinite(joint_qd[w, k]):
            bad = True
    for j in range(nj):
        if wp.abs(joint_qd[w, 6 + j]) > lim.max_joint_speed_rad_s:
            bad = True
    if wp.length(wp.vec3(joint_qd[w, 0], joint_qd[w, 1], joint_qd[w, 2])) > lim.max_base_speed_m_s:
        bad = True

    done = bad
    if wp.length(contact_force[w, base_shape]) > lim.contact_force_N:
        done = True
    for k in range(thigh_count):
        if wp.length(contact_force[w, thigh_start + k]) > lim.contact_force_N:
            done = True
    for k in range(body_clearance.shape[1]):
        if body_clearance[w, k] < lim.body_clearance_m:
            done = True
    if wp.abs(roll[w]) > lim.max_roll_rad or wp.abs(pitch[w]) > lim.max_pitch_rad:
        done = True
    for j in range(nj):
        q = joint_q[w, 7 + j]
        if q < q_lower[j] - lim.joint_limit_margin_rad or q > q_upper[j] + lim.joint_limit_margin_rad:
            done = True
    if base_height[w] < lim.min_base_height_m:
        done = True
    terminated[w] = done
    nonfinite[w] = bad
