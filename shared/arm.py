"""Rigid-body model of the planar two-link direct-drive arm (docs/model.md, "The arm"), shared
by the plant (its dynamics), the host (trajectory checks) and the servo (its laws).

The scalar kernels return tuples so the integrator can call them in its inner loop without
allocating; the array helpers wrap them for the controllers and the tests. One formula,
one place: everything else (plant, servo, tests) calls these.

Elbow convention: "elbow up" means q2 < 0 (the elbow lies on the +y side of the line from
the base to a tip on the +x axis), "elbow down" means q2 > 0.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from shared.config import RigConfig


class ArmParams(NamedTuple):
    """Everything the arm's dynamics need, flat, so numba can take it as one argument."""

    p1: float
    p2: float
    p3: float
    l1: float
    l2: float
    viscous1: float
    viscous2: float
    coulomb1: float
    coulomb2: float
    smoothing: float
    tau_max1: float
    tau_max2: float


def arm_params(cfg: RigConfig) -> ArmParams:
    """Build the arm's parameters from a validated config."""
    a, f, m = cfg.plant.arm, cfg.plant.friction, cfg.plant.motor
    return ArmParams(
        a.p1, a.p2, a.p3, a.l1, a.l2,
        f.viscous[0], f.viscous[1], f.coulomb[0], f.coulomb[1],
        f.smoothing_rad_s, m.torque_limit[0], m.torque_limit[1],
    )


@njit(cache=True)
def mass_terms(q2: float, p1: float, p2: float, p3: float) -> tuple:
    """(M11, M12, M22) of the inertia matrix; M21 = M12."""
    c2 = math.cos(q2)
    return p1 + 2.0 * p3 * c2, p2 + p3 * c2, p2


@njit(cache=True)
def coriolis_terms(q2: float, qd1: float, qd2: float, p3: float) -> tuple:
    """(C11, C12, C21, C22) in the Slotine-Li factorisation (dM/dt - 2C skew)."""
    h = p3 * math.sin(q2)
    return -qd2 * h, -(qd1 + qd2) * h, qd1 * h, 0.0


@njit(cache=True)
def jacobian_terms(q1: float, q2: float, l1: float, l2: float) -> tuple:
    """(J11, J12, J21, J22) of the tip's linear velocity Jacobian."""
    s1, c1 = math.sin(q1), math.cos(q1)
    s12, c12 = math.sin(q1 + q2), math.cos(q1 + q2)
    return -l1 * s1 - l2 * s12, -l2 * s12, l1 * c1 + l2 * c12, l2 * c12


@njit(cache=True)
def tip_terms(q1: float, q2: float, l1: float, l2: float) -> tuple:
    """Tip position (x, y)."""
    return (l1 * math.cos(q1) + l2 * math.cos(q1 + q2),
            l1 * math.sin(q1) + l2 * math.sin(q1 + q2))


def tip_positions(q1: np.ndarray, q2: np.ndarray, l1: float, l2: float) -> np.ndarray:
    """tip_terms over arrays: tip (x, y) per row, m."""
    return np.column_stack((l1 * np.cos(q1) + l2 * np.cos(q1 + q2),
                            l1 * np.sin(q1) + l2 * np.sin(q1 + q2)))


@njit(cache=True)
def friction_terms(qd1: float, qd2: float, arm: ArmParams) -> tuple:
    """Joint friction torques (viscous + smoothed Coulomb), opposing motion."""
    f1 = -arm.viscous1 * qd1 - arm.coulomb1 * math.tanh(qd1 / arm.smoothing)
    f2 = -arm.viscous2 * qd2 - arm.coulomb2 * math.tanh(qd2 / arm.smoothing)
    return f1, f2


@njit(cache=True)
def saturate(tau1: float, tau2: float, arm: ArmParams) -> tuple:
    """What the motor amplifiers deliver: the command clipped to the peak torques."""
    return (min(max(tau1, -arm.tau_max1), arm.tau_max1),
            min(max(tau2, -arm.tau_max2), arm.tau_max2))


# ---- array helpers for controllers and tests -------------------------------------------


