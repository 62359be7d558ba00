"""Every constant the deploy kit needs, read from an exported graph's metadata (``policy_metadata``,
``student_metadata`` in apt_warp/export/onnx_policy.py); today's defaults where older exports lack one."""

from __future__ import annotations

import json
from dataclasses import dataclass, field, fields

import numpy as np

from apt_warp.layouts import ACTION_CLIP, DEPTH_FRAMES, DEPTH_OBS_HW
from kernels.sensor_layout import DepthCameraConfig, LidarConfig


def _array(values) -> np.ndarray:
    return np.asarray(values, dtype=np.float64)


def _decode(value: str):
    """A metadata value: JSON where it is JSON, else the plain string (``format``, ``pd_law``, ``source``)."""
    try:
        return json.loads(value)
    except json.JSONDecodeError:
        return value


def _config(cls, values: dict):
    """A frozen sensor config from its JSON dict (lists back to tuples)."""
    return cls(**{k: tuple(x) if isinstance(x, list) else x for k, x in values.items()})


@dataclass(frozen=True)
class PolicySpec:
    """The robot-side numbers of one exported policy: joint order, PD law, motor limits, timing."""

    q_default_rad: np.ndarray  # [12] standing pose, project joint order (FL, FR, HL, HR x HAA, HFE, KFE)
    torque_limit_Nm: np.ndarray  # [12] peak motor torque
    speed_limit_rad_s: np.ndarray  # [12] envelope corner: peak torque up to this speed
    no_load_speed_rad_s: np.ndarray  # [12] no driving torque from this speed on
    motor_speed_envelope: bool = True
    kp_Nm_per_rad: float = 80.0
    kd_Nms_per_rad: float = 2.0
    a_scale_rad: float = 0.2  # PD-target shift per unit of aux action
    policy_dt_s: float = 0.01  # 100 Hz graph
    physics_dt_s: float = 0.0025  # 400 Hz torque law
    gait_threshold: float = 0.5  # a_gait >= this selects bound
    gait_switch_period_steps: int = 50  # 2 Hz switch grid; the gait is held in between
    action_clip: float = ACTION_CLIP  # the env clamps the 29-d action to +-this before using it; the graph does not
    heading_kp: float = 1.0  # heading controller [rad/s per rad]
    max_yaw_rate_rad_s: float = 1.5
    lidar: LidarConfig = field(default_factory=LidarConfig)
    depth_camera: DepthCameraConfig = field(default_factory=DepthCameraConfig)
    depth_frames: int = DEPTH_FRAMES
    depth_hw: tuple[int, int] = DEPTH_OBS_HW
    gru_hidden_dim: int = 512

    @property
    def decimation(self) -> int:
        """Torque-law ticks per graph call."""
        return int(round(self.policy_dt_s / self.physics_dt_s))

    @property
    def corner_speed_rad_s(self) -> np.ndarray:
        """[12] the corner speeds the torque law uses (infinite: no envelope, the plain peak clip)."""
        return self.speed_limit_rad_s if self.motor_speed_envelope else np.full_like(self.speed_limit_rad_s, np.inf)

    @classmethod
    def from_metadata(cls, meta: dict[str, str]) -> "PolicySpec":
        """From an ONNX model's ``custom_metadata_map`` (values JSON-encoded)."""
        v = {k: _decode(x) for k, x in meta.items()}
        kw = {f.name: v[f.name] for f in fields(cls) if f.name in v and f.name not in ("lidar", "depth_camera")}
        for name in ("q_default_rad", "torque_limit_Nm", "speed_limit_rad_s", "no_load_speed_rad_s"):
            kw[name] = _array(kw[name])
        if "lidar" in v:
            kw["lidar"] = _config(LidarConfig, v["lidar"])
        if "depth_camera" in v:
            kw["depth_camera"] = _config(DepthCameraConfig, v["depth_camera"])
        if "student_cfg" in v:
            s = v["student_cfg"]
            kw.update(depth_frames=int(s["depth_frames"]), depth_hw=tuple(s["depth_hw"]),
                      gru_hidden_dim=int(s["gru_hidden_dim"]))
        return cls(**kw)
