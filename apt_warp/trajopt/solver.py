"""Batched Newton's method for the periodic initial condition of every trajectory (paper eq. 2).

Decision variables per trajectory: ``u = (zd0 [m/s], th0 [rad], thd0 [rad/s])``. The mean body
height over the cycle is fixed to the grid value (that sets z0 from zd0), and the forces are
prescribed in time, so z_T - z_0 depends on zd0, not on z0. The cost is

    f(u) = e_z^2 + e_th^2 + l1 e_thd^2 + l2 th_max(u)^2,
    e_z = z_T - z_0,  e_th = th_T - th_0,  e_thd = thd_T - thd_0,

with ``e = A u + b`` affine (closed form from :class:`~apt_warp.trajopt.srb.BodyBatch`) and
``th_max`` a smooth maximum of |theta|: the L_p norm over the cycle ``(1/T int th^p dt)^(1/p)``
with even p, by Fejer quadrature on the Chebyshev nodes of each contact segment. Gradient and Hessian are analytic; the update is
``u <- u - alpha H^-1 grad`` with alpha = 1 for all trajectories at once ([N, 3, 3] solves).
Where a variable does not enter f (th0 when l2 = 0) its Hessian row is zero; the step for it is
set to zero, so it keeps its initial guess 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from apt_warp.trajopt.config import SolverConfig
from apt_warp.trajopt.srb import BodyBatch


@dataclass
class Solution:
    u: np.ndarray  # [N, 3] (zd0, th0, thd0)
    cost: np.ndarray  # [N] f at the solution
    residual: np.ndarray  # [N] periodicity part of f
    errors: np.ndarray  # [N, 3] (e_z [m], e_th [rad], e_thd [rad/s])
    theta_max: np.ndarray  # [N] max |theta| over the cost's samples [rad]
    grad_norm: np.ndarray  # [N]
    iterations: np.ndarray  # [N] Newton iterations used
    converged: np.ndarray  # [N] bool


class PeriodicityProblem:
    """The affine periodicity residuals and pitch samples of a batch, ready for Newton."""

    def __init__(self, body: BodyBatch, lambda1: float, lambda2: np.ndarray, cfg: SolverConfig):
        T = body.period
        n = T.shape[0]
        self.lambda1, self.lambda2, self.cfg = lambda1, np.asarray(lambda2, dtype=np.float64), cfg
        self.A = np.zeros((n, 3, 3))
        self.A[:, 0, 0] = T  # e_z = zd0 T + Z(T)
        self.A[:, 1, 0] = body.Th_T[:, 1]  # e_th = thd0 T + Theta_0(T) + zd0 Theta_b(T)
        self.A[:, 1, 2] = T
        self.A[:, 2, 0] = body.Thd_T[:, 1]  # e_thd = Thetad_0(T) + zd0 Thetad_b(T)
        d = body.foot_offset
        self.b = np.stack(
            [body.zT_forced, body.Th_T[:, 0] + d * body.Th_T[:, 2], body.Thd_T[:, 0] + d * body.Thd_T[:, 2]], axis=1
        )
        self.w = np.array([1.0, 1.0, lambda1])
        self.hess_resid = 2.0 * np.einsum("nki,k,nkj->nij", self.A, self.w, self.A)  # constant: e is affine
        # Pitch samples: the Chebyshev nodes of every contact segment, weighted by Fejer's rule,
        # so the power mean is the L_p norm of theta over the cycle, (1/T int |th|^p dt)^(1/p).
        tk = body.node_t.reshape(n, -1)
        self.sample_w = body.node_weight.reshape(n, -1)
        th = body.pitch_at_nodes()
        th0, thb = th[..., 0] + d[:, None] * th[..., 2], th[..., 1]
        if cfg.max_on_periodic_orbit:
            # theta_k on the periodic orbit through th0: zd0, thd0 at their periodic values.
            zd = body.zd0_periodic[:, None]
            thd = -(self.b[:, 1] + body.zd0_periodic * self.A[:, 1, 0]) / T
            self.th_const = th0 + zd * thb + thd[:, None] * tk
            self.th_grad = None
        else:
            self.th_const = th0
            self.th_grad = np.stack([thb, np.ones_like(tk), tk], axis=-1)  # d theta_k / du

    def theta_samples(self, u: np.ndarray) -> np.ndarray:
        if self.th_grad is None:
            return self.th_const + u[:, 1:2]
        return self.th_const + np.einsum("nkc,nc->nk", self.th_grad, u)

    def errors(self, u: np.ndarray) -> np.ndarray:
        return np.einsum("nij,nj->ni", self.A, u) + self.b

    def evaluate(self, u: np.ndarray):
        """(f, grad [N, 3], hess [N, 3, 3], periodicity residual, theta_max) at u."""
        e = self.errors(u)
        resid = (self.w * e**2).sum(1)
        grad = 2.0 * np.einsum("nji,nj->ni", self.A, self.w * e)
        hess = self.hess_resid.copy()
        l2 = self.lambda2
        if not np.any(l2 > 0):  # trot: the cost is the quadratic periodicity part only
            return resid, grad, hess, resid, e, np.abs(self.theta_samples(u)).max(1)
        th = self.theta_samples(u)
        p = self.cfg.smooth_max_power
        # Homogeneity: M(th) = s M(th / s) for a constant s > 0, so scaling only avoids underflow.
        s = np.maximum(np.abs(th).max(1), 1e-300)
        r = th / s[:, None]
        wk = self.sample_w
        S = (wk * (r**p if p != 4 else (r * r) ** 2)).sum(1)  # [N], > 0 unless theta is identically zero
        S = np.where(S > 0, S, 1.0)
        M = s * S ** (1.0 / p)
        # dS/d(th/s) . d th/du and the second derivative; d th_k/du = (gb_k, 1, gt_k)
        r2 = r ** (p - 2) if p != 4 else r * r
        r1 = r2 * r
        dS = np.zeros_like(u)
        d2S = np.zeros_like(hess)
        r1, r2 = wk * r1, wk * r2
        dS[:, 1] = p * r1.sum(1)
        d2S[:, 1, 1] = p * (p - 1) * r2.sum(1)
        if self.th_grad is not None:
            gb, gt = self.th_grad[..., 0], self.th_grad[..., 2]
            dS[:, 0], dS[:, 2] = p * (r1 * gb).sum(1), p * (r1 * gt).sum(1)
            for i, gi in ((0, gb), (1, None), (2, gt)):
                for j, gj in ((0, gb), (1, None), (2, gt)):
                    if i == 1 and j == 1:
                        continue
                    w = r2 * (gi if gi is not None else 1.0) * (gj if gj is not None else 1.0)
                    d2S[:, i, j] = p * (p - 1) * w.sum(1)
        # M^2 = s^2 S^a with a = 2/p; th/s has gradient g/s
        a = 2.0 / p
        m2 = M**2
        Sa1 = S ** (a - 1.0)
        grad_m2 = (s * Sa1)[:, None] * a * dS
        hess_m2 = a * (Sa1[:, None, None] * d2S + (a - 1.0) * (S ** (a - 2.0))[:, None, None] * dS[:, :, None] * dS[:, None, :])
        f = resid + l2 * m2
        grad = grad + l2[:, None] * grad_m2
        hess = hess + l2[:, None, None] * hess_m2
        return f, grad, hess, resid, e, M


def solve_newton(problem: PeriodicityProblem, u0: np.ndarray | None = None) -> Solution:
    """Newton's method with the analytic gradient and Hessian, all trajectories together."""
    cfg = problem.cfg
    n = problem.b.shape[0]
    u = np.zeros((n, 3)) if u0 is None else np.array(u0, dtype=np.float64)
    active = np.ones(n, dtype=bool)
    iters = np.zeros(n, dtype=np.int64)
    for _ in range(cfg.max_iterations):
        f, grad, hess, *_ = problem.evaluate(u)
        dead = np.abs(np.diagonal(hess, axis1=1, axis2=2)) == 0.0  # variable absent from f
        h = hess + np.einsum("ni,ij->nij", dead.astype(float), np.eye(3))
        grad = np.where(dead, 0.0, grad)
        ok = active & np.isfinite(h).all((1, 2)) & np.isfinite(grad).all(1)
        step = np.zeros_like(u)
        if ok.any():
            step[ok] = np.linalg.solve(h[ok], -grad[ok][:, :, None])[:, :, 0]
        u = u + cfg.alpha * np.where(active[:, None], step, 0.0)
        iters += active
        active = active & ~(np.abs(step).max(1) < cfg.step_tol) & ok
        if not active.any():
            break
    f, grad, hess, resid, e, M = problem.evaluate(u)
    dead = np.abs(np.diagonal(hess, axis1=1, axis2=2)) == 0.0
    gnorm = np.linalg.norm(np.where(dead, 0.0, grad), axis=1)
    converged = np.isfinite(f) & (gnorm < cfg.grad_tol) & np.isfinite(u).all(1)
    theta_max = np.abs(problem.theta_samples(u)).max(1)  # the sampled max |theta|, for reports
    return Solution(u, f, resid, e, theta_max, gnorm, iters, converged)
