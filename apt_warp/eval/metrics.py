"""The paper's evaluation metrics as small pure functions (Supplementary, "Experimental setup and details").

Per agent ``i`` of one evaluation run (fixed command, flat ground):

* success: alive (never terminated) at the end of the run;
* tracking: ``(d_des - |d_des - d_real|) / d_des`` with ``d_des = |v_cmd,xy| t_survive`` and
  ``d_real`` the distance travelled along the commanded direction;
* mechanical COT: ``sum_i E_i / (m g sum_i d_real,i)``, ``E_i = sum_t sum_joints [tau qd]^+ dt``;
* bound fraction: the share of the agents' alive time spent with the bound decoder selected.

Everything but :func:`positive_power_W` takes and returns numpy arrays (float64); undefined values
(no distance, no survived time) are ``nan``, never an exception.
"""

from __future__ import annotations

import math

import numpy as np

from apt_warp.physics import GRAVITY_M_S2

G_M_S2 = GRAVITY_M_S2  # [m/s^2], the COT's g


def positive_power_W(tau_Nm, qd_rad_s):
    """``sum_joints [tau qd]^+`` over the last axis [W]: only energy-consuming (non-regenerative)
    joint power. ``tau_Nm``, ``qd_rad_s`` [..., J], numpy arrays or torch tensors alike."""
    return (tau_Nm * qd_rad_s).clip(min=0.0).sum(-1)


def mechanical_energy_J(tau_Nm, qd_rad_s, dt_s: float, alive=None) -> np.ndarray:
    """``E_i = sum_t sum_j [tau qd]^+ dt`` [J] for ``tau``, ``qd`` [T, N, J]; ``alive`` [T, N]
    (bool or 0/1) keeps only the steps that count. Returns [N]."""
    p = positive_power_W(np.asarray(tau_Nm, dtype=np.float64), np.asarray(qd_rad_s, dtype=np.float64))
    if alive is not None:
        p = p * np.asarray(alive, dtype=np.float64)
    return p.sum(axis=0) * float(dt_s)


def command_direction_w(vx_m_s: float, vy_m_s: float, heading_rad: float) -> np.ndarray:
    """Unit vector [2] of the commanded motion in the world frame: the base-frame command (vx, vy)
    rotated by the commanded heading (the yaw the base is steered to)."""
    norm = math.hypot(vx_m_s, vy_m_s)
    if norm == 0.0:
        raise ValueError("a zero velocity command has no direction")
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    return np.array([c * vx_m_s - s * vy_m_s, s * vx_m_s + c * vy_m_s]) / norm


def distance_along_m(start_xy, end_xy, direction_xy) -> np.ndarray:
    """Displacement from ``start_xy`` to ``end_xy`` [N, 2] projected on the unit ``direction_xy`` [2] [m]."""
    d = np.asarray(end_xy, dtype=np.float64) - np.asarray(start_xy, dtype=np.float64)
    return d @ np.asarray(direction_xy, dtype=np.float64)


def desired_distance_m(speed_cmd_m_s, time_survived_s) -> np.ndarray:
    """``d_des = |v_cmd,xy| t_survive`` [m] per agent."""
    return np.abs(np.asarray(speed_cmd_m_s, dtype=np.float64)) * np.asarray(time_survived_s, dtype=np.float64)


