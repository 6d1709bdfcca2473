"""The servo DSP's program, once per tick T_s: read the force field and the resolvers at
the start of the tick, decide the law, compute the torque; the torque leaves dt later
(the caller applies it). Safety: joint limit switches, the emergency stop and non-finite
values trip a safe stop (zero torque from then on)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from servo_dsp.geometry import ServoSurface
from servo_dsp.laws import Gains, hybrid_law, motion_law, transition_law
from servo_dsp.modification import Modifier
from servo_dsp.supervisor import Supervisor
from shared.records import MOTION, STOPPED, TRANSITION, to_ns

FAULT_NONE, FAULT_JOINT_LIMIT, FAULT_ESTOP, FAULT_NONFINITE = 0, 1, 2, 3
FAULT_FORCE_LIMIT, FAULT_RIG, FAULT_LAW = 4, 5, 6
FAULT_NAMES = ("none", "joint limit", "emergency stop", "non-finite value",
               "force over the sensor's safety limit", "rig fault", "control law error")
_ZERO2 = np.zeros(2)


@dataclass
class TickInput:
    """What the servo reads at the start of tick k."""

    k: int
    q: np.ndarray          # resolver angles (quantised)
    qd: np.ndarray         # resolver-to-digital velocity
    force: np.ndarray      # force field, tool frame (Fx, Fy, Fz)
    force_sample_ns: int   # sample time of the newest sample behind the field (-1: none yet)
    force_window: int
    estop: bool = False


class ServoCore:
    """Laws + supervisor + trajectory modification + adaptation state."""

    def __init__(self, cfg: dict, table: dict) -> None:
        s = cfg["servo"]
        a = cfg["plant"]["arm"]
        self.l1, self.l2 = a["l1"], a["l2"]
        self.period = s["period_s"]
        self.dt_ns = to_ns(s["compute_time_s"])
        self.period_ns = to_ns(self.period)
        self.gains = Gains.from_config(cfg)
        self.adaptive = s["motion_law"] == "adaptive"
        self.adapt_xi = s["adapt_xi"]
        self.table = table
        self.surface = ServoSurface(cfg)
        self.modifier = Modifier(table, self.surface, cfg["task"]["elbow"],
                                 s["transition_depth_m"])
        self.supervisor = Supervisor(cfg)
        self.beta_hat = np.array(s["beta0"], dtype=float)
        self.xi_hat = s["xi0"]
        self.e_vfn = 0.0
        self.sigma_mode = 1.0 if s["tangential_model"] == "along" else -1.0
        self.limits = np.array(s["joint_limits_rad"])
        self._lim = tuple(float(x) for x in self.limits.ravel())
        self._rows = table["phase"].size
        # per-row lookups as Python lists: indexing a numpy array per tick boxes a scalar
        self._phase, self._cycle = table["phase"].tolist(), table["cycle"].tolist()
        self._force = table["contact_force"].tolist()
        self._travel = [1.0 if x >= 0.0 else -1.0 for x in table["surf"][:, 1].tolist()]
        self.fault = FAULT_NONE
        self.fault_detail = ""  # what tripped the safe stop, in words, with the rig time
        self.impacts = 0

    def tick(self, inp: TickInput) -> tuple[np.ndarray, dict]:
        """(torque, telemetry) for tick inp.k; the torque takes effect at t_k + dt."""
        k = min(inp.k, self._rows - 1)
        phase = self._phase[k]
        cycle = self._cycle[k]
        q, qd = inp.q, inp.qd
        nx, ny, tx, ty = self.surface.normal_tangent(q)
        th = q[0] + q[1]
        c, s = math.cos(th), math.sin(th)
        fx = c * inp.force[0] - s * inp.force[1]
        fy = s * inp.force[0] + c * inp.force[1]
        f_n, f_t = nx * fx + ny * fy, tx * fx + ty * fy
        if cycle != self.supervisor.cycle:
            self.modifier.reset()
            self.e_vfn = 0.0
        self._check_safety(q, qd, inp)
        law = STOPPED
        tau = _ZERO2
        ev = _ZERO2
        if self.fault == FAULT_NONE:
            dec = self.supervisor.step(phase, cycle, f_n)
            law = dec.law
            if dec.impact:
                self.impacts += 1
                self.modifier.activate(q)
            if dec.settled:
                self.modifier.settle(q)
            d = self.modifier.desired(k)
            g = self.gains
            if law == MOTION:
                tau, ev, dbeta = motion_law(q, qd, d.q, d.qd, d.qdd, self.beta_hat, g.fv,
                                            g.lam, g.adapt)
                if self.adaptive:
                    self.beta_hat = self.beta_hat + self.period * dbeta
                self.e_vfn = 0.0
            elif law == TRANSITION:
                tau, ev = transition_law(q, qd, d.q, d.qd, d.qdd, self.beta_hat, g.fv, g.lam,
                                         g.lambda_tn, g.sign_boundary, self.surface.geom,
                                         self.l1, self.l2)
            else:
                f_nd = self._force[k]
                sigma = self.sigma_mode * self._travel[k]
                tau, ev, e_fn, dxi = hybrid_law(q, qd, d.q, d.qd, d.qdd, self.beta_hat, g.fv,
                                                g.lam, g.beta_f, g.gamma_f, self.surface.geom,
                                                self.l1, self.l2, f_n, f_nd, self.e_vfn,
                                                self.xi_hat, sigma)
                self.e_vfn += self.period * e_fn
                if self.adapt_xi:
                    self.xi_hat += self.period * dxi
            if not (math.isfinite(tau[0]) and math.isfinite(tau[1])):
                self.fault = FAULT_NONFINITE
                law, tau = STOPPED, _ZERO2
        else:
            d = self.modifier.desired(k)
        return tau, {
            "k": inp.k, "out_ns": inp.k * self.period_ns + self.dt_ns, "law": law,
            "phase": phase, "cycle": cycle, "q": q, "qd": qd, "q_d": d.q, "qd_d": d.qd,
            "ev": ev, "tau": tau, "f_n": f_n, "f_t": f_t, "sample_ns": inp.force_sample_ns,
            "window": inp.force_window, "beta_hat": self.beta_hat,
            "xi_hat": self.xi_hat, "e_vfn": self.e_vfn, "fault": self.fault,
        }

    def prime(self) -> None:
        """Call every compiled kernel once on the first table row (numba loads, or on a
        fresh checkout compiles, a kernel on its first call; the run should not pay that
        mid-task). No state changes."""
        t, g = self.table, self.gains
        q, qd, qdd = t["q"][0], t["qd"][0], t["qdd"][0]
        motion_law(q, qd, q, qd, qdd, self.beta_hat, g.fv, g.lam, g.adapt)
        transition_law(q, qd, q, qd, qdd, self.beta_hat, g.fv, g.lam, g.lambda_tn,
                       g.sign_boundary, self.surface.geom, self.l1, self.l2)
        hybrid_law(q, qd, q, qd, qdd, self.beta_hat, g.fv, g.lam, g.beta_f, g.gamma_f,
                   self.surface.geom, self.l1, self.l2, 0.0, 0.0, 0.0, self.xi_hat, -1.0)
        self.modifier.prime()

    def _check_safety(self, q: np.ndarray, qd: np.ndarray, inp: TickInput) -> None:
        if self.fault != FAULT_NONE:
            return
        f = inp.force
        isfinite = math.isfinite
        if inp.estop:
            self.fault = FAULT_ESTOP
        elif not (isfinite(q[0]) and isfinite(q[1]) and isfinite(qd[0]) and isfinite(qd[1])
                  and isfinite(f[0]) and isfinite(f[1]) and isfinite(f[2])):
            self.fault = FAULT_NONFINITE
        elif not (self._lim[0] <= q[0] <= self._lim[1] and self._lim[2] <= q[1] <= self._lim[3]):
            self.fault = FAULT_JOINT_LIMIT
