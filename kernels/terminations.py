"""Episode terminations (SPEC 6, table S3 "termination"), one thread per world.

A world terminates on trunk or thigh contact (sensed force above ``contact_force_N`` or a part
below ``body_clearance_m`` above the terrain), roll or pitch beyond their limits, a joint beyond its
range by more than ``joint_limit_margin_rad``, or a base lower than ``min_base_height_m``. It is
*non-finite* (blown up) when a coordinate or velocity is NaN/inf or, still finite, a joint turns
faster than ``max_joint_speed_rad_s`` or the base moves faster than ``max_base_speed_m_s``; such a
world terminates too. Comparisons with NaN are false, as in torch.

``reason`` gets every rule that fired as a bit mask (bit k: ``TERMINATION_REASONS[k]``), so the env
can log why episodes end; several rules often fire together (a robot that falls over tilts and
touches the ground with its trunk). ``limit_joint`` and ``clearance_part`` name the joint and the body
part (trunk, a thigh, a shank: ``kernels.body_clearance`` column order) that went furthest past their
rule, so an evaluation can say which leg part hits the obstacles.
"""

from __future__ import annotations

import warp as wp

from kernels.body_clearance import PART_KINDS

TERMINATION_REASONS = ("nonfinite", "trunk_contact", "thigh_contact", "body_clearance", "roll_pitch", "joint_limit",
                       "low_base")
"""The rules of ``termination_kernel`` in the order of their bits in its ``reason`` output."""
EPISODE_ENDS = ("time_out", *TERMINATION_REASONS)
"""Why an episode can end: by time-out or by each rule."""
EPISODE_END_KEYS = tuple(f"Termination/{name}" for name in EPISODE_ENDS)
"""The env's log names for why episodes end: the share of the episodes ended at the latest step that
ended that way (several rules often fire together: the shares can sum past 1)."""
CLEARANCE_ENDS = tuple(f"clearance_{kind}" for kind in PART_KINDS)
"""Leg-collision endings (``body_clearance``) by the kind of part deepest below the limit."""
CLEARANCE_END_KEYS = tuple(f"Termination/{name}" for name in CLEARANCE_ENDS)


def _bit(name: str) -> int:
    return wp.constant(1 << TERMINATION_REASONS.index(name))


_NONFINITE, _TRUNK, _THIGH = _bit("nonfinite"), _bit("trunk_contact"), _bit("thigh_contact")
_CLEARANCE, _TILT, _JOINT, _LOW = _bit("body_clearance"), _bit("roll_pitch"), _bit("joint_limit"), _bit("low_base")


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
    reason: wp.array(dtype=wp.int32),  # [N] (output) bit mask of the rules that fired (TERMINATION_REASONS)
    limit_joint: wp.array(dtype=wp.int32),  # [N] (output) the joint furthest beyond its range, -1 if none is
    clearance_part: wp.array(dtype=wp.int32),  # [N] (output) the body_clearance column deepest below its limit, -1 if none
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

    why = int(0)
    if bad:
        why = why | _NONFINITE
    if wp.length(contact_force[w, base_shape]) > lim.contact_force_N:
        why = why | _TRUNK
    for k in range(thigh_count):
        if wp.length(contact_force[w, thigh_start + k]) > lim.contact_force_N:
            why = why | _THIGH
    deepest = int(-1)
    deepest_under = float(0.0)
    for k in range(body_clearance.shape[1]):
        under = lim.body_clearance_m - body_clearance[w, k]
        if under > 0.0:
            why = why | _CLEARANCE
            if under > deepest_under:
                deepest = k
                deepest_under = under
    if wp.abs(roll[w]) > lim.max_roll_rad or wp.abs(pitch[w]) > lim.max_pitch_rad:
        why = why | _TILT
    worst = int(-1)
    worst_over = float(0.0)
    for j in range(nj):
        q = joint_q[w, 7 + j]
        over = wp.max(q_lower[j] - q, q - q_upper[j]) - lim.joint_limit_margin_rad
        if over > 0.0:
            why = why | _JOINT
            if over > worst_over:
                worst = j
                worst_over = over
    if base_height[w] < lim.min_base_height_m:
        why = why | _LOW
    done = why != 0
    terminated[w] = done
    nonfinite[w] = bad
    reason[w] = why
    limit_joint[w] = worst
    clearance_part[w] = deepest
