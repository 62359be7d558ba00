"""Sensor geometry shared by the Warp kernels and the observation layouts, with no Warp import
(so that layouts, the dataset and the TVAE stages load without it): the teacher's 210-point
height-sample pattern, the 2D LiDAR's and the depth camera's configuration."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def sample_points_b() -> np.ndarray:
    """(210, 2) float32 sample offsets in the yaw-aligned base frame [m], in kernel order."""
    xs = np.concatenate([np.arange(-8, -1), np.arange(2, 16)]) * 0.1
    ys = np.concatenate([np.arange(-5, 0), np.arange(1, 6)]) * 0.1
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    return np.stack([gx.ravel(), gy.ravel()], axis=1).astype(np.float32)


NUM_HEIGHT_SAMPLES = 210
assert sample_points_b().shape[0] == NUM_HEIGHT_SAMPLES


@dataclass(frozen=True)
class LidarConfig:
    mode: str = "raycast"
    """"raycast" (occlusion-aware scan in the vertical plane along the heading, roll-stabilised),
    "raycast_3d" (the same with the fan rolling with the body, one grid walk per beam) or
    "heightmap" (the paper's direct height lookup)."""
    sensor_pos_b: tuple[float, float, float] = (0.36, 0.0, 0.05)
    """Sensor origin in the base frame [m] (the MJCF ``head`` site)."""
    mount_pitch_rad: float = 0.0
    """Tilt of the scan's zero angle about the base y axis (positive = nose down) [rad]."""
    angle_min_deg: float = -70.0
    """Lowest beam, below the sensor's forward axis [deg]; -70 reaches the ground 0.56 m ahead."""
    angle_max_deg: float = 20.0
    """Highest beam [deg]; upward beams see the tops of walls taller than the sensor."""
    angle_step_deg: float = 0.25
    """Angular resolution (Hokuyo UST-30LX: 0.25 deg) [deg]."""
    max_range_m: float = 8.0
    bin_start_m: float = 0.6
    bin_step_m: float = 0.1
    num_bins: int = 45
    no_return_m: float = -2.0
    """Value of a bin with no return (shadow, out of range) [m]."""
    max_step_m: float = 0.1
    max_gap_m: float = 1.0
    chunk_m: float = 0.1
    """Length of the scan-plane profile chunks of the "raycast" mode [m] (speed only, not the result)."""
    scan_rate_hz: float | None = 40.0
    """Scans per second (the paper's LiDAR: 40 Hz), staggered over the worlds; between its scans a world
    keeps its last profile. None = a fresh scan at every policy step."""

    def __post_init__(self) -> None:
        if not self.chunk_m > 0:
            raise ValueError(f"chunk_m must be > 0, got {self.chunk_m}")
        if self.scan_rate_hz is not None and not self.scan_rate_hz > 0:
            raise ValueError(f"scan_rate_hz must be > 0 or None, got {self.scan_rate_hz}")

    def scans_per_step(self, policy_dt_s: float) -> float | None:
        """Scans per policy step (at most 1), or None for every step."""
        if self.scan_rate_hz is None:
            return None
        return min(self.scan_rate_hz * policy_dt_s, 1.0)

    @property
    def num_rays(self) -> int:
        return int(round((self.angle_max_deg - self.angle_min_deg) / self.angle_step_deg)) + 1

    def beam_angles_rad(self) -> np.ndarray:
        """(R,) beam elevation in the base x-z plane, mount pitch included (positive = up) [rad]."""
        a = np.deg2rad(self.angle_min_deg + self.angle_step_deg * np.arange(self.num_rays))
        return a - self.mount_pitch_rad

    def ray_dirs_b(self) -> np.ndarray:
        a = self.beam_angles_rad()
        return np.stack([np.cos(a), np.zeros_like(a), np.sin(a)], axis=1).astype(np.float32)


@dataclass(frozen=True)
class DepthCameraConfig:
    """A pinhole depth camera on the head, as the student sees the terrain (paper: Intel RealSense D435,
    106 x 60 depth images). Square pixels: the vertical field of view fixes the focal length, and
    106 x 60 at 58 deg gives 88.8 deg across (D435: 87 x 58 deg)."""

    width: int = 106
    height: int = 60
    vfov_deg: float = 58.0
    """Vertical field of view [deg]."""
    pos_b: tuple[float, float, float] = (0.38, 0.0, 0.03)
    """Optical centre in the base frame [m] (just ahead of the MJCF ``head`` site, below the LiDAR)."""
    pitch_down_deg: float = 30.0
    """Tilt of the optical axis below the base x axis [deg]: standing on flat ground, the image sees the
    ground from 0.31 m ahead of the camera, and its centre 0.89 m ahead."""
    far_m: float = 3.0
    """Depth of pixels with no surface within range (sky, beyond ``far_m``) [m]; the clip of the image."""

    def __post_init__(self) -> None:
        if self.width < 1 or self.height < 1:
            raise ValueError(f"width and height must be >= 1, got {self.width} x {self.height}")
        if not 0.0 < self.vfov_deg < 180.0:
            raise ValueError(f"vfov_deg must be in (0, 180), got {self.vfov_deg}")
        if not self.far_m > 0:
            raise ValueError(f"far_m must be > 0, got {self.far_m}")

    @property
    def focal_px(self) -> float:
        """Focal length [px], the same along both image axes."""
        return 0.5 * self.height / float(np.tan(0.5 * np.deg2rad(self.vfov_deg)))

    def ray_dirs_c(self) -> np.ndarray:
        """(height * width, 3) float32 unit ray directions in the camera frame (x along the optical
        axis, y left, z up), row-major from the top-left pixel, through the pixel centres."""
        f = self.focal_px
        u = (np.arange(self.width) + 0.5 - 0.5 * self.width) / f  # to the right
        v = (np.arange(self.height) + 0.5 - 0.5 * self.height) / f  # downwards
        vv, uu = np.meshgrid(v, u, indexing="ij")
        d = np.stack([np.ones_like(uu), -uu, -vv], axis=-1).reshape(-1, 3)
        return (d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32)


def scan_phases(num_worlds: int) -> np.ndarray:
    """(W,) float32 starting phases in [0, 1) of the worlds' scan clocks: the golden-ratio sequence, so that
    every policy step scans close to the same share of worlds (no RNG: runs stay reproducible)."""
    return np.mod(np.arange(num_worlds) * 0.6180339887498949, 1.0).astype(np.float32)


def advance_scan_clocks(clock, per_step: float):
    """Advance the worlds' scan clocks (numpy array or torch tensor, in place) by one policy step;
    returns the (W,) bool of the worlds whose clock wrapped, i.e. that scan at this step."""
    clock += per_step
    due = clock >= 1.0
    clock -= due * 1.0
    return due
