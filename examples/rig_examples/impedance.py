"""A Cartesian impedance controller with a desired normal force (after Hogan's impedance
control), as a servo plug-in law: the tip behaves as a spring-damper about the planned
path, and once it touches the surface it presses with the plan's desired normal force
instead of following the plan into (or off) the surface.

    tau = M(q) qdd_d + C(q, qd) qd_d + J(q)^T F

with M, C the arm model from servo.beta0 (the plan's feedforward) and F the Cartesian force
the tip should exert:
- free motion (law MOTION): F = K (x_d - x) + D (v_d - v), isotropic;
- in contact (law CONSTRAINED, from the first tick the force read exceeds contact_N while
  the plan approaches or follows the surface, until the plan leaves it): along the
  tangent the same spring-damper; along the outward normal n
      F_n = -f_c - k_i * integral of (f_nd - f_n) dt - D v_n,
  where f_c ramps from the force read at the touch to f_nd over force_ramp_s (no step at
  the touch), and the integral takes out what the feedforward misses (joint friction).
  In steady contact the tip pushes on the surface with f_nd, wherever the surface is.

The contact reaction on the tool is f_n n (n outward), so F_n < 0 presses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from servo_dsp.law_api import LawInput, LawOutput, LawSetup, ServoLaw
from shared.records import APPROACH, CONSTRAINED, CONTACT, MOTION


def _tip(q1: float, q2: float, l1: float, l2: float) -> tuple[float, float]:
    return (l1 * math.cos(q1) + l2 * math.cos(q1 + q2),
            l1 * math.sin(q1) + l2 * math.sin(q1 + q2))


def _jacobian(q1: float, q2: float, l1: float, l2: float) -> tuple[float, float, float, float]:
    s1, c1 = math.sin(q1), math.cos(q1)
    s12, c12 = math.sin(q1 + q2), math.cos(q1 + q2)
    return -l1 * s1 - l2 * s12, -l2 * s12, l1 * c1 + l2 * c12, l2 * c12


class CartesianImpedance(ServoLaw):
    """Cartesian spring-damper about the plan; the plan's normal force in contact."""

    @dataclass(frozen=True)
    class Params:
        """servo.law_params (SI units)."""

        stiffness_N_m: float = 1500.0     # K, Cartesian, free motion and along the tangent
        damping_N_s_m: float = 150.0      # D (about critical for the tip's 3-5 kg)
        contact_N: float = 5.0            # force read that starts the contact regime
        force_ramp_s: float = 0.1         # f_c from the touch's force to f_nd in this long
        force_integral_gain: float = 5.0  # k_i, 1/s: the force error's time constant

        def __post_init__(self) -> None:
            if min(self.stiffness_N_m, self.damping_N_s_m, self.contact_N,
                   self.force_integral_gain) < 0 or self.force_ramp_s <= 0:
                raise ValueError("gains must be >= 0 and force_ramp_s > 0")

    # logged per tick on /servo/law
    telemetry = ("f_cmd_n", "force_integral", "e_t")

    def __init__(self, setup: LawSetup) -> None:
        super().__init__(setup)
        cfg = setup.cfg
        self.p: CartesianImpedance.Params = setup.params
        self.l1, self.l2 = cfg.plant.arm.l1, cfg.plant.arm.l2
        self.beta = [float(b) for b in cfg.servo.beta0]  # the servo's arm model
        self.T = setup.period_s
        self.new_cycle(0)

    def new_cycle(self, cycle: int) -> None:
        """Each cycle starts in free space."""
        self.in_contact = False
        self.integral = 0.0  # of f_nd - f_n, N s
        self.ramp = 0.0      # 0 -> 1 over force_ramp_s after the touch
        self.f_touch = 0.0

    def step(self, inp: LawInput) -> LawOutput:
        p, l1, l2 = self.p, self.l1, self.l2
        q1, q2 = float(inp.q[0]), float(inp.q[1])
        qd1, qd2 = float(inp.qd[0]), float(inp.qd[1])
        j11, j12, j21, j22 = _jacobian(q1, q2, l1, l2)
        x, y = _tip(q1, q2, l1, l2)
        vx, vy = j11 * qd1 + j12 * qd2, j21 * qd1 + j22 * qd2
        a1, a2 = float(inp.q_d[0]), float(inp.q_d[1])
        b1, b2 = float(inp.qd_d[0]), float(inp.qd_d[1])
        d11, d12, d21, d22 = _jacobian(a1, a2, l1, l2)
        xd, yd = _tip(a1, a2, l1, l2)
        vxd, vyd = d11 * b1 + d12 * b2, d21 * b1 + d22 * b2
        nx, ny = inp.normal
        tx, ty = inp.tangent
        ex, ey, evx, evy = xd - x, yd - y, vxd - vx, vyd - vy

        if inp.phase in (APPROACH, CONTACT):
            if not self.in_contact and inp.f_n > p.contact_N:
                self.in_contact, self.f_touch, self.ramp = True, inp.f_n, 0.0
        else:
            self.in_contact = False
        K, D = p.stiffness_N_m, p.damping_N_s_m
        e_t = ex * tx + ey * ty
        if self.in_contact:
            self.ramp = min(1.0, self.ramp + self.T / p.force_ramp_s)
            f_c = self.f_touch + (inp.f_nd - self.f_touch) * self.ramp
            self.integral += self.T * (f_c - inp.f_n)
            f_t = K * e_t + D * (evx * tx + evy * ty)
            f_n = -f_c - p.force_integral_gain * self.integral - D * (vx * nx + vy * ny)
            fx, fy = f_t * tx + f_n * nx, f_t * ty + f_n * ny
            law = CONSTRAINED
        else:
            self.integral = 0.0
            fx, fy = K * ex + D * evx, K * ey + D * evy
            f_n = fx * nx + fy * ny
            law = MOTION

        # the plan's feedforward with the servo's arm model: M qdd_d + C qd_d
        p1, p2, p3 = self.beta
        c2, s2 = math.cos(q2), math.sin(q2)
        m11, m12, m22 = p1 + 2.0 * p3 * c2, p2 + p3 * c2, p2
        h = p3 * s2
        g1, g2 = float(inp.qdd_d[0]), float(inp.qdd_d[1])
        tau = np.array([
            m11 * g1 + m12 * g2 - qd2 * h * b1 - (qd1 + qd2) * h * b2 + j11 * fx + j21 * fy,
            m12 * g1 + m22 * g2 + qd1 * h * b1 + j12 * fx + j22 * fy,
        ])
        return LawOutput(tau, law, telemetry=(f_n, self.integral, e_t))
