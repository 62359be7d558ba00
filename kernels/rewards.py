"""Every reward term of table S3 as a ``@wp.func`` named after its row, fused in one kernel.

One thread per world writes the unweighted value of every term into ``terms[world, k]`` in the
order of :data:`REWARD_TERMS`; weights, the iteration schedules of the gait terms and the policy
``dt`` multiply outside (apt_warp/env). Symbols follow table S2: ``c`` contact indicator, ``h`` foot
height [m], ``v_f`` foot velocity [m/s], ``T_a``/``T_s`` current air/stance time [s], ``psi``
selected gait (0 trot, 1 bound).
"""

from __future__ import annotations

import warp as wp

# (name, S3 weight). Order = column order of the kernel output.
REWARD_TERMS: tuple[tuple[str, float], ...] = (
    ("lin_vel_tracking", 1.5),
    ("ang_vel_tracking", 0.5),
    ("latent_action_smoothness", -0.01),
    ("aux_action_smoothness", -0.01),
    ("aux_action_scale", -0.007),
    ("joint_torque", -1.0e-7),
    ("joint_acceleration", -1.0e-5),
    ("termination", -1.5),
    ("gait_diversity", -15.0),
    ("gait_change", -0.15),
    ("foot_clearance", -1.3),
    ("foot_brushing", -0.5),
    ("foot_airtime", 0.1),
    ("nominal_configuration", -0.005),
    ("foot_collision", -5.0),
    ("foot_contact_velocity", -0.2),
    ("roll_angle_limit", -0.04),
    ("body_shaking", -0.4),
    ("simultaneous_contact", -0.25),
)
NUM_REWARD_TERMS = len(REWARD_TERMS)
TERM_INDEX = {name: k for k, (name, _) in enumerate(REWARD_TERMS)}

# the kernel's output columns, by name (order of REWARD_TERMS)
_LIN_VEL_TRACKING = wp.constant(TERM_INDEX["lin_vel_tracking"])
_ANG_VEL_TRACKING = wp.constant(TERM_INDEX["ang_vel_tracking"])
_LATENT_ACTION_SMOOTHNESS = wp.constant(TERM_INDEX["latent_action_smoothness"])
_AUX_ACTION_SMOOTHNESS = wp.constant(TERM_INDEX["aux_action_smoothness"])
_AUX_ACTION_SCALE = wp.constant(TERM_INDEX["aux_action_scale"])
_JOINT_TORQUE = wp.constant(TERM_INDEX["joint_torque"])
_JOINT_ACCELERATION = wp.constant(TERM_INDEX["joint_acceleration"])
_TERMINATION = wp.constant(TERM_INDEX["termination"])
_GAIT_DIVERSITY = wp.constant(TERM_INDEX["gait_diversity"])
_GAIT_CHANGE = wp.constant(TERM_INDEX["gait_change"])
_FOOT_CLEARANCE = wp.constant(TERM_INDEX["foot_clearance"])
_FOOT_BRUSHING = wp.constant(TERM_INDEX["foot_brushing"])
_FOOT_AIRTIME = wp.constant(TERM_INDEX["foot_airtime"])
_NOMINAL_CONFIGURATION = wp.constant(TERM_INDEX["nominal_configuration"])
_FOOT_COLLISION = wp.constant(TERM_INDEX["foot_collision"])
_FOOT_CONTACT_VELOCITY = wp.constant(TERM_INDEX["foot_contact_velocity"])
_ROLL_ANGLE_LIMIT = wp.constant(TERM_INDEX["roll_angle_limit"])
_BODY_SHAKING = wp.constant(TERM_INDEX["body_shaking"])
_SIMULTANEOUS_CONTACT = wp.constant(TERM_INDEX["simultaneous_contact"])
SCHEDULED_TERMS = ("termination", "gait_diversity", "gait_change")
"""Negative terms outside the penalty curriculum: the termination penalty and the gait terms with
their own S3 iteration schedules."""

TRACKING_SIGMA = 0.25  # S3 tracking kernels exp(-e^2 / 0.25)
FOOT_CLEARANCE_TARGET_M = 0.25
FOOT_COLLISION_FORCE_N = 1.0
FOOT_COLLISION_HEIGHT_M = 0.05
AIRTIME_CAP_S = 0.25
AIRTIME_WINDOW_S = 0.3
ROLL_LIMIT_RAD = 0.7853981633974483  # pi / 4
GAIT_SHORT_BUFFER = 5  # T_psi^s: 5 switch instants (2.5 s)


