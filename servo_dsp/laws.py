"""The servo DSP's control laws (SPEC.md section 2), as pure functions of the tick's inputs
and the law's state. The caller (ServoCore) owns the state and integrates the adaptation
laws with the tick period, like the real DSP's fixed-step program.

Sign conventions are ours (docs/control.md): the contact reaction on the tool is
F = f_n n + f_t t with n the outward normal, so it acts on the joints as v f_n + v' f_t
(v = J^T n, v' = J^T t), and the tangential force model is f_t = sigma xi f_n with sigma
= +1 when the force pushes along travel (finishing mode 1) and -1 against it (friction,
finishing mode 2). With these, the hybrid law below gives the closed loop
M de_v + C e_v + F_v e_v = v e_fn + sigma v' xi_tilde f_n, and
V = 1/2 e_v^T M e_v + 1/2 beta_f e_vfn^2 + 1/2 xi_tilde^2 / gamma_f does not grow.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shared.arm import coriolis_matrix, jacobian, mass_matrix, regressor
from shared.surface import projections

# Step for the directional derivatives dQ/dt, d(vbar)/dt along qd.
_EPS = 1e-6


@dataclass(frozen=True)
class Gains:
    """The thesis's gains (F_v, Lambda_p, G, lambda_tn) and the hybrid law's beta_f, gamma_f."""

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
        return cls(np.diag(s["fv"]), np.diag(s["lambda_p"]), np.diag(s["adaptation_gain"]),
                   np.array(s["lambda_tn"]), s["force_integral_gain"], s["gamma_f"],
                   s["sign_boundary_rad_s"])


@dataclass(frozen=True)
class Desired:
    """One row of the (possibly modified) desired trajectory, joint space."""

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray


def motion_law(q: np.ndarray, qd: np.ndarray, d: Desired, beta_hat: np.ndarray, g: Gains
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Slotine-Li: (tau, e_v, dbeta_hat/dt). Computed torque is the same law with the
    adaptation rate ignored by the caller."""
    e, ed = q - d.q, qd - d.qd
    qrd = d.qd - g.lam @ e
    qrdd = d.qdd - g.lam @ ed
    ev = qd - qrd
    Y = regressor(q, qd, qrd, qrdd)
    tau = Y @ beta_hat - g.fv @ ev
    return tau, ev, -g.adapt @ Y.T @ ev


def _directional(f, q: np.ndarray, qd: np.ndarray) -> np.ndarray:  # noqa: ANN001
    """d f(q)/dt along qd by a central difference."""
    return (f(q + _EPS * qd) - f(q - _EPS * qd)) / (2 * _EPS)


def transition_law(q: np.ndarray, qd: np.ndarray, d: Desired, beta_hat: np.ndarray, g: Gains,
                   normal, l1: float, l2: float) -> tuple[np.ndarray, np.ndarray]:  # noqa: ANN001
    """Robust discontinuous law from the first impact to stable contact: (tau, e_v).
    No force feedback; normal(q) gives the surface's outward normal at the tip."""
    def Qof(x: np.ndarray) -> np.ndarray:
        return projections(x, normal(x), l1, l2)[1]

    P, Q = projections(q, normal(q), l1, l2)
    Qdot = _directional(Qof, q, qd)
    e, ed = q - d.q, qd - d.qd
    qrd = Q @ d.qd - g.lam @ e
    qrdd = Q @ d.qdd + Qdot @ d.qd - g.lam @ ed
    ev = qd - qrd
    evn = P @ ev
    tau = regressor(q, qd, qrd, qrdd) @ beta_hat - g.fv @ ev - g.lambda_tn * (P @ _sgn(evn, g.sign_boundary))
    return tau, ev


def _sgn(x: np.ndarray, boundary: float) -> np.ndarray:
    """sgn(x), or sat(x / boundary) with a boundary layer (0: the pure sign)."""
    if boundary <= 0.0:
        return np.sign(x)
    return np.clip(x / boundary, -1.0, 1.0)


@dataclass
class HybridOut:
    tau: np.ndarray
    ev: np.ndarray
    f_n: float
    e_fn: float
    dxi: float


def hybrid_law(q: np.ndarray, qd: np.ndarray, d: Desired, beta_hat: np.ndarray, g: Gains,
               normal, tangent, l1: float, l2: float,  # noqa: ANN001
               f_n: float, f_nd: float, e_vfn: float, xi_hat: float, sigma: float) -> HybridOut:
    """Adaptive hybrid position/force law in constrained motion. e_vfn is the force error
    integral up to this tick; returns the torque and the rates the caller integrates."""
    def Qof(x: np.ndarray) -> np.ndarray:
        return projections(x, normal(x), l1, l2)[1]

    def vbar_of(x: np.ndarray) -> np.ndarray:
        v = jacobian(x, l1, l2).T @ normal(x)
        return v / float(v @ v)

    J = jacobian(q, l1, l2)
    v, vt = J.T @ normal(q), J.T @ tangent(q)
    vbar = v / float(v @ v)
    Q = Qof(q)
    Qdot = _directional(Qof, q, qd)
    vbar_dot = _directional(vbar_of, q, qd)
    e, ed = q - d.q, qd - d.qd
    e_fn = f_n - f_nd
    w = d.qd - g.lam @ e
    qrd = Q @ w + g.beta_f * vbar * e_vfn
    qrdd = Qdot @ w + Q @ (d.qdd - g.lam @ ed) + g.beta_f * (vbar_dot * e_vfn + vbar * e_fn)
    ev = qd - qrd
    M = mass_matrix(q, beta_hat)
    C = coriolis_matrix(q, qd, beta_hat)
    tau = M @ qrdd + C @ qrd - g.fv @ ev - v * f_nd - vt * (sigma * xi_hat * f_n)
    dxi = g.gamma_f * sigma * f_n * float(ev @ vt)
    return HybridOut(tau, ev, f_n, e_fn, dxi)
