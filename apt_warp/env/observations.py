"""Packing of the observation groups (table S1) from the env's device buffers; torch only, no syncs."""

from __future__ import annotations

import torch

from apt_warp.layouts import CRITIC, ESTIMATED_FIELDS, ESTIMATOR_TARGET, EXTERO, POLICY, PRIVILEGED

OBS_CLIP = 100.0


def _put(out: torch.Tensor, layout, field: str, value: torch.Tensor) -> None:
    out[:, layout[field]] = value.reshape(out.shape[0], -1)


def pack_policy(out: torch.Tensor, b) -> None:
    """``out`` [N, 171]; the estimated fields stay zero (the actor's estimator fills them)."""
    out.zero_()
    _put(out, POLICY, "base_ang_vel_b", b.ang_vel_b)
    _put(out, POLICY, "command_vel", b.command)
    _put(out, POLICY, "projected_gravity", b.gravity_b)
    _put(out, POLICY, "joint_pos", b.q_hist[:, 0] - b.q_default)
    _put(out, POLICY, "joint_vel", b.qd_hist[:, 0])
    _put(out, POLICY, "joint_pos_hist2", b.q_hist[:, 2] - b.q_default)
    _put(out, POLICY, "joint_vel_hist2", b.qd_hist[:, 2])
    _put(out, POLICY, "joint_torque", b.torque_hist[:, 0])
    _put(out, POLICY, "joint_torque_hist2", b.torque_hist[:, 2])
    _put(out, POLICY, "aux_action", b.aux_hist[:, 0])
    _put(out, POLICY, "aux_action_hist2", b.aux_hist[:, 2])
    _put(out, POLICY, "selected_gait_history", b.psi_hist)
    _put(out, POLICY, "gait_output_history", b.gait_out_hist)
    _put(out, POLICY, "latent_action", b.latent_hist[:, 0])
    _put(out, POLICY, "latent_action_hist2", b.latent_hist[:, 2])
    _put(out, POLICY, "is_gait_selected", b.is_switch.float())
    _put(out, POLICY, "gait_output", b.gait_out)


def pack_estimator_target(out: torch.Tensor, b) -> None:
    _put(out, ESTIMATOR_TARGET, "base_lin_vel_b", b.lin_vel_b)
    _put(out, ESTIMATOR_TARGET, "base_height", b.base_height)
    _put(out, ESTIMATOR_TARGET, "foot_height", b.foot_height)
    _put(out, ESTIMATOR_TARGET, "foot_contact", b.contact)


def pack_extero(out: torch.Tensor, b) -> None:
    _put(out, EXTERO, "height_samples", b.height_samples)
    _put(out, EXTERO, "lidar", b.lidar)


def pack_critic(out: torch.Tensor, policy: torch.Tensor, target: torch.Tensor, extero: torch.Tensor, b) -> None:
    """POLICY with the truths in the estimated slots, then EXTERO and PRIVILEGED."""
    out[:, : POLICY.dim] = policy
    for field in ESTIMATED_FIELDS:
        out[:, CRITIC[field]] = target[:, ESTIMATOR_TARGET[field]]
    out[:, POLICY.dim : POLICY.dim + EXTERO.dim] = extero
    priv = out[:, POLICY.dim + EXTERO.dim :]
    priv[:, PRIVILEGED["friction"]] = b.friction.view(-1, 1)
    priv[:, PRIVILEGED["added_mass"]] = b.added_mass.view(-1, 1)
    priv[:, PRIVILEGED["foot_force_z"]] = b.foot_force_z / b.weight_N


def sanitize_(x: torch.Tensor) -> torch.Tensor:
    """Never let a NaN or an absurd value reach the learner."""
    return torch.nan_to_num_(x, nan=0.0, posinf=OBS_CLIP, neginf=-OBS_CLIP).clamp_(-OBS_CLIP, OBS_CLIP)