@wp.func
def lin_vel_tracking(cmd: wp.vec3, v_avg: wp.vec3) -> float:
    ex = cmd[0] - v_avg[0]
    ey = cmd[1] - v_avg[1]
    e2 = ex * ex + ey * ey
    if cmd[0] > 0.1:  # relative error at speed: the same reward at 1 and 7 m/s for the same ratio
        e2 = e2 / (cmd[0] * cmd[0])
    return wp.exp(-e2 / TRACKING_SIGMA)


@wp.func
def ang_vel_tracking(cmd: wp.vec3, v_avg: wp.vec3) -> float:
    e = cmd[2] - v_avg[2]
    return wp.exp(-e * e / TRACKING_SIGMA)


@wp.func
def smoothness(a: wp.array3d(dtype=wp.float32), w: int, second_order_weight: float) -> float:
    """||a_t - a_t-1||^2 + c ||a_t - 2 a_t-1 + a_t-2||^2 over history slots 0 (t), 1, 2."""
    s = float(0.0)
    for j in range(a.shape[2]):
        d1 = a[w, 0, j] - a[w, 1, j]
        d2 = a[w, 0, j] - 2.0 * a[w, 1, j] + a[w, 2, j]
        s += d1 * d1 + second_order_weight * d2 * d2
    return s


@wp.func
def gait_diversity(psi_hist: wp.array2d(dtype=wp.float32), count: float, w: int) -> float:
    """(psi_bar - 0.5)^2, psi_bar the mean of the newest ``count`` entries of the long buffer T_psi^l
    (all of them where count is 0 or beyond the buffer)."""
    n = psi_hist.shape[1]
    used = int(count)
    if used < 1 or used > n:
        used = n
    m = float(0.0)
    for k in range(n - used, n):
        m += psi_hist[w, k]
    m = m / float(used)
    return (m - 0.5) * (m - 0.5)


@wp.func
def gait_change(psi_hist: wp.array2d(dtype=wp.float32), w: int) -> float:
    """Sum of (psi_t+1 - psi_t)^2 over the short buffer (the newest T_psi^s transitions)."""
    n = psi_hist.shape[1]
    s = float(0.0)
    for k in range(n - GAIT_SHORT_BUFFER, n):
        d = psi_hist[w, k] - psi_hist[w, k - 1]
        s += d * d
    return s


