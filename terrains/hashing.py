"""Counter-based random numbers shared by the Warp generators and their numpy reference.

A terrain must be identical for a seed wherever it is generated, so no sequential RNG state is
used: every random quantity is a pure hash of (seed, lane, section, key). ``lowbias32`` is Chris
Wellons' 32-bit integer finaliser; the numpy twins below reproduce it bit for bit.
"""

from __future__ import annotations

import numpy as np
import warp as wp

_M1 = wp.constant(wp.uint32(0x7FEB352D))
_M2 = wp.constant(wp.uint32(0x846CA68B))
_INV_2_24 = wp.constant(1.0 / 16777216.0)


@wp.func
def lowbias32(x: wp.uint32) -> wp.uint32:
    x = x ^ (x >> wp.uint32(16))
    x = x * _M1
    x = x ^ (x >> wp.uint32(15))
    x = x * _M2
    x = x ^ (x >> wp.uint32(16))
    return x


@wp.func
def hash4(seed: wp.uint32, a: int, b: int, c: int) -> wp.uint32:
    """Hash of a seed and three non-negative integer keys."""
    h = lowbias32(seed)
    h = lowbias32(h ^ wp.uint32(a))
    h = lowbias32(h ^ wp.uint32(b))
    return lowbias32(h ^ wp.uint32(c))


@wp.func
def hash_unit(h: wp.uint32) -> float:
    """Map a hash to [0, 1) with 24 bits (exact in float32)."""
    return float(h >> wp.uint32(8)) * _INV_2_24


@wp.func
def hash_int(h: wp.uint32, lo: int, hi: int) -> int:
    """Map a hash to an integer in [lo, hi] (inclusive)."""
    return lo + int(h % wp.uint32(hi - lo + 1))


# ----------------------------------------------------------------------------- numpy twins


def np_lowbias32(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x).astype(np.uint32)
    with np.errstate(over="ignore"):  # uint32 products wrap, as in the kernel
        x = x ^ (x >> np.uint32(16))
        x = x * np.uint32(0x7FEB352D)
        x = x ^ (x >> np.uint32(15))
        x = x * np.uint32(0x846CA68B)
        return x ^ (x >> np.uint32(16))


def _u32(v) -> np.ndarray:
    return np.asarray(v, dtype=np.int64).astype(np.uint32)


def np_hash4(seed, a, b, c) -> np.ndarray:
    h = np_lowbias32(_u32(seed))
    h = np_lowbias32(h ^ _u32(a))
    h = np_lowbias32(h ^ _u32(b))
    return np_lowbias32(h ^ _u32(c))


def np_hash_unit(h: np.ndarray) -> np.ndarray:
    return (h >> np.uint32(8)).astype(np.float32) * np.float32(1.0 / 16777216.0)


def np_hash_int(h: np.ndarray, lo, hi) -> np.ndarray:
    lo = np.asarray(lo, dtype=np.int64)
    n = (np.asarray(hi, dtype=np.int64) - lo + 1).astype(np.uint32)
    return lo + (h % n).astype(np.int64)
