"""The servo DSP's control laws (docs/model.md), as compiled pure functions of the
tick's inputs and the law's state. The caller (ServoCore) owns the state and integrates
the adaptation laws with the tick period, like the real DSP's fixed-step program.

Sign conventions are ours (docs/control.md): the contact reaction on the tool is
F = f_n n + f_t t with n the outward normal, so it acts on the joints as v f_n + v' f_t
(v = J^T n, v' = J^T t), and the tangential force model is f_t = sigma xi f_n with sigma
= +1 when the force pushes along travel (finishing mode 1) and -1 against it (friction,
finishing mode 2). With these, the hybrid law below gives the closed loop
M de_v + C e_v + F_v e_v = v e_fn + sigma v' xi_tilde f_n, and
V = 1/2 e_v^T M e_v + 1/2 beta_f e_vfn^2 + 1/2 xi_tilde^2 / gamma_f does not grow.

The surface model is flat for numba: geom = (kind, nx, ny, tx, ty, cx, cy) with kind 0 a
wall (constant n, t) and 1 a cylinder centred at (cx, cy) (n radial at the tip).

The laws are written out in scalars and return tuples of floats: a tick calls one every
4 ms from Python, and numba boxes each returned array in about a microsecond, as long
as a whole law takes in scalars. The desired row d is (q1, q2, qd1, qd2, qdd1, qdd2) and
beta_hat is (p1, p2, p3), both tuples of floats.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from shared.arm import coriolis_terms, jacobian_terms, mass_terms, tip_terms
from shared.config import RigConfig

# Step for the directional derivatives dQ/dt, d(vbar)/dt along qd.
_EPS = 1e-6


@dataclass(frozen=True)
class Gains:
    """The thesis's gains (diagonals of F_v, Lambda_p, G; lambda_tn) and beta_f, gamma_f."""

    fv: np.ndarray
    lam: np.ndarray
    adapt: np.ndarray
    lambda_tn: np.ndarray
    beta_f: float
    gamma_f: float
    sign_boundary: float

    @classmethod
    def from_config(cls, cfg: RigConfig) -> Gains:
        s = cfg.servo
        return cls(np.array(s.fv, float), np.array(s.lambda_p, float),
                   np.array(s.adaptation_gain, float), np.array(s.lambda_tn, float),
                   s.force_integral_gain, s.gamma_f, s.sign_boundary_rad_s)


@njit(cache=True, inline="always")
def _normal_tangent(q1: float, q2: float, geom: np.ndarray, l1: float, l2: float) -> tuple:
    if geom[0] < 0.5:
        return geom[1], geom[2], geom[3], geom[4]
    x, y = tip_terms(q1, q2, l1, l2)
    dx, dy = x - geom[5], y - geom[6]
    r = math.hypot(dx, dy)
    return dx / r, dy / r, -dy / r, dx / r


@njit(cache=True)
def normal_tangent(q: np.ndarray, geom: np.ndarray, l1: float, l2: float) -> tuple:
    """(nx, ny, tx, ty) of the surface model at the tip of configuration q."""
    return _normal_tangent(q[0], q[1], geom, l1, l2)


@njit(cache=True, inline="always")
def _vectors(q1: float, q2: float, geom: np.ndarray, l1: float, l2: float) -> tuple:
    """v = J^T n, v' = J^T t, the projection Q = I - v v^T / |v|^2 (symmetric: Q11, Q12,
    Q22) and |v|^2, at q."""
    nx, ny, tx, ty = _normal_tangent(q1, q2, geom, l1, l2)
    j11, j12, j21, j22 = jacobian_terms(q1, q2, l1, l2)
    v1, v2 = j11 * nx + j21 * ny, j12 * nx + j22 * ny
    w1, w2 = j11 * tx + j21 * ty, j12 * tx + j22 * ty
    vv = v1 * v1 + v2 * v2
    return v1, v2, w1, w2, 1.0 - v1 * v1 / vv, -(v1 * v2) / vv, 1.0 - v2 * v2 / vv, vv


