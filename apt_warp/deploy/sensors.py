"""The robot's raw sensor readings to the graph's input fields, in numpy: the one place for the
IMU's projected gravity, the height-sample sign, the LiDAR's scan-plane geometry and binning, the
depth preprocessing and the heading controller. The env computes the same quantities in Warp and
torch; ``tests/test_deploy_parity.py`` pins each pair equal.

Quaternions are (w, x, y, z), rotating base-frame vectors into the world (gravity along -z).
"""

from __future__ import annotations

import numpy as np

from kernels.sensor_layout import DepthCameraConfig, LidarConfig, sample_points_b


def quat_rotate(q_wxyz: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``q`` [..., 4] applied to ``v`` [..., 3] (base frame -> world)."""
    w, u = q_wxyz[..., :1], q_wxyz[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def quat_rotate_inv(q_wxyz: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The inverse rotation of ``q`` [..., 4] applied to ``v`` [..., 3] (world -> base frame)."""
    conj = np.concatenate([q_wxyz[..., :1], -q_wxyz[..., 1:]], axis=-1)
    return quat_rotate(conj, v)


def yaw_rad(q_wxyz: np.ndarray) -> np.ndarray:
    """Yaw about world z [rad] of ``q`` [..., 4] (the Z-Y-X Euler yaw, as kernels.height_samples.yaw_of)."""
    w, x, y, z = np.moveaxis(q_wxyz, -1, 0)
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def projected_gravity(q_wxyz: np.ndarray) -> np.ndarray:
    """The unit gravity direction (0, 0, -1) in the base frame [..., 3]: (0, 0, -1) standing level,
    x > 0 with the nose down."""
    down = np.broadcast_to(np.array([0.0, 0.0, -1.0]), q_wxyz.shape[:-1] + (3,))
    return quat_rotate_inv(q_wxyz, down)


def height_sample_points_w(base_pos_w_m: np.ndarray, q_wxyz: np.ndarray) -> np.ndarray:
    """World (x, y) [N, 210, 2] [m] where the teacher reads the terrain: the 210 offsets of
    ``sample_points_b`` (x-major, ascending) rotated by the base yaw only, around the base position."""
    yaw = yaw_rad(q_wxyz)[:, None]
    p = sample_points_b().astype(np.float64)[None]
    c, s = np.cos(yaw), np.sin(yaw)
    x = base_pos_w_m[:, None, 0] + c * p[..., 0] - s * p[..., 1]
    y = base_pos_w_m[:, None, 1] + s * p[..., 0] + c * p[..., 1]
    return np.stack([x, y], axis=-1)


def height_samples(terrain_z_m: np.ndarray, base_z_m: np.ndarray) -> np.ndarray:
    """The teacher's height samples [N, 210]: terrain height at the points minus base height [m]
    (negative below the base: about -0.49 standing on flat ground)."""
    return terrain_z_m - base_z_m[:, None]


def lidar_hits(ranges_m: np.ndarray, q_wxyz: np.ndarray, cfg: LidarConfig = LidarConfig()):
    """Beam ranges [N, R] [m] (along the beam from the sensor; <= 0, nan or beyond ``max_range_m``:
    no return) of a scan in the vertical plane along the base heading (roll-stabilised; beam k at
    elevation ``e0 + beam_angles_rad()[k]``, e0 the elevation of the base x axis) to the hit points:
    (forward distance from the base along the heading [m], height above the base [m], valid) [N, R]."""
    if cfg.mode != "raycast":
        raise ValueError(f"the deploy kit bins the 'raycast' LiDAR (a roll-stabilised scan plane), not {cfg.mode!r}")
    ranges = np.asarray(ranges_m, dtype=np.float64)
    n = ranges.shape[0]
    o = quat_rotate(q_wxyz, np.broadcast_to(np.asarray(cfg.sensor_pos_b, dtype=np.float64), (n, 3)))
    fx = quat_rotate(q_wxyz, np.broadcast_to(np.array([1.0, 0.0, 0.0]), (n, 3)))
    e0 = np.arctan2(fx[:, 2], np.hypot(fx[:, 0], fx[:, 1]))
    yaw = yaw_rad(q_wxyz)
    fwd0 = o[:, 0] * np.cos(yaw) + o[:, 1] * np.sin(yaw)
    elev = np.clip(e0[:, None] + cfg.beam_angles_rad()[None], -1.5690, 1.5690)  # as the kernel's near-vertical beams
    valid = np.isfinite(ranges) & (ranges > 0.0) & (ranges <= cfg.max_range_m)
    t = np.where(valid, ranges, 0.0)
    return fwd0[:, None] + t * np.cos(elev), o[:, 2:3] + t * np.sin(elev), valid


def _segment_max(sa, ha, sb, hb, lo, hi):
    """Highest point of the segments (sa, ha)-(sb, hb) [S] over the windows [lo, hi) [B]: [S, B],
    -inf where a segment misses a window (kernels.lidar_plane.segment_max, vectorised)."""
    swap = sb < sa
    sa, sb = np.where(swap, sb, sa)[:, None], np.where(swap, sa, sb)[:, None]
    ha, hb = np.where(swap, hb, ha)[:, None], np.where(swap, ha, hb)[:, None]
    a, b = np.maximum(sa, lo[None]), np.minimum(sb, hi[None])
    span = sb - sa
    long = span > 1e-9
    slope = np.where(long, (hb - ha) / np.where(long, span, 1.0), 0.0)
    top = np.where(long, np.maximum(ha + slope * (a - sa), ha + slope * (b - sa)), np.maximum(ha, hb))
    return np.where((a <= b) & (a < hi[None]), top, -np.inf)


def bin_lidar(fwd_m: np.ndarray, height_m: np.ndarray, valid: np.ndarray, cfg: LidarConfig = LidarConfig()) -> np.ndarray:
    """The 45-bin elevation profile [N, B] [m] of hit points [N, R] (:func:`lidar_hits`, beams in
    ascending elevation): bin b, the window ``bin_start + (b -+ 0.5) bin_step`` along the heading,
    takes the highest point of the hits and of the segments joining consecutive beams that are
    connected (both valid, height step <= ``max_step_m``, forward gap <= ``max_gap_m``) inside it;
    a bin nothing reaches reads ``no_return_m``."""
    centres = cfg.bin_start_m + cfg.bin_step_m * np.arange(cfg.num_bins)
    lo, hi = centres - 0.5 * cfg.bin_step_m, centres + 0.5 * cfg.bin_step_m
    out = np.empty((fwd_m.shape[0], cfg.num_bins))
    for i, (s, h, ok) in enumerate(zip(fwd_m, height_m, valid)):
        joined = ok[:-1] & ok[1:] & (np.abs(h[1:] - h[:-1]) <= cfg.max_step_m) & (np.abs(s[1:] - s[:-1]) <= cfg.max_gap_m)
        pts = _segment_max(s[ok], h[ok], s[ok], h[ok], lo, hi)
        segs = _segment_max(s[:-1][joined], h[:-1][joined], s[1:][joined], h[1:][joined], lo, hi)
        best = np.max(np.concatenate([pts, segs, np.full((1, cfg.num_bins), -np.inf)]), axis=0)
        out[i] = np.where(np.isfinite(best), best, cfg.no_return_m)
    return out


def lidar_bins(ranges_m: np.ndarray, q_wxyz: np.ndarray, cfg: LidarConfig = LidarConfig()) -> np.ndarray:
    """Raw scan ranges [N, R] [m] and the base orientation at the scan to the 45 LiDAR bins [N, 45]."""
    return bin_lidar(*lidar_hits(ranges_m, q_wxyz, cfg), cfg)


def lidar_beam_dirs_w(q_wxyz: np.ndarray, cfg: LidarConfig = LidarConfig()) -> np.ndarray:
    """World unit directions [N, R, 3] of the beams (the scan plane of :func:`lidar_hits`), for a
    simulator that casts the scan; the origin is the base position plus the rotated ``sensor_pos_b``."""
    fx = quat_rotate(q_wxyz, np.broadcast_to(np.array([1.0, 0.0, 0.0]), q_wxyz.shape[:-1] + (3,)))
    e0 = np.arctan2(fx[:, 2], np.hypot(fx[:, 0], fx[:, 1]))
    yaw = yaw_rad(q_wxyz)[:, None]
    elev = np.clip(e0[:, None] + cfg.beam_angles_rad()[None], -1.5690, 1.5690)
    return np.stack([np.cos(elev) * np.cos(yaw), np.cos(elev) * np.sin(yaw), np.sin(elev)], axis=-1)


def _resize_axis(n_in: int, n_out: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Source indices (i0, i1) and weight of i1 for a bilinear resize with half-pixel centres
    (torch ``interpolate(mode="bilinear", align_corners=False)``, no antialiasing)."""
    src = np.maximum((np.arange(n_out) + 0.5) * (n_in / n_out) - 0.5, 0.0)
    i0 = np.minimum(np.floor(src).astype(np.int64), n_in - 1)
    i1 = np.minimum(i0 + 1, n_in - 1)
    return i0, i1, src - i0


def preprocess_depth(depth_m: np.ndarray, far_m: float, hw: tuple[int, int]) -> np.ndarray:
    """Depth images [..., H, W] along the optical axis [m] (no return: ``far_m``) to the student's
    input: clipped to [0, far_m], resized to ``hw`` (bilinear, half-pixel centres), mapped to
    [-0.5, 0.5] as ``d / far_m - 0.5``."""
    x = np.clip(np.asarray(depth_m, dtype=np.float64), 0.0, far_m)
    r0, r1, wr = _resize_axis(x.shape[-2], hw[0])
    c0, c1, wc = _resize_axis(x.shape[-1], hw[1])
    rows = x[..., r0, :] * (1.0 - wr)[:, None] + x[..., r1, :] * wr[:, None]
    img = rows[..., c0] * (1.0 - wc) + rows[..., c1] * wc
    return img / far_m - 0.5


def depth_camera_rays_w(base_pos_w_m: np.ndarray, q_wxyz: np.ndarray, cfg: DepthCameraConfig = DepthCameraConfig()):
    """(origins [N, 3], unit directions [N, H*W, 3], cos of each ray to the optical axis [H*W]) of
    the head camera in the world, for a simulator that renders the depth image by ray casts
    (depth = distance along the ray times that cosine)."""
    rays_c = cfg.ray_dirs_c().astype(np.float64)
    half = 0.5 * np.deg2rad(cfg.pitch_down_deg)
    mount = np.array([np.cos(half), 0.0, np.sin(half), 0.0])  # pitch about the base y axis, nose down
    d_b = quat_rotate(np.broadcast_to(mount, rays_c.shape[:-1] + (4,)), rays_c)
    n = base_pos_w_m.shape[0]
    d_w = quat_rotate(q_wxyz[:, None], np.broadcast_to(d_b, (n,) + d_b.shape))
    o = base_pos_w_m + quat_rotate(q_wxyz, np.broadcast_to(np.asarray(cfg.pos_b, dtype=np.float64), (n, 3)))
    return o, d_w, rays_c[:, 0]


def heading_yaw_rate(heading_rad, yaw: np.ndarray, kp: float, max_rate_rad_s: float) -> np.ndarray:
    """The env's yaw-rate command [rad/s] that turns the base toward a commanded world heading:
    ``clip(kp * wrap(heading - yaw), -max, max)`` with the error wrapped to [-pi, pi)."""
    err = np.remainder(np.asarray(heading_rad) - yaw + np.pi, 2 * np.pi) - np.pi
    return np.clip(kp * err, -max_rate_rad_s, max_rate_rad_s)