def tracking_score(d_des_m, d_real_m) -> np.ndarray:
    """Per agent ``(d_des - |d_des - d_real|) / d_des``: 1 for exact tracking, 0 for no motion (or
    twice the distance), negative when the agent went the wrong way; ``nan`` where ``d_des <= 0``."""
    d_des = np.asarray(d_des_m, dtype=np.float64)
    d_real = np.asarray(d_real_m, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        score = (d_des - np.abs(d_des - d_real)) / d_des
    return np.where(d_des > 0.0, score, np.nan)


def cost_of_transport(energy_J, distance_m, mass_kg: float, g_m_s2: float = G_M_S2) -> float:
    """Average mechanical COT ``sum_i E_i / (m g sum_i d_i)`` (dimensionless); ``nan`` when the
    agents did not travel forward in total (``sum d <= 0``)."""
    e = float(np.sum(energy_J))
    d = float(np.sum(distance_m))
    return e / (mass_kg * g_m_s2 * d) if d > 0.0 else math.nan


def inverse_cost_of_transport(energy_J, distance_m, mass_kg: float, g_m_s2: float = G_M_S2) -> float:
    """``1 / COT = m g sum_i d_i / sum_i E_i`` (the paper plots this); ``nan`` when no energy was spent."""
    e = float(np.sum(energy_J))
    d = float(np.sum(distance_m))
    return mass_kg * g_m_s2 * d / e if e > 0.0 else math.nan


def success_rate(survived) -> float:
    """Share of agents alive (not terminated) at the end of the run."""
    s = np.asarray(survived, dtype=np.float64)
    return float(s.mean()) if s.size else math.nan


def pooled_ratio(counts, totals) -> float:
    """``sum counts / sum totals`` over the agents (pooled, not a mean of ratios); ``nan`` for no total."""
    total = float(np.sum(totals))
    return float(np.sum(counts)) / total if total > 0 else math.nan


def bound_fraction(bound_steps, alive_steps) -> float:
    """Share of the agents' alive steps with the bound decoder selected (pooled over agents)."""
    return pooled_ratio(bound_steps, alive_steps)


def nanmean(x) -> float:
    """Mean over the finite entries; ``nan`` (no warning) when there are none."""
    x = np.asarray(x, dtype=np.float64)
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else math.nan


def fall_reasons(survived, end_reason) -> dict[str, int]:
    """Of the agents that did not survive, how many each termination rule ended (an agent that falls
    over usually trips several at once); ``end_reason`` holds the rules' bit masks
    (``kernels.terminations.TERMINATION_REASONS``)."""
    from kernels.terminations import TERMINATION_REASONS

    fell = ~np.asarray(survived, dtype=bool)
    bits = np.asarray(end_reason, dtype=np.int64)[fell]
    return {name: int(((bits >> k) & 1).sum()) for k, name in enumerate(TERMINATION_REASONS)}


def fallen_counts(survived, index, names) -> dict[str, int]:
    """Of the agents that did not survive, how many ended with each ``index`` (into ``names``; -1 for
    none); only names that occur appear."""
    fell = ~np.asarray(survived, dtype=bool)
    picked = np.asarray(index, dtype=np.int64)[fell]
    return {names[k]: int((picked == k).sum()) for k in sorted(set(picked.tolist())) if k >= 0}


def limit_joints(survived, end_joint) -> dict[str, int]:
    """Of the agents that did not survive, how many each joint ended by passing its range (the joint
    furthest beyond its range at the end; ``end_joint`` is its index in ``robots.JOINT_NAMES``, -1
    for none); only joints that did so appear."""
    from robots import JOINT_NAMES

    return fallen_counts(survived, end_joint, JOINT_NAMES)


def clearance_parts(survived, end_part) -> dict[str, int]:
    """Of the agents that did not survive, how many the leg-collision rule ended with each body part
    deepest in the terrain (``end_part``: its column in ``kernels.body_clearance.PART_NAMES``, -1 for
    none); only parts that did so appear."""
    from kernels.body_clearance import PART_NAMES

    return fallen_counts(survived, end_part, PART_NAMES)


def summarize_run(*, survived, time_survived_s, distance_m, energy_J, bound_steps, alive_steps,
                  speed_cmd_m_s: float, mass_kg: float, g_m_s2: float = G_M_S2) -> dict:
    """The numbers of one run from its per-agent arrays [N] (see the module doc)."""
    d_des = desired_distance_m(speed_cmd_m_s, time_survived_s)
    t = float(np.sum(time_survived_s))
    return {
        "success_rate": success_rate(survived),
        "tracking_score": nanmean(tracking_score(d_des, distance_m)),
        "cot_mech": cost_of_transport(energy_J, distance_m, mass_kg, g_m_s2),
        "inv_cot_mech": inverse_cost_of_transport(energy_J, distance_m, mass_kg, g_m_s2),
        "bound_fraction": bound_fraction(bound_steps, alive_steps),
        "mean_speed_m_s": float(np.sum(distance_m)) / t if t > 0 else math.nan,
        "mean_time_survived_s": float(np.mean(time_survived_s)),
    }
