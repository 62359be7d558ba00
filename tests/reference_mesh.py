"""Test helper (no tests here): the heightfield as an explicit Warp BVH mesh, the independent
reference for the kernels' grid ray casts."""

import numpy as np
import warp as wp


def heightfield_mesh(h, origin, res, split="p00-p11"):
    """A Warp BVH mesh of the heightfield's triangles, cells split along p00-p11 (MuJoCo's hfield) or
    p01-p10 (the other diagonal)."""
    nrow, ncol = h.shape
    r, c = np.meshgrid(np.arange(nrow), np.arange(ncol), indexing="ij")
    verts = np.stack([origin[0] + c * res, origin[1] + r * res, h], axis=-1).reshape(-1, 3)
    v = (r * ncol + c)[:-1, :-1].ravel()
    if split == "p00-p11":
        tris = np.concatenate([np.stack([v, v + 1, v + ncol + 1], 1), np.stack([v, v + ncol + 1, v + ncol], 1)])
    elif split == "p01-p10":
        tris = np.concatenate([np.stack([v, v + 1, v + ncol], 1), np.stack([v + 1, v + ncol + 1, v + ncol], 1)])
    else:
        raise ValueError(f"split must be 'p00-p11' or 'p01-p10', got {split!r}")
    return wp.Mesh(points=wp.array(verts, dtype=wp.vec3, device="cpu"),
                   indices=wp.array(tris.ravel().astype(np.int32), dtype=wp.int32, device="cpu"))