@njit(cache=True, inline="always")
def _regressor(q2: float, qd1: float, qd2: float, r1: float, r2: float, a1: float,
               a2: float) -> tuple:
    """Y(q, qd, qr_dot, qr_ddot) with Y beta = M qr_ddot + C qr_dot: (Y11, Y12, Y13, Y22,
    Y23); Y21 = 0."""
    c2, s2 = math.cos(q2), math.sin(q2)
    return (a1, a2, c2 * (2.0 * a1 + a2) - s2 * (qd2 * r1 + (qd1 + qd2) * r2), a1 + a2,
            c2 * a1 + s2 * qd1 * r1)


@njit(cache=True)
def motion_law(q: np.ndarray, qd: np.ndarray, d: tuple, beta_hat: tuple, fv: np.ndarray,
               lam: np.ndarray, adapt: np.ndarray) -> tuple:
    """Slotine-Li: (tau1, tau2, e_v1, e_v2, dbeta_hat/dt (3)). Computed torque is the same
    law with the adaptation rate ignored by the caller."""
    b1, b2, b3 = beta_hat
    e1, e2 = q[0] - d[0], q[1] - d[1]
    r1, r2 = d[2] - lam[0] * e1, d[3] - lam[1] * e2  # qr_dot = qd_d - Lambda e
    a1 = d[4] - lam[0] * (qd[0] - d[2])              # qr_ddot = qdd_d - Lambda e_dot
    a2 = d[5] - lam[1] * (qd[1] - d[3])
    ev1, ev2 = qd[0] - r1, qd[1] - r2
    y11, y12, y13, y22, y23 = _regressor(q[1], qd[0], qd[1], r1, r2, a1, a2)
    return (y11 * b1 + y12 * b2 + y13 * b3 - fv[0] * ev1, y22 * b2 + y23 * b3 - fv[1] * ev2,
            ev1, ev2, -adapt[0] * (y11 * ev1), -adapt[1] * (y12 * ev1 + y22 * ev2),
            -adapt[2] * (y13 * ev1 + y23 * ev2))


@njit(cache=True, inline="always")
def _sgn(x: float, boundary: float) -> float:
    """sgn(x), or sat(x / boundary) with a boundary layer (0: the pure sign)."""
    if boundary <= 0.0:
        return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)
    return min(max(x / boundary, -1.0), 1.0)


@njit(cache=True)
def transition_law(q: np.ndarray, qd: np.ndarray, d: tuple, beta_hat: tuple, fv: np.ndarray,
                   lam: np.ndarray, lambda_tn: np.ndarray, boundary: float, geom: np.ndarray,
                   l1: float, l2: float) -> tuple:
    """Robust discontinuous law from the first impact to stable contact: (tau1, tau2,
    e_v1, e_v2). No force feedback."""
    b1, b2, b3 = beta_hat
    q1, q2, w1, w2 = q[0], q[1], qd[0], qd[1]
    _, _, _, _, Q11, Q12, Q22, _ = _vectors(q1, q2, geom, l1, l2)
    P11, P12, P22 = 1.0 - Q11, -Q12, 1.0 - Q22
    _, _, _, _, p11, p12, p22, _ = _vectors(q1 + _EPS * w1, q2 + _EPS * w2, geom, l1, l2)
    _, _, _, _, m11, m12, m22, _ = _vectors(q1 - _EPS * w1, q2 - _EPS * w2, geom, l1, l2)
    D11, D12, D22 = ((p11 - m11) / (2.0 * _EPS), (p12 - m12) / (2.0 * _EPS),
                     (p22 - m22) / (2.0 * _EPS))  # dQ/dt along qd
    e1, e2 = q1 - d[0], q2 - d[1]
    ed1, ed2 = w1 - d[2], w2 - d[3]
    r1 = Q11 * d[2] + Q12 * d[3] - lam[0] * e1  # qr_dot = Q qd_d - Lambda e
    r2 = Q12 * d[2] + Q22 * d[3] - lam[1] * e2
    a1 = Q11 * d[4] + Q12 * d[5] + D11 * d[2] + D12 * d[3] - lam[0] * ed1
    a2 = Q12 * d[4] + Q22 * d[5] + D12 * d[2] + D22 * d[3] - lam[1] * ed2
    ev1, ev2 = w1 - r1, w2 - r2
    s1 = _sgn(P11 * ev1 + P12 * ev2, boundary)  # sgn(P e_v), elementwise
    s2 = _sgn(P12 * ev1 + P22 * ev2, boundary)
    y11, y12, y13, y22, y23 = _regressor(q2, w1, w2, r1, r2, a1, a2)
    return (y11 * b1 + y12 * b2 + y13 * b3 - fv[0] * ev1 - lambda_tn[0] * (P11 * s1 + P12 * s2),
            y22 * b2 + y23 * b3 - fv[1] * ev2 - lambda_tn[1] * (P12 * s1 + P22 * s2),
            ev1, ev2)