@wp.kernel
def reward_terms_kernel(
    cmd: wp.array(dtype=wp.vec3),  # (vx, vy, yaw rate) command, base frame
    v_avg: wp.array(dtype=wp.vec3),  # averaged (vx, vy, yaw rate), base frame
    lin_vel_b: wp.array(dtype=wp.vec3),
    ang_vel_b: wp.array(dtype=wp.vec3),
    latent_hist: wp.array3d(dtype=wp.float32),  # [N, 3, 16] slots t, t-1, t-2
    aux_hist: wp.array3d(dtype=wp.float32),  # [N, 3, 12]
    torque: wp.array2d(dtype=wp.float32),  # [N, 12] [N m]
    qdd: wp.array2d(dtype=wp.float32),  # [N, 12] [rad/s^2]
    q_rel: wp.array2d(dtype=wp.float32),  # [N, 12] q - q_default [rad]
    terminated: wp.array(dtype=wp.float32),  # [N] 1 if terminated (not timed out)
    psi_hist: wp.array2d(dtype=wp.float32),  # [N, 10] selected gait at the switch instants, newest last
    gait_mean_count: wp.array(dtype=wp.float32),  # [N] newest psi_hist entries psi_bar averages (0: all)
    contact: wp.array2d(dtype=wp.float32),  # [N, 4] 0/1
    foot_height: wp.array2d(dtype=wp.float32),  # [N, 4] [m]
    foot_vel: wp.array2d(dtype=wp.vec3),  # [N, 4] world [m/s]
    foot_force: wp.array2d(dtype=wp.float32),  # [N, 4] |F| [N]
    air_time: wp.array2d(dtype=wp.float32),  # [N, 4] T_a [s]
    stance_time: wp.array2d(dtype=wp.float32),  # [N, 4] T_s [s]
    first_contact: wp.array2d(dtype=wp.float32),  # [N, 4] 1 on the touchdown step (T_s = 0 and c)
    roll_rad: wp.array(dtype=wp.float32),  # [N] base roll relative to the default (0)
    standing: wp.array(dtype=wp.float32),  # [N] 1 in standing mode
    torque_coef: float,  # R_phase / K_t^2
    terms: wp.array2d(dtype=wp.float32),  # [N, NUM_REWARD_TERMS] (output)
):
    w = wp.tid()
    c = cmd[w]
    stand = standing[w] > 0.5

    terms[w, _LIN_VEL_TRACKING] = lin_vel_tracking(c, v_avg[w])
    terms[w, _ANG_VEL_TRACKING] = ang_vel_tracking(c, v_avg[w])
    terms[w, _LATENT_ACTION_SMOOTHNESS] = smoothness(latent_hist, w, 0.15)
    terms[w, _AUX_ACTION_SMOOTHNESS] = smoothness(aux_hist, w, 1.0)

    aux2 = float(0.0)
    tau2 = float(0.0)
    acc2 = float(0.0)
    nom = float(0.0)
    for j in range(torque.shape[1]):
        a = aux_hist[w, 0, j]
        aux2 += a * a
        tau2 += torque[w, j] * torque[w, j]
        acc2 += qdd[w, j] * qdd[w, j]
        nom += q_rel[w, j] * q_rel[w, j]
    terms[w, _AUX_ACTION_SCALE] = aux2
    terms[w, _JOINT_TORQUE] = torque_coef * tau2
    terms[w, _JOINT_ACCELERATION] = acc2
    terms[w, _TERMINATION] = terminated[w]
    terms[w, _GAIT_DIVERSITY] = gait_diversity(psi_hist, gait_mean_count[w], w)
    terms[w, _GAIT_CHANGE] = gait_change(psi_hist, w)

    clearance = float(0.0)
    brushing = float(0.0)
    airtime = float(0.0)
    collision = float(0.0)
    contact_vel = float(0.0)
    n_contact = float(0.0)
    for f in range(4):
        cf = contact[w, f]
        v = foot_vel[w, f]
        speed = wp.length(v)
        dh = foot_height[w, f] - FOOT_CLEARANCE_TARGET_M
        # S3 prints 1[c]; a foot in contact is at h ~ 0 with v ~ 0, so the term is meant for swing feet.
        clearance += (1.0 - cf) * dh * dh * speed
        brushing += cf * (v[0] * v[0] + v[1] * v[1])
        ta = air_time[w, f]
        ts = stance_time[w, f]
        if stand:
            if ta < AIRTIME_WINDOW_S:
                airtime += wp.min(ta, AIRTIME_CAP_S)
            if ts < AIRTIME_WINDOW_S:
                airtime += wp.min(ts, AIRTIME_CAP_S)
        else:
            airtime += wp.clamp(ts - ta, -AIRTIME_WINDOW_S, AIRTIME_WINDOW_S)
        if foot_force[w, f] > FOOT_COLLISION_FORCE_N and foot_height[w, f] > FOOT_COLLISION_HEIGHT_M:
            collision = 1.0
        contact_vel += first_contact[w, f] * speed
        n_contact += cf
    terms[w, _FOOT_CLEARANCE] = wp.where(stand, 0.0, clearance)
    terms[w, _FOOT_BRUSHING] = brushing
    terms[w, _FOOT_AIRTIME] = airtime
    cmd_xy2 = c[0] * c[0] + c[1] * c[1]
    terms[w, _NOMINAL_CONFIGURATION] = nom / wp.max(cmd_xy2, 1.0)
    terms[w, _FOOT_COLLISION] = collision
    terms[w, _FOOT_CONTACT_VELOCITY] = contact_vel
    terms[w, _ROLL_ANGLE_LIMIT] = wp.where(wp.abs(roll_rad[w]) > ROLL_LIMIT_RAD, 1.0, 0.0)

    vz = lin_vel_b[w][2]
    wx = ang_vel_b[w][0]
    wy = ang_vel_b[w][1]
    shake_ang = 0.5 * (wx * wx + wy * wy)
    if cmd_xy2 > 1.0:
        shake_ang = shake_ang / cmd_xy2
    terms[w, _BODY_SHAKING] = vz * vz + shake_ang

    want = wp.where(stand, 4.0, 2.0)
    terms[w, _SIMULTANEOUS_CONTACT] = wp.where(n_contact != want, 1.0, 0.0)
