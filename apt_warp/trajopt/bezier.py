"""Bezier (Bernstein) curves on u in [0, 1] and the exact operations the force model needs.

Curves are given by control points; everything is converted once to power-basis coefficients
(lowest order first) so that batched evaluation is a Horner loop over numpy arrays.
"""

from __future__ import annotations

from math import comb

import numpy as np


def bernstein_to_power(ctrl: np.ndarray) -> np.ndarray:
    """Power-basis coefficients c (c[k] multiplies u^k) of the Bezier curve with control points ``ctrl``."""
    ctrl = np.asarray(ctrl, dtype=np.float64)
    n = ctrl.shape[0] - 1
    out = np.zeros(n + 1)
    # b_{i,n}(u) = C(n,i) u^i (1-u)^(n-i) = sum_k C(n,i) C(n-i,k-i) (-1)^(k-i) u^k
    for i in range(n + 1):
        for k in range(i, n + 1):
            out[k] += ctrl[i] * comb(n, i) * comb(n - i, k - i) * (-1.0) ** (k - i)
    return out


def poly_integral(c: np.ndarray) -> np.ndarray:
    """Coefficients of the antiderivative that vanishes at u = 0."""
    c = np.asarray(c, dtype=np.float64)
    return np.concatenate([[0.0], c / np.arange(1, c.shape[0] + 1)])


def poly_mul_linear(c: np.ndarray, a0: float, a1: float) -> np.ndarray:
    """Coefficients of (a0 + a1 u) * p(u)."""
    c = np.asarray(c, dtype=np.float64)
    out = np.zeros(c.shape[0] + 1)
    out[:-1] += a0 * c
    out[1:] += a1 * c
    return out


def polyval(c: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Evaluate the power-basis polynomial ``c`` at ``u`` (any shape) by Horner's rule."""
    out = np.full(np.shape(u), c[-1], dtype=np.float64)
    for ck in c[-2::-1]:
        out *= u
        out += ck
    return out


def de_casteljau(ctrl: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Evaluate a Bezier curve by de Casteljau's algorithm (an independent reference for tests)."""
    pts = [np.full(np.shape(u), float(p)) for p in ctrl]
    while len(pts) > 1:
        pts = [(1.0 - u) * a + u * b for a, b in zip(pts[:-1], pts[1:])]
    return pts[0]


class PulseShape:
    """One stance force profile f(u) = sum c_k u^k on u in [0, 1] and its repeated integrals.

    ``integral[j]`` is the j-fold antiderivative from u = 0; ``total[j]`` its value at u = 1.
    In time, a pulse of scale s starting at ``a`` and lasting ``d`` has
    ``int_a^t ... (j times) f = s d^j I_j(u)`` for ``u = (t - a)/d <= 1``.
    """

    def __init__(self, coeffs: np.ndarray, max_integrals: int = 3):
        self.coeffs = np.asarray(coeffs, dtype=np.float64)
        self.integral = [self.coeffs]
        for _ in range(max_integrals):
            self.integral.append(poly_integral(self.integral[-1]))
        self.total = [float(np.sum(c)) for c in self.integral]

    @property
    def mean(self) -> float:
        """Integral of f over u in [0, 1]."""
        return self.total[1]

    @property
    def centroid(self) -> float:
        """Normalised time of the force centroid, int u f du / int f du."""
        return float(np.sum(poly_integral(poly_mul_linear(self.coeffs, 0.0, 1.0)))) / self.mean