def mass_matrix(q: np.ndarray, beta: np.ndarray) -> np.ndarray:
    """M(q) for parameters beta = (p1, p2, p3)."""
    m11, m12, m22 = mass_terms(float(q[1]), float(beta[0]), float(beta[1]), float(beta[2]))
    return np.array([[m11, m12], [m12, m22]])


def coriolis_matrix(q: np.ndarray, qd: np.ndarray, beta: np.ndarray) -> np.ndarray:
    """C(q, qd) such that dM/dt - 2C is skew-symmetric."""
    c11, c12, c21, c22 = coriolis_terms(float(q[1]), float(qd[0]), float(qd[1]), float(beta[2]))
    return np.array([[c11, c12], [c21, c22]])


def regressor(q: np.ndarray, qd: np.ndarray, qrd: np.ndarray, qrdd: np.ndarray) -> np.ndarray:
    """Y(q, qd, qrd, qrdd) with M qrdd + C qrd = Y beta (Slotine-Li form)."""
    c2, s2 = math.cos(q[1]), math.sin(q[1])
    return np.array([
        [qrdd[0], qrdd[1],
         c2 * (2.0 * qrdd[0] + qrdd[1]) - s2 * (qd[1] * qrd[0] + (qd[0] + qd[1]) * qrd[1])],
        [0.0, qrdd[0] + qrdd[1], c2 * qrdd[0] + s2 * qd[0] * qrd[0]],
    ])


def jacobian(q: np.ndarray, l1: float, l2: float) -> np.ndarray:
    """Tip linear-velocity Jacobian J(q)."""
    j11, j12, j21, j22 = jacobian_terms(float(q[0]), float(q[1]), l1, l2)
    return np.array([[j11, j12], [j21, j22]])


def forward_kinematics(q: np.ndarray, l1: float, l2: float) -> np.ndarray:
    """Tip position (x, y)."""
    x, y = tip_terms(float(q[0]), float(q[1]), l1, l2)
    return np.array([x, y])


def inverse_kinematics(p: np.ndarray, l1: float, l2: float, elbow: str) -> np.ndarray:
    """Joint angles that put the tip at p, for elbow "up" (q2 < 0) or "down" (q2 > 0)."""
    x, y = float(p[0]), float(p[1])
    c2 = (x * x + y * y - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    if not -1.0 <= c2 <= 1.0:
        raise ValueError(f"point ({x:.4f}, {y:.4f}) m is outside the arm's reach")
    s2 = math.sqrt(1.0 - c2 * c2)
    if elbow == "up":
        s2 = -s2
    elif elbow != "down":
        raise ValueError(f"elbow must be 'up' or 'down', not {elbow!r}")
    q2 = math.atan2(s2, c2)
    q1 = math.atan2(y, x) - math.atan2(l2 * s2, l1 + l2 * c2)
    return np.array([q1, q2])


def jacobian_dot_qd(q: np.ndarray, qd: np.ndarray, l1: float, l2: float) -> np.ndarray:
    """dJ/dt qd, the velocity-product part of the tip's acceleration (a = J qdd + Jdot qd)."""
    s1, c1 = math.sin(q[0]), math.cos(q[0])
    s12, c12 = math.sin(q[0] + q[1]), math.cos(q[0] + q[1])
    w1, w12 = qd[0] ** 2, (qd[0] + qd[1]) ** 2
    return np.array([-l1 * c1 * w1 - l2 * c12 * w12, -l1 * s1 * w1 - l2 * s12 * w12])


def kinetic_energy(q: np.ndarray, qd: np.ndarray, beta: np.ndarray) -> float:
    """1/2 qd^T M(q) qd."""
    return 0.5 * float(qd @ mass_matrix(q, beta) @ qd)


def tip_mobility(q: np.ndarray, beta: np.ndarray, l1: float, l2: float) -> np.ndarray:
    """H = J M^-1 J^T, the tip's inverse inertia: how an impulse at the tip moves it."""
    J = jacobian(q, l1, l2)
    return J @ np.linalg.solve(mass_matrix(q, beta), J.T)