@njit(cache=True)
def hybrid_law(q: np.ndarray, qd: np.ndarray, d: tuple, beta_hat: tuple, fv: np.ndarray,
               lam: np.ndarray, beta_f: float, gamma_f: float, geom: np.ndarray, l1: float,
               l2: float, f_n: float, f_nd: float, e_vfn: float, xi_hat: float,
               sigma: float) -> tuple:
    """Adaptive hybrid position/force law in constrained motion: (tau1, tau2, e_v1, e_v2,
    e_fn, dxi/dt). e_vfn is the force error integral up to this tick."""
    q1, q2, w1, w2 = q[0], q[1], qd[0], qd[1]
    v1, v2, vt1, vt2, Q11, Q12, Q22, vv = _vectors(q1, q2, geom, l1, l2)
    vb1, vb2 = v1 / vv, v2 / vv  # vbar = v / |v|^2
    pv1, pv2, _, _, p11, p12, p22, pvv = _vectors(q1 + _EPS * w1, q2 + _EPS * w2, geom, l1, l2)
    mv1, mv2, _, _, m11, m12, m22, mvv = _vectors(q1 - _EPS * w1, q2 - _EPS * w2, geom, l1, l2)
    D11, D12, D22 = ((p11 - m11) / (2.0 * _EPS), (p12 - m12) / (2.0 * _EPS),
                     (p22 - m22) / (2.0 * _EPS))  # dQ/dt along qd
    vbd1 = (pv1 / pvv - mv1 / mvv) / (2.0 * _EPS)  # d(vbar)/dt along qd
    vbd2 = (pv2 / pvv - mv2 / mvv) / (2.0 * _EPS)
    e1, e2 = q1 - d[0], q2 - d[1]
    ed1, ed2 = w1 - d[2], w2 - d[3]
    e_fn = f_n - f_nd
    u1, u2 = d[2] - lam[0] * e1, d[3] - lam[1] * e2  # qd_d - Lambda e
    g1, g2 = d[4] - lam[0] * ed1, d[5] - lam[1] * ed2  # qdd_d - Lambda e_dot
    r1 = Q11 * u1 + Q12 * u2 + beta_f * vb1 * e_vfn
    r2 = Q12 * u1 + Q22 * u2 + beta_f * vb2 * e_vfn
    a1 = (D11 * u1 + D12 * u2 + Q11 * g1 + Q12 * g2
          + beta_f * (vbd1 * e_vfn + vb1 * e_fn))
    a2 = (D12 * u1 + D22 * u2 + Q12 * g1 + Q22 * g2
          + beta_f * (vbd2 * e_vfn + vb2 * e_fn))
    ev1, ev2 = w1 - r1, w2 - r2
    M11, M12, M22 = mass_terms(q2, beta_hat[0], beta_hat[1], beta_hat[2])
    C11, C12, C21, C22 = coriolis_terms(q2, w1, w2, beta_hat[2])
    ft_hat = sigma * xi_hat * f_n
    tau1 = (M11 * a1 + M12 * a2 + C11 * r1 + C12 * r2 - fv[0] * ev1
            - v1 * f_nd - vt1 * ft_hat)
    tau2 = (M12 * a1 + M22 * a2 + C21 * r1 + C22 * r2 - fv[1] * ev2
            - v2 * f_nd - vt2 * ft_hat)
    dxi = gamma_f * sigma * f_n * (ev1 * vt1 + ev2 * vt2)
    return tau1, tau2, ev1, ev2, e_fn, dxi
