"""Batched depth images of the terrain from a head-mounted pinhole camera: one thread per
(world, pixel), each casting its pixel's ray through the heightfield (:func:`kernels.raycast.raycast_grid`,
exact on the collision triangulation).

Depth is measured along the optical axis (what a RealSense reports, Newton ``SensorCamera``'s
``forward_depth_image``), not along the ray, and clipped at ``far_m``: pixels that see nothing
within ``far_m`` of depth (sky, far ground) read ``far_m``. Only the terrain is seen; the robot's
own legs are not rendered. Images are ``out[W, height, width]``, row 0 at the top, column 0 at the
left. No torch and no env code here.
"""

from __future__ import annotations

import math

import warp as wp

from kernels.height_samples import HeightGrid, all_worlds
from kernels.raycast import raycast_grid
from kernels.sensor_layout import DepthCameraConfig


@wp.kernel
def depth_image_kernel(
    grid: HeightGrid,
    base_pos: wp.array(dtype=wp.vec3),  # [W] [m]
    base_quat: wp.array(dtype=wp.quat),  # [W] xyzw
    cam_pos_b: wp.vec3,  # optical centre in the base frame [m]
    cam_quat_b: wp.quat,  # camera frame (x optical axis, y left, z up) in the base frame
    rays_c: wp.array(dtype=wp.vec3),  # [H * Wd] unit, camera frame, row-major
    width: int,
    far: float,
    active: wp.array(dtype=wp.bool),  # [W] worlds to render (others keep their image)
    out: wp.array3d(dtype=wp.float32),  # [W, H, Wd] depth along the optical axis [m]
):
    w, p = wp.tid()
    if not active[w]:
        return
    q = base_quat[w]
    o = base_pos[w] + wp.quat_rotate(q, cam_pos_b)
    dc = rays_c[p]
    t = raycast_grid(grid, o, wp.quat_rotate(q * cam_quat_b, dc), far / dc[0])
    depth = far
    if t >= 0.0:
        depth = wp.min(t * dc[0], far)
    out[w, p // width, p % width] = depth


def camera_quat_b(cfg: DepthCameraConfig) -> wp.quat:
    """The camera frame in the base frame: the mount's pitch about the base y axis (nose down > 0)."""
    return wp.quat_from_axis_angle(wp.vec3(0.0, 1.0, 0.0), math.radians(cfg.pitch_down_deg))


class DepthCamera:
    """Ray table and launch for one camera model; :meth:`launch` fills ``out[W, height, width]``
    (one launch, graph-capturable)."""

    def __init__(self, cfg: DepthCameraConfig | None = None, device=None):
        self.cfg = cfg or DepthCameraConfig()
        self.rays_c = wp.array(self.cfg.ray_dirs_c(), dtype=wp.vec3, device=device)

    def launch(self, grid: HeightGrid, base_pos: wp.array, base_quat: wp.array, out: wp.array,
               active: wp.array | None = None) -> None:
        """Render the worlds where ``active`` [W] (wp.bool, default all) is true; the others keep their image."""
        c, n = self.cfg, base_pos.shape[0]
        if tuple(out.shape) != (n, c.height, c.width):
            raise ValueError(f"out must have shape ({n}, {c.height}, {c.width}), got {tuple(out.shape)}")
        wp.launch(depth_image_kernel, dim=(n, c.height * c.width),
                  inputs=[grid, base_pos, base_quat, wp.vec3(*c.pos_b), camera_quat_b(c), self.rays_c, c.width,
                          c.far_m, all_worlds(n, out.device) if active is None else active], outputs=[out],
                  device=out.device)
