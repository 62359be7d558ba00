"""Reference state initialisation: resets that start from a frame of the motion dataset.

Not in the paper (DeepMimic's "reference state initialisation"). Open loop, the decoders carry a
trot forward only when the robot starts in the trot's state (``experiments/decoder_probe.py``,
docs/findings/teacher.md); from the default stance nothing walks. With
``RandomizationConfig.reference_init_share`` > 0 that share of resets puts the robot in a random
dataset frame (trot or bound): joint angles and rates, body height, pitch, body velocities. The
world's command becomes the frame's trajectory speed, so the motion it starts in is the one it is
asked for.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import torch

from apt_warp.layouts import DECODER_GAITS, GAIT_ID, MOTION_STATE


def pitch_of_gravity(g_b: np.ndarray) -> np.ndarray:
    """Pitch [rad] of a body with roll 0 from its projected gravity [..., 3]: g_b = (sin p, 0, -cos p)."""
    g_b = np.asarray(g_b)
    return np.arctan2(g_b[..., 0], -g_b[..., 2])


@dataclass
class ReferenceFrames:
    """F dataset frames as device tensors (body-frame velocities, absolute joint angles)."""

    joint_pos: torch.Tensor  # [F, 12] [rad]
    joint_vel: torch.Tensor  # [F, 12] [rad/s]
    base_height: torch.Tensor  # [F] [m] above the ground
    pitch: torch.Tensor  # [F] [rad]
    lin_vel_b: torch.Tensor  # [F, 3] [m/s]
    ang_vel_b: torch.Tensor  # [F, 3] [rad/s]
    speed: torch.Tensor  # [F] the frame's trajectory speed [m/s]

    @property
    def count(self) -> int:
        return int(self.speed.shape[0])

    def to(self, device) -> ReferenceFrames:
        return ReferenceFrames(**{f.name: getattr(self, f.name).to(device) for f in fields(self)})

    @classmethod
    def from_dataset(cls, ds, frames_per_gait: int = 4096, seed: int = 0, device="cpu") -> ReferenceFrames:
        """Draw ``frames_per_gait`` rows of each decoder gait's trajectories from a MotionDataset."""
        rng = np.random.default_rng(seed)
        rows, speed = [], []
        for gait in DECODER_GAITS:
            traj = np.nonzero(ds.gait == GAIT_ID[gait])[0]
            if traj.size == 0:
                raise ValueError(f"the motion dataset has no {gait} trajectories for reference initialisation")
            pick = rng.choice(traj, frames_per_gait)
            rows.append(ds.start[pick] + (rng.random(frames_per_gait) * ds.length[pick]).astype(np.int64))
            speed.append(ds.speed[pick])
        return cls.from_states(ds.states[np.concatenate(rows)], np.concatenate(speed), device)

    @classmethod
    def from_states(cls, states: np.ndarray, speed: np.ndarray, device="cpu") -> ReferenceFrames:
        """Frames from raw dataset states [F, 69] (MOTION_STATE) and their trajectory speeds [F] [m/s]."""
        s = np.asarray(states, dtype=np.float32)

        def t(x):
            return torch.as_tensor(np.ascontiguousarray(x, dtype=np.float32), device=device)

        return cls(joint_pos=t(s[:, MOTION_STATE["joint_pos"]]), joint_vel=t(s[:, MOTION_STATE["joint_vel"]]),
                   base_height=t(s[:, MOTION_STATE["base_height"]][:, 0]),
                   pitch=t(pitch_of_gravity(s[:, MOTION_STATE["projected_gravity"]])),
                   lin_vel_b=t(s[:, MOTION_STATE["base_lin_vel_b"]]), ang_vel_b=t(s[:, MOTION_STATE["base_ang_vel_b"]]),
                   speed=t(speed))

    def sim_state(self, k: torch.Tensor, yaw: torch.Tensor, origins: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Generalised coordinates [N, 19] and velocities [N, 18] of frames ``k`` [N] placed at ``origins``
        [N, 3] (the base at the frame's height above it) with heading ``yaw`` [N] [rad] and roll 0."""
        pitch = self.pitch[k]
        q = torch.cat([origins[:, :2], (origins[:, 2] + self.base_height[k]).unsqueeze(1), yaw_pitch_quat(yaw, pitch),
                       self.joint_pos[k]], dim=1)
        qd = torch.cat([body_to_world(self.lin_vel_b[k], yaw, pitch), body_to_world(self.ang_vel_b[k], yaw, pitch),
                        self.joint_vel[k]], dim=1)
        return q, qd


def yaw_pitch_quat(yaw: torch.Tensor, pitch: torch.Tensor) -> torch.Tensor:
    """xyzw quaternion [N, 4] of a yaw about z followed by a pitch about the body y axis."""
    cy, sy, cp, sp = torch.cos(yaw / 2), torch.sin(yaw / 2), torch.cos(pitch / 2), torch.sin(pitch / 2)
    return torch.stack([-sy * sp, cy * sp, sy * cp, cy * cp], dim=1)


def body_to_world(v_b: torch.Tensor, yaw: torch.Tensor, pitch: torch.Tensor) -> torch.Tensor:
    """Rotate body-frame vectors [N, 3] by pitch (about y), then yaw (about z)."""
    cp, sp, cy, sy = torch.cos(pitch), torch.sin(pitch), torch.cos(yaw), torch.sin(yaw)
    x = cp * v_b[:, 0] + sp * v_b[:, 2]
    z = -sp * v_b[:, 0] + cp * v_b[:, 2]
    return torch.stack([cy * x - sy * v_b[:, 1], sy * x + cy * v_b[:, 1], z], dim=1)
