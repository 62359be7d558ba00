"""Packing of the observation groups (table S1) from the env's device buffers; torch only, no syncs."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from apt_warp.layouts import CRITIC, DEPTH_OBS_HW, ESTIMATED_FIELDS, ESTIMATOR_TARGET, EXTERO, POLICY

OBS_CLIP = 100.0


def _cat_into(out: torch.Tensor, layout, values: dict[str, torch.Tensor], zero: tuple[str, ...] = ()) -> None:
    """``out`` [N, layout.dim] = the layout's fields in order, with one ``cat``; the fields in ``zero``
    are left zero, every other one must be in ``values``."""
    n = out.shape[0]
    parts = []
    for field, size in layout.fields:
        v = out.new_zeros(n, size) if field in zero else values[field]
        parts.append(v if v.dim() == 2 else v.reshape(n, size))
    torch.cat(parts, dim=1, out=out)


def _policy_values(b) -> dict[str, torch.Tensor]:
    """The POLICY fields the env measures (the estimated ones are not among them)."""
    return {
        "base_ang_vel_b": b.ang_vel_b, "command_vel": b.command, "projected_gravity": b.gravity_b,
        "joint_pos": b.q_hist[:, 0] - b.q_default, "joint_vel": b.qd_hist[:, 0],
        "joint_pos_hist2": b.q_hist[:, 2] - b.q_default, "joint_vel_hist2": b.qd_hist[:, 2],
        "joint_torque": b.torque_hist[:, 0], "joint_torque_hist2": b.torque_hist[:, 2],
        "aux_action": b.aux_hist[:, 0], "aux_action_hist2": b.aux_hist[:, 2],
        "selected_gait_history": b.psi_hist, "gait_output_history": b.gait_out_hist,
        "latent_action": b.latent_hist[:, 0], "latent_action_hist2": b.latent_hist[:, 2],
        "is_gait_selected": b.is_switch.float(), "gait_output": b.gait_out,
    }


def _estimated_truths(b) -> dict[str, torch.Tensor]:
    return {"base_lin_vel_b": b.lin_vel_b, "base_height": b.base_height, "foot_height": b.foot_height,
            "foot_contact": b.contact}


def pack_observations(obs: dict[str, torch.Tensor], b) -> None:
    """Fill the groups ``obs["policy"]`` [N, 171] (estimated fields zero: the actor's estimator fills
    them), ``"estimator_target"``, ``"extero"`` and ``"critic"`` (POLICY with the truths in the estimated
    slots, then EXTERO and PRIVILEGED), each with one ``cat``."""
    policy, truths = _policy_values(b), _estimated_truths(b)
    extero = {"height_samples": b.height_samples, "lidar": b.lidar}
    privileged = {"friction": b.friction, "added_mass": b.added_mass, "foot_force_z": b.foot_force_z / b.weight_N}
    _cat_into(obs["policy"], POLICY, policy, zero=ESTIMATED_FIELDS)
    _cat_into(obs["estimator_target"], ESTIMATOR_TARGET, truths)
    _cat_into(obs["extero"], EXTERO, extero)
    _cat_into(obs["critic"], CRITIC, {**policy, **truths, **extero, **privileged})


def preprocess_depth(depth_m: torch.Tensor, far_m: float, hw: tuple[int, int] = DEPTH_OBS_HW) -> torch.Tensor:
    """Rendered depth images [..., H, W] [m] to the student's input: clipped to [0, far_m], resized to
    ``hw`` (bilinear, the paper's 106 x 60 -> 87 x 58) and mapped to [-0.5, 0.5]."""
    lead = depth_m.shape[:-2]
    x = depth_m.clamp(0.0, far_m).reshape(-1, 1, *depth_m.shape[-2:])
    x = F.interpolate(x, size=hw, mode="bilinear", align_corners=False)
    return (x / far_m - 0.5).reshape(*lead, *hw)


def push_depth_(stack: torch.Tensor, frame: torch.Tensor, fresh: torch.Tensor) -> None:
    """The depth stack [N, F, h, w] (newest first) takes ``frame`` [N, h, w]: shifted one back, except
    where ``fresh`` [N] bool (just reset), where every slot becomes the frame."""
    # in place: at 4096 envs a stack is 0.8 GB; one temporary of F - 1 frames instead of two whole stacks
    stack[:, 1:] = stack[:, :-1].clone()  # the overlapping shift needs its source copied
    stack[:, 0] = frame
    torch.where(fresh.view(-1, 1, 1, 1), frame.unsqueeze(1), stack, out=stack)  # elementwise: out may alias


def sanitize_(x: torch.Tensor) -> torch.Tensor:
    """Never let a NaN or an absurd value reach the learner."""
    return torch.nan_to_num_(x, nan=0.0, posinf=OBS_CLIP, neginf=-OBS_CLIP).clamp_(-OBS_CLIP, OBS_CLIP)
