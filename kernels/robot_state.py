"""Derived robot state after each policy step, one thread per world.

Reads Newton's free-joint coordinates (position, xyzw quaternion; world-frame linear and angular
velocity) and body poses, and writes the quantities observations and rewards use: base velocities
in the body frame, projected gravity and foot-sphere centres in the world frame.
"""

from __future__ import annotations

import warp as wp

from kernels.height_samples import yaw_of


@wp.kernel
def base_state_kernel(
    joint_q: wp.array(dtype=wp.float32),  # flat [N * coord_stride]
    joint_qd: wp.array(dtype=wp.float32),  # flat [N * dof_stride]
    body_q: wp.array(dtype=wp.transform),  # flat [N * bodies_per_world]
    coord_stride: int,
    dof_stride: int,
    bodies_per_world: int,
    foot_body: wp.array(dtype=wp.int32),  # [4] body index of each foot's link within a world
    foot_offset: wp.vec3,  # foot-sphere centre in that link's frame [m]
    base_pos_w: wp.array(dtype=wp.vec3),  # [N] [m] (output, contiguous copy for the sensors)
    base_quat_w: wp.array(dtype=wp.quat),  # [N] xyzw (output)
    base_lin_vel_b: wp.array(dtype=wp.vec3),  # [N] [m/s] (output)
    base_ang_vel_b: wp.array(dtype=wp.vec3),  # [N] [rad/s] (output)
    projected_gravity_b: wp.array(dtype=wp.vec3),  # [N] unit vector (output)
    foot_pos_w: wp.array2d(dtype=wp.vec3),  # [N, 4] [m] (output)
):
    w = wp.tid()
    c = w * coord_stride
    d = w * dof_stride
    rot = wp.quat(joint_q[c + 3], joint_q[c + 4], joint_q[c + 5], joint_q[c + 6])
    v_w = wp.vec3(joint_qd[d + 0], joint_qd[d + 1], joint_qd[d + 2])
    w_w = wp.vec3(joint_qd[d + 3], joint_qd[d + 4], joint_qd[d + 5])
    base_pos_w[w] = wp.vec3(joint_q[c + 0], joint_q[c + 1], joint_q[c + 2])
    base_quat_w[w] = rot
    base_lin_vel_b[w] = wp.quat_rotate_inv(rot, v_w)
    base_ang_vel_b[w] = wp.quat_rotate_inv(rot, w_w)
    projected_gravity_b[w] = wp.quat_rotate_inv(rot, wp.vec3(0.0, 0.0, -1.0))
    for f in range(4):
        tf = body_q[w * bodies_per_world + foot_body[f]]
        foot_pos_w[w, f] = wp.transform_point(tf, foot_offset)


@wp.kernel
def or_into_kernel(src: wp.array(dtype=wp.int32), dst: wp.array(dtype=wp.int32)):
    """dst[w] |= src[w]: collects the solver's per-substep overflow bitmask over a policy step."""
    w = wp.tid()
    dst[w] = dst[w] | src[w]


@wp.kernel
def roll_pitch_yaw_kernel(
    base_quat_w: wp.array(dtype=wp.quat),  # [N] xyzw
    roll: wp.array(dtype=wp.float32),  # [N] [rad] (output)
    pitch: wp.array(dtype=wp.float32),  # [N] [rad] (output)
    yaw: wp.array(dtype=wp.float32),  # [N] [rad] (output)
):
    """Z-Y-X Euler angles of the base (yaw about world z, then pitch, then roll)."""
    w = wp.tid()
    q = base_quat_w[w]
    x, y, z, s = q[0], q[1], q[2], q[3]
    roll[w] = wp.atan2(2.0 * (s * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch[w] = wp.asin(wp.clamp(2.0 * (s * y - z * x), -1.0, 1.0))
    yaw[w] = yaw_of(q)
