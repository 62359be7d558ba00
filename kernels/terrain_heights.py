"""Heights above the terrain of the base and the feet, one thread per world."""

from __future__ import annotations

import warp as wp

from kernels.height_samples import HeightGrid, grid_height


@wp.kernel
def terrain_heights_kernel(
    grid: HeightGrid,
    base_pos_w: wp.array(dtype=wp.vec3),  # [N] [m]
    foot_pos_w: wp.array2d(dtype=wp.vec3),  # [N, 4] foot-sphere centres [m]
    foot_radius_m: float,
    base_height: wp.array(dtype=wp.float32),  # [N] base z minus terrain under it [m] (output)
    foot_height: wp.array2d(dtype=wp.float32),  # [N, 4] sphere bottom minus terrain under it [m] (output)
):
    w = wp.tid()
    p = base_pos_w[w]
    base_height[w] = p[2] - grid_height(grid, p[0], p[1])
    for f in range(4):
        q = foot_pos_w[w, f]
        foot_height[w, f] = q[2] - foot_radius_m - grid_height(grid, q[0], q[1])
