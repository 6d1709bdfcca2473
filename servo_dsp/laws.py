"""The servo DSP's control laws (SPEC.md section 2), as compiled pure functions of the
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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from shared.arm import coriolis_terms, jacobian_terms, mass_terms, tip_terms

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
    def from_config(cls, cfg: dict) -> Gains:
        s = cfg["servo"]
        return cls(np.array(s["fv"], float), np.array(s["lambda_p"], float),
                   np.array(s["adaptation_gain"], float), np.array(s["lambda_tn"], float),
                   s["force_integral_gain"], s["gamma_f"], s["sign_boundary_rad_s"])


@njit(cache=True)
def normal_tangent(q: np.ndarray, geom: np.ndarray, l1: float, l2: float) -> tuple:
    """(nx, ny, tx, ty) of the surface model at the tip of configuration q."""
    if geom[0] < 0.5:
        return geom[1], geom[2], geom[3], geom[4]
    x, y = tip_terms(q[0], q[1], l1, l2)
    dx, dy = x - geom[5], y - geom[6]
    r = math.hypot(dx, dy)
    return dx / r, dy / r, -dy / r, dx / r


@njit(cache=True)
def _vectors(q: np.ndarray, geom: np.ndarray, l1: float, l2: float) -> tuple:
    """v = J^T n, v' = J^T t, and Q = I - v v^T / |v|^2."""
    nx, ny, tx, ty = normal_tangent(q, geom, l1, l2)
    j11, j12, j21, j22 = jacobian_terms(q[0], q[1], l1, l2)
    v = np.array([j11 * nx + j21 * ny, j12 * nx + j22 * ny])
    vt = np.array([j11 * tx + j21 * ty, j12 * tx + j22 * ty])
    vv = v[0] * v[0] + v[1] * v[1]
    Q = np.eye(2) - np.outer(v, v) / vv
    return v, vt, Q, vv


@njit(cache=True)
def _regressor(q: np.ndarray, qd: np.ndarray, qrd: np.ndarray, qrdd: np.ndarray) -> np.ndarray:
    c2, s2 = math.cos(q[1]), math.sin(q[1])
    Y = np.zeros((2, 3))
    Y[0, 0] = qrdd[0]
    Y[0, 1] = qrdd[1]
    Y[0, 2] = c2 * (2.0 * qrdd[0] + qrdd[1]) - s2 * (qd[1] * qrd[0] + (qd[0] + qd[1]) * qrd[1])
    Y[1, 1] = qrdd[0] + qrdd[1]
    Y[1, 2] = c2 * qrdd[0] + s2 * qd[0] * qrd[0]
    return Y


@njit(cache=True)
def motion_law(q: np.ndarray, qd: np.ndarray, q_d: np.ndarray, qd_d: np.ndarray,
               qdd_d: np.ndarray, beta_hat: np.ndarray, fv: np.ndarray, lam: np.ndarray,
               adapt: np.ndarray) -> tuple:
    """Slotine-Li: (tau, e_v, dbeta_hat/dt). Computed torque is the same law with the
    adaptation rate ignored by the caller."""
    e, ed = q - q_d, qd - qd_d
    qrd = qd_d - lam * e
    qrdd = qdd_d - lam * ed
    ev = qd - qrd
    Y = _regressor(q, qd, qrd, qrdd)
    tau = Y @ beta_hat - fv * ev
    return tau, ev, -adapt * (Y.T @ ev)


@njit(cache=True)
def _sgn(x: np.ndarray, boundary: float) -> np.ndarray:
    """sgn(x), or sat(x / boundary) with a boundary layer (0: the pure sign)."""
    if boundary <= 0.0:
        return np.sign(x)
    return np.minimum(np.maximum(x / boundary, -1.0), 1.0)


@njit(cache=True)
def transition_law(q: np.ndarray, qd: np.ndarray, q_d: np.ndarray, qd_d: np.ndarray,
                   qdd_d: np.ndarray, beta_hat: np.ndarray, fv: np.ndarray, lam: np.ndarray,
                   lambda_tn: np.ndarray, boundary: float, geom: np.ndarray,
                   l1: float, l2: float) -> tuple:
    """Robust discontinuous law from the first impact to stable contact: (tau, e_v).
    No force feedback."""
    _, _, Q, _ = _vectors(q, geom, l1, l2)
    P = np.eye(2) - Q
    _, _, Qp, _ = _vectors(q + _EPS * qd, geom, l1, l2)
    _, _, Qm, _ = _vectors(q - _EPS * qd, geom, l1, l2)
    Qdot = (Qp - Qm) / (2.0 * _EPS)
    e, ed = q - q_d, qd - qd_d
    qrd = Q @ qd_d - lam * e
    qrdd = Q @ qdd_d + Qdot @ qd_d - lam * ed
    ev = qd - qrd
    evn = P @ ev
    tau = _regressor(q, qd, qrd, qrdd) @ beta_hat - fv * ev - lambda_tn * (P @ _sgn(evn, boundary))
    return tau, ev


@njit(cache=True)
def hybrid_law(q: np.ndarray, qd: np.ndarray, q_d: np.ndarray, qd_d: np.ndarray,
               qdd_d: np.ndarray, beta_hat: np.ndarray, fv: np.ndarray, lam: np.ndarray,
               beta_f: float, gamma_f: float, geom: np.ndarray, l1: float, l2: float,
               f_n: float, f_nd: float, e_vfn: float, xi_hat: float, sigma: float) -> tuple:
    """Adaptive hybrid position/force law in constrained motion: (tau, e_v, e_fn, dxi/dt).
    e_vfn is the force error integral up to this tick."""
    v, vt, Q, vv = _vectors(q, geom, l1, l2)
    vbar = v / vv
    vp, _, Qp, vvp = _vectors(q + _EPS * qd, geom, l1, l2)
    vm, _, Qm, vvm = _vectors(q - _EPS * qd, geom, l1, l2)
    Qdot = (Qp - Qm) / (2.0 * _EPS)
    vbar_dot = (vp / vvp - vm / vvm) / (2.0 * _EPS)
    e, ed = q - q_d, qd - qd_d
    e_fn = f_n - f_nd
    w = qd_d - lam * e
    qrd = Q @ w + beta_f * vbar * e_vfn
    qrdd = Qdot @ w + Q @ (qdd_d - lam * ed) + beta_f * (vbar_dot * e_vfn + vbar * e_fn)
    ev = qd - qrd
    m11, m12, m22 = mass_terms(q[1], beta_hat[0], beta_hat[1], beta_hat[2])
    c11, c12, c21, c22 = coriolis_terms(q[1], qd[0], qd[1], beta_hat[2])
    tau = np.empty(2)
    ft_hat = sigma * xi_hat * f_n
    tau[0] = (m11 * qrdd[0] + m12 * qrdd[1] + c11 * qrd[0] + c12 * qrd[1] - fv[0] * ev[0]
              - v[0] * f_nd - vt[0] * ft_hat)
    tau[1] = (m12 * qrdd[0] + m22 * qrdd[1] + c21 * qrd[0] + c22 * qrd[1] - fv[1] * ev[1]
              - v[1] * f_nd - vt[1] * ft_hat)
    dxi = gamma_f * sigma * f_n * (ev[0] * vt[0] + ev[1] * vt[1])
    return tau, ev, e_fn, dxi
