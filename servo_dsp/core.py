"""The servo DSP's program, once per tick T_s: read the force field and the resolvers at
the start of the tick, decide the law, compute the torque; the torque leaves dt later
(the caller applies it). Safety: joint limit switches, the emergency stop and non-finite
values, a force over the sensor's safety limit and a sustained torque saturation trip a
safe stop (zero torque from then on, the reason in fault_detail)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from servo_dsp.geometry import ServoSurface
from servo_dsp.laws import Gains, hybrid_law, motion_law, transition_law
from servo_dsp.modification import Modifier
from servo_dsp.supervisor import Supervisor
from shared.records import FLAG_OVER_LIMIT, MOTION, STOPPED, TRANSITION, to_ns

FAULT_NONE, FAULT_JOINT_LIMIT, FAULT_ESTOP, FAULT_NONFINITE = 0, 1, 2, 3
FAULT_FORCE_LIMIT, FAULT_RIG, FAULT_LAW, FAULT_SATURATION = 4, 5, 6, 7
FAULT_NAMES = ("none", "joint limit", "emergency stop", "non-finite value",
               "force over the sensor's safety limit", "rig fault", "control law error",
               "torque saturation")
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
    force_flags: int = 0   # the force DSP's flags behind the field (FLAG_OVER_LIMIT ...)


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
        # interlocks: the force DSP's safety limit (its flag, or the field's magnitude), the
        # amplifiers' peak torque (the command is counted over it, and a run of it longer
        # than saturation_trip_s trips), a field older than stale_field_s (counted)
        self.force_limit = cfg["force_dsp"]["safety_limit_N"]
        self.torque_limit = tuple(float(x) for x in cfg["plant"]["motor"]["torque_limit"])
        self.saturation_trip_ticks = max(1, int(math.ceil(s["saturation_trip_s"] / self.period
                                                          - 1e-9)))
        self.hold_ticks = int(math.ceil(s["safe_stop_hold_s"] / self.period - 1e-9))
        self.stale_ns = to_ns(s["stale_field_s"])
        self.saturated_ticks = 0
        self.stale_field_reads = 0
        self._saturated_run = 0
        self.fault = FAULT_NONE
        self.fault_detail = ""  # what tripped the safe stop, in words, with the rig time
        self.tripped_at: int | None = None  # the tick of the trip
        # the fault-injection point (shared/inject.py): a corruption of the law's torque,
        # as a fault in the DSP's arithmetic would be, seen by the output checks
        self.tamper: Callable[[np.ndarray], np.ndarray] | None = None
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
        if inp.force_sample_ns >= 0 and inp.k * self.period_ns - inp.force_sample_ns > \
                self.stale_ns:
            self.stale_field_reads += 1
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
            if self.tamper is not None:
                tau = self.tamper(tau)
            if not (math.isfinite(tau[0]) and math.isfinite(tau[1])):
                self.trip(FAULT_NONFINITE, inp.k, f"torque command ({tau[0]}, {tau[1]}) N m")
                law, tau = STOPPED, _ZERO2
            elif abs(tau[0]) > self.torque_limit[0] or abs(tau[1]) > self.torque_limit[1]:
                self.saturated_ticks += 1
                self._saturated_run += 1
                if self._saturated_run >= self.saturation_trip_ticks:
                    self.trip(FAULT_SATURATION, inp.k, f"torque command ({tau[0]:.1f}, "
                              f"{tau[1]:.1f}) N m over the amplifiers' peak "
                              f"({self.torque_limit[0]:g}, {self.torque_limit[1]:g}) for "
                              f"{self._saturated_run} ticks")
                    law, tau = STOPPED, _ZERO2
            else:
                self._saturated_run = 0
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

    def trip(self, fault: int, k: int, detail: str) -> None:
        """The safe stop: zero torque from tick k on, and the reason in words."""
        if self.fault != FAULT_NONE:
            return
        self.fault = fault
        self.tripped_at = k
        self.fault_detail = f"{FAULT_NAMES[fault]}: {detail} at t = {k * self.period:.3f} s"

    def stopped(self, k: int) -> bool:
        """True once the safe stop has held zero torque for safe_stop_hold_s after the
        trip (the log shows the arm's response): the run ends there."""
        return self.tripped_at is not None and k - self.tripped_at >= self.hold_ticks

    def _check_safety(self, q: np.ndarray, qd: np.ndarray, inp: TickInput) -> None:
        if self.fault != FAULT_NONE:
            return
        f = inp.force
        isfinite = math.isfinite
        lim = self._lim
        if inp.estop:
            self.trip(FAULT_ESTOP, inp.k, "commanded by the host")
        elif not (isfinite(q[0]) and isfinite(q[1]) and isfinite(qd[0]) and isfinite(qd[1])):
            self.trip(FAULT_NONFINITE, inp.k, f"resolver reading q = ({q[0]}, {q[1]}), "
                      f"qd = ({qd[0]}, {qd[1]})")
        elif not (isfinite(f[0]) and isfinite(f[1]) and isfinite(f[2])):
            self.trip(FAULT_NONFINITE, inp.k, f"force field ({f[0]}, {f[1]}, {f[2]}) N")
        elif not (lim[0] <= q[0] <= lim[1] and lim[2] <= q[1] <= lim[3]):
            j = 0 if not lim[0] <= q[0] <= lim[1] else 1
            self.trip(FAULT_JOINT_LIMIT, inp.k, f"q{j + 1} = {q[j]:.3f} rad outside "
                      f"[{lim[2 * j]:g}, {lim[2 * j + 1]:g}]")
        elif inp.force_flags & FLAG_OVER_LIMIT or \
                f[0] * f[0] + f[1] * f[1] + f[2] * f[2] > self.force_limit * self.force_limit:
            self.trip(FAULT_FORCE_LIMIT, inp.k, f"|F| = {math.hypot(f[0], f[1], f[2]):.1f} N "
                      f"(limit {self.force_limit:g} N)")
