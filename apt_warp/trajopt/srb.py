"""Sagittal single rigid body with Bezier ground reaction forces, evaluated in closed form.

Coordinates (world): x forward [m], z up [m], pitch theta about +y [rad] (MuJoCo's sign: theta > 0
is nose down). The body is the whole robot (mass m, pitch inertia I about the COM, legs massless),
its COM at ``com_b`` in the base frame (from the MJCF, standing pose), the hips (HFE axes) at
``hfe_b - com_b``. The mean COM height over a cycle is the grid's body height plus com_b_z (the
base would be at the grid height if level).

Forces. Leg i has one stance of duration ``d`` per cycle ``T = stance + swing``, touching down at
``phase_i * T``. Its vertical GRF is ``Fz = s B(u)``, ``u = (t - t_td)/d``, a Bezier curve whose
scale ``s = m g T / (4 d mean(B))`` makes the four stances carry the weight over a cycle (vertical
momentum balance, paper eq. 1). The horizontal GRF points from the foot at the nominal hip:
``Fx = Fz v (t - t_c) / h`` (t_c the force centroid), so every stance has zero net horizontal
impulse (horizontal balance) and the forward speed is periodic. Both are prescribed in time.

Feet. The contact point of a stance is fixed on the ground at ``x(t_c) + L_i + d_foot``:
under the hip at the force centroid, shifted by one common offset ``d_foot`` [m] that is solved in
closed form so the cycle's angular impulse about the COM vanishes (angular momentum balance).

Body motion: x(t), z(t) are sums of repeated Bezier integrals; the pitch torque
``tau = (p_foot - p_com) x F`` uses the true COM path, so it is a piecewise polynomial of degree
2n+3 between contact events. It is recovered exactly from 2n+4 Chebyshev samples per segment and
integrated twice analytically. Everything is affine in the decision variables
``u = (zd0, th0, thd0)`` (the mean body height is fixed to the grid value, which sets z0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from apt_warp.physics import GRAVITY_M_S2
from apt_warp.trajopt.bezier import PulseShape, bernstein_to_power, poly_integral, poly_mul_linear, polyval


@dataclass(frozen=True)
class BodyParams:
    mass_kg: float
    pitch_inertia_kgm2: float
    hip_x_b_m: np.ndarray  # (4,) HFE x relative to the COM, body frame [m], leg order FL, FR, HL, HR
    hip_z_b_m: np.ndarray  # (4,) HFE z relative to the COM, body frame [m]
    com_b_m: np.ndarray  # (2,) COM (x, z) in the base frame [m]
    gravity_mps2: float = GRAVITY_M_S2

    @classmethod
    def from_robot(cls, spec, gravity_mps2: float = GRAVITY_M_S2) -> "BodyParams":
        com = np.asarray(getattr(spec, "com_b_m", np.zeros(3)), dtype=np.float64)[[0, 2]]
        hfe = np.asarray(spec.hfe_pos_b_m, dtype=np.float64)
        return cls(spec.total_mass_kg, spec.body_pitch_inertia_kgm2, hfe[:, 0] - com[0], hfe[:, 2] - com[1], com,
                   gravity_mps2)


class ForceShapes:
    """The vertical and horizontal stance profiles (power basis in u) shared by all trajectories."""

    def __init__(self, bezier_ctrl: tuple[float, ...]):
        ctrl = np.asarray(bezier_ctrl, dtype=np.float64)
        if np.any(ctrl < 0):
            raise ValueError("GRF Bezier control points must be >= 0 (the ground only pushes)")
        self.degree = ctrl.shape[0] - 1
        self.fz = PulseShape(bernstein_to_power(ctrl))
        self.u_c = self.fz.centroid
        self.fx = PulseShape(poly_mul_linear(self.fz.coeffs, -self.u_c, 1.0))  # B(u) (u - u_c)


def _pulse_integrals(shape: PulseShape, scale, start, dur, t, j: int) -> np.ndarray:
    """j-fold time integral from -inf to t of a pulse (j = 0 is the force itself); broadcasting."""
    u = np.clip((t - start) / dur, 0.0, 1.0)
    if j == 0:
        inside = ((t - start) >= 0) & ((t - start) <= dur)
        return np.where(inside, scale * polyval(shape.integral[0], u), 0.0)
    tail = np.maximum(t - start - dur, 0.0)
    out = 0.0
    fact = 1.0
    for i in range(j, 0, -1):  # sum_i s d^i I_i(u) tail^(j-i)/(j-i)!
        out = out + scale * dur**i * polyval(shape.integral[i], u) * tail ** (j - i) / fact
        fact *= j - i + 1
    return out


def _from_zero(shape, scale, start, dur, t, j: int) -> np.ndarray:
    """j-fold integral from 0 to t (zero initial conditions at t = 0), j in 1..3; t broadcasts
    against the pulse arrays along the last axis."""
    t0 = np.zeros(np.broadcast_shapes(np.shape(start), np.shape(dur)))
    out = _pulse_integrals(shape, scale, start, dur, t, j)
    for i in range(1, j + 1):  # subtract the Taylor polynomial of the state at t = 0
        p0 = _pulse_integrals(shape, scale, start, dur, t0, i)
        out = out - p0 * t ** (j - i) / float(np.prod(np.arange(1, j - i + 1)))
    return out


@dataclass
class BodyBatch:
    """N trajectories of one gait (arrays [N]) and the closed-form quantities of their body motion.

    Legs that touch down together (trot: FL+HR, FR+HL) share one force pulse of double weight for
    the body dynamics; their feet still sit under their own hips.
    """

    speed: np.ndarray  # [m/s]
    height: np.ndarray  # mean base height [m]
    stance: np.ndarray  # [s]
    swing: np.ndarray  # [s]
    phase: tuple[float, float, float, float]  # touchdown phase of each leg (FL, FR, HL, HR)
    params: BodyParams
    shapes: ForceShapes

    def __post_init__(self):
        m, g, n = self.params.mass_kg, self.params.gravity_mps2, self.speed.shape[0]
        self.speed, self.height, self.stance, self.swing = (
            np.asarray(a, dtype=np.float64) for a in (self.speed, self.height, self.stance, self.swing))
        self.period = self.stance + self.swing
        T = self.period
        phases = np.unique(np.asarray(self.phase, dtype=np.float64))
        self.group_phase = phases
        self.leg_group = np.array([int(np.flatnonzero(phases == p)[0]) for p in self.phase])
        G = phases.shape[0]
        mult = np.bincount(self.leg_group, minlength=G).astype(np.float64)
        td = phases[None, :] * T[:, None]  # [N, G]
        # Pulse p = group + G k: this cycle's stance (k = 0) and the previous one (k = 1, wraps in).
        self.p_start = np.concatenate([td, td - T[:, None]], axis=1)  # [N, 2G]
        self.p_mult = np.tile(mult, 2)
        self.dur = self.stance[:, None]
        self.sz = (m * g * T / (4.0 * self.stance * self.shapes.fz.mean))[:, None]  # [N, 1] per leg [N]
        self.sx = self.sz * (self.speed * self.stance / self.height)[:, None]
        # Horizontal motion: x0 = 0, xd0 makes the mean speed over the cycle equal to the command.
        self.xd0 = self.speed - self._x_forced(T[:, None])[:, 0] / T
        # Vertical: z(t) = z_a(t) + zd0 (t - T/2), the cycle mean of z equal to the grid height.
        zT = self._z_forced(T[:, None])[:, 0]
        zbar = (self._sum(self.shapes.fz, self.sz, T[:, None], 3)[:, 0] / m - g * T**3 / 6.0) / T
        self.z_offset = self.height + self.params.com_b_m[1] - zbar
        self.zd0_periodic = -zT / T
        self.zT_forced = zT
        # Foot contact points under the hip at the force centroid (periodic extension of x).
        tc = td[:, self.leg_group] + self.shapes.u_c * self.stance[:, None]  # [N, 4]
        wrap = tc >= T[:, None]
        x_tc = self.x(np.where(wrap, tc - T[:, None], tc)) + np.where(wrap, (self.speed * T)[:, None], 0.0)
        self.foot_x0 = x_tc + self.params.hip_x_b_m[None, :]  # [N, 4] before the balance offset
        stride = (self.speed * T)[:, None]
        gsum = np.stack([self.foot_x0[:, self.leg_group == k].sum(1) for k in range(G)], axis=1)
        self._pulse_foot_sum = np.concatenate([gsum, gsum - mult[None, :] * stride], axis=1)  # [N, 2G]
        self.foot_offset = np.zeros(n)
        self._build_pitch()

    # ---- translational motion -------------------------------------------------------------
    def _sum(self, shape, scale, t, j):
        """sum over the pulses of the j-fold integral from 0 to t; t [N, K] -> [N, K]."""
        w = (scale * self.p_mult[None, :])[:, :, None]
        return _from_zero(shape, w, self.p_start[:, :, None], self.dur[:, :, None], t[:, None, :], j).sum(1)

    def _x_forced(self, t):
        return self._sum(self.shapes.fx, self.sx, t, 2) / self.params.mass_kg

    def _z_forced(self, t):
        return self._sum(self.shapes.fz, self.sz, t, 2) / self.params.mass_kg - 0.5 * self.params.gravity_mps2 * t**2

    def x(self, t):
        """Body x [m] at times t [N, K] in [0, T]."""
        return self.xd0[:, None] * t + self._x_forced(t)

    def xd(self, t):
        return self.xd0[:, None] + self._sum(self.shapes.fx, self.sx, t, 1) / self.params.mass_kg

    def z_a(self, t):
        """COM height without the zd0 term [m]; z = z_a + zd0 (t - T/2)."""
        return self.z_offset[:, None] + self._z_forced(t)

    def zd_a(self, t):
        return self._sum(self.shapes.fz, self.sz, t, 1) / self.params.mass_kg - self.params.gravity_mps2 * t

    def pulse_forces(self, t):
        """One leg's (Fz, Fx) [N] of each pulse, [N, 2G, K], at times t [N, K]."""
        args = (self.p_start[:, :, None], self.dur[:, :, None], t[:, None, :], 0)
        return (_pulse_integrals(self.shapes.fz, self.sz[:, :, None], *args),
                _pulse_integrals(self.shapes.fx, self.sx[:, :, None], *args))

    def leg_forces(self, t):
        """(Fz, Fx) of each leg [N, K, 4] [N] at times t [N, K] in [0, T]."""
        fz, fx = self.pulse_forces(t)
        G = self.group_phase.shape[0]
        fz, fx = fz[:, :G] + fz[:, G:], fx[:, :G] + fx[:, G:]  # the two pulses never overlap
        return np.moveaxis(fz[:, self.leg_group], 1, 2), np.moveaxis(fx[:, self.leg_group], 1, 2)

    def foot_x(self):
        """[N, 4] contact point x [m] of each leg's stance that touches down in [0, T)."""
        return self.foot_x0 + self.foot_offset[:, None]

    # ---- pitch ------------------------------------------------------------------------------
    def torque_channels(self, t):
        """Pitch torque about the COM [N m] split as tau = tau_a + zd0 tau_b + d_foot tau_c; [N, K, 3]."""
        fz, fx = self.pulse_forces(t)
        fx_sum = np.einsum("p,npk->nk", self.p_mult, fx)
        fz_sum = np.einsum("p,npk->nk", self.p_mult, fz)
        x = self.x(t)
        # tau_y = r_z Fx - r_x Fz with r = (x_f - x, 0 - z)
        tau_a = -self.z_a(t) * fx_sum - (np.einsum("np,npk->nk", self._pulse_foot_sum, fz) - x * fz_sum)
        tau_b = -(t - 0.5 * self.period[:, None]) * fx_sum
        tau_c = -fz_sum
        return np.stack([tau_a, tau_b, tau_c], axis=-1)

    def _build_pitch(self):
        T = self.period
        n = T.shape[0]
        q = 2 * self.shapes.degree + 4  # nodes: exact for the degree-(2n+3) torque polynomial
        G = self.group_phase.shape[0]
        ev = np.concatenate([self.p_start[:, :G], self.p_start[:, :G] + self.stance[:, None]], axis=1)
        ev = np.mod(ev, T[:, None])
        bp = np.sort(np.concatenate([np.zeros((n, 1)), ev, T[:, None]], axis=1), axis=1)  # [N, 2G+2]
        self.bp = bp
        self.seg_dt = np.diff(bp, axis=1)  # [N, S]
        S = self.seg_dt.shape[1]
        sig = np.cos(np.pi * (np.arange(q) + 0.5) / q)
        vinv = np.linalg.inv(np.vander(sig, q, increasing=True))
        tn = bp[:, :-1, None] + 0.5 * (sig[None, None, :] + 1.0) * self.seg_dt[:, :, None]  # [N, S, q]
        tau = self.torque_channels(tn.reshape(n, -1)).reshape(n, S, q, 3)
        coef = np.einsum("ij,nsjc->nsci", vinv, tau)  # [N, S, 3, q] in sigma, lowest first
        # P(s) = int_{-1}^{s} p, PP(s) = int_{-1}^{s} P  (in sigma units)
        integ = np.array([poly_integral(np.eye(q)[i]) for i in range(q)])  # [q, q+1]
        P = coef @ integ
        P[..., 0] -= polyval_batch(P, -1.0)
        integ2 = np.array([poly_integral(np.eye(q + 1)[i]) for i in range(q + 1)])
        PP = P @ integ2
        PP[..., 0] -= polyval_batch(PP, -1.0)
        half = 0.5 * self.seg_dt[:, :, None]
        inv_i = 1.0 / self.params.pitch_inertia_kgm2
        d_om = half * polyval_batch(P, 1.0) * inv_i  # [N, S, 3]
        d_th_extra = half**2 * polyval_batch(PP, 1.0) * inv_i
        om0 = np.concatenate([np.zeros((n, 1, 3)), np.cumsum(d_om, axis=1)[:, :-1]], axis=1)
        d_th = om0 * self.seg_dt[:, :, None] + d_th_extra
        th0 = np.concatenate([np.zeros((n, 1, 3)), np.cumsum(d_th, axis=1)[:, :-1]], axis=1)
        self._P, self._PP, self._om0, self._th0 = P, PP, om0, th0
        self.node_t = tn  # [N, S, q] Chebyshev nodes of every segment [s]
        self.node_sigma = sig
        self.node_weight = fejer_weights(q)[None, None, :] * half / T[:, None, None]  # sums to 1 per row
        self.Th_T = th0[:, -1] + d_th[:, -1]  # [N, 3] Theta channels at T
        self.Thd_T = om0[:, -1] + d_om[:, -1]
        # Angular balance: the foot offset that makes thd periodic on the periodic z orbit.
        self.foot_offset = -(self.Thd_T[:, 0] + self.zd0_periodic * self.Thd_T[:, 1]) / self.Thd_T[:, 2]

    def pitch_at_nodes(self):
        """Forced pitch Theta [N, S*q, 3] at the segment nodes (see ``node_t``), no gather needed."""
        n, S = self.seg_dt.shape
        q = self.node_sigma.shape[0]
        vpp = self.node_sigma[None, :] ** np.arange(self._PP.shape[-1])[:, None]  # [D, q]
        half = (0.5 * self.seg_dt)[:, :, None, None]
        dt_loc = (self.node_t - self.bp[:, :-1, None])[..., None]  # [N, S, q, 1]
        th = (self._th0[:, :, None, :] + self._om0[:, :, None, :] * dt_loc
              + half**2 * np.einsum("nscd,dq->nsqc", self._PP, vpp) / self.params.pitch_inertia_kgm2)
        return th.reshape(n, S * q, 3)

    def pitch(self, t, zd0):
        """theta(t) - th0 - thd0 t and its rate [rad], [rad/s] for the solved zd0 [N]; t [N, K] in [0, T]."""
        n, k = t.shape
        S = self.seg_dt.shape[1]
        w = np.stack([np.ones(n), zd0, self.foot_offset], axis=1)  # channel weights a, b, c
        # One combined channel per segment: [th0, om0, P (q+1), PP (q+2)], gathered by flat row.
        packed = np.concatenate([self._th0[..., None], self._om0[..., None], self._P, self._PP], axis=-1)
        packed = np.einsum("nscd,nc->nsd", packed, w).reshape(n * S, -1)
        j = np.clip((t[:, :, None] >= self.bp[:, None, 1:-1]).sum(-1), 0, S - 1)  # segment index [N, K]
        rows = (j + S * np.arange(n)[:, None]).reshape(-1)
        g = packed[rows].reshape(n, k, -1)
        b = np.take_along_axis(self.bp, j, 1)
        dt = np.take_along_axis(self.seg_dt, j, 1)
        sig = np.where(dt > 0, 2.0 * (t - b) / np.where(dt > 0, dt, 1.0) - 1.0, 1.0)
        q1 = self._P.shape[-1]
        half = 0.5 * dt
        inv_i = 1.0 / self.params.pitch_inertia_kgm2
        om = g[..., 1] + half * horner_last(g[..., 2:2 + q1], sig) * inv_i
        th = g[..., 0] + g[..., 1] * (t - b) + half**2 * horner_last(g[..., 2 + q1:], sig) * inv_i
        return th, om


def fejer_weights(q: int) -> np.ndarray:
    """Fejer's first quadrature rule on the Chebyshev nodes cos(pi (k + 1/2) / q) of [-1, 1]."""
    th = np.pi * (np.arange(q) + 0.5) / q
    j = np.arange(1, q // 2 + 1)
    return (2.0 / q) * (1.0 - 2.0 * (np.cos(2.0 * np.outer(th, j)) / (4.0 * j**2 - 1.0)).sum(1))


def polyval_batch(c: np.ndarray, s: float) -> np.ndarray:
    """Evaluate polynomials with coefficients on the last axis at the scalar s."""
    return c @ (s ** np.arange(c.shape[-1]))


def horner_last(c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Evaluate polynomials c [..., D] at s [...] (broadcast over leading axes)."""
    out = c[..., -1].copy()
    for i in range(c.shape[-1] - 2, -1, -1):
        out = out * s + c[..., i]
    return out
