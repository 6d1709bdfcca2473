"""The thesis's complete-task controller (SPEC.md section 2), the servo's built-in law and
the default of servo.law: the supervisor's event-based switching between the unconstrained
(adaptive Slotine-Li or computed torque), transition and constrained (adaptive hybrid
position/force) laws, the adaptation of beta_hat and xi_hat, the force error integral
e_vfn and the trajectory modification at the first impact. servo.control = "direct" is the
thesis's baseline (the constrained law on the planned segment A-B, contact ignored).

It is a ServoLaw like any plug-in; its gains are the [servo] keys (docs/control.md)."""

from __future__ import annotations

import numpy as np

from servo_dsp.law_api import TICK_COLUMNS, LawInput, LawOutput, LawSetup, ServoLaw
from servo_dsp.laws import Gains, hybrid_law, motion_law, transition_law
from servo_dsp.modification import Modifier
from servo_dsp.supervisor import Supervisor
from shared.arm import forward_kinematics
from shared.records import MOTION, TRANSITION

_output = LawOutput._make  # LawOutput(tau, law, telemetry), a little faster per tick


class CompleteTask(ServoLaw):
    """Unconstrained -> (first impact) transition -> (stable contact) constrained ->
    (plan leaves the surface) unconstrained, every cycle; or the direct switch."""

    # the desired row it tracked (modified after the impact), e_v and its estimates
    telemetry = TICK_COLUMNS

    def __init__(self, setup: LawSetup) -> None:
        super().__init__(setup)
        cfg = setup.cfg
        s = cfg["servo"]
        a = cfg["plant"]["arm"]
        self.l1, self.l2 = a["l1"], a["l2"]
        self.period = s["period_s"]
        self.gains = Gains.from_config(cfg)
        self.adaptive = s["motion_law"] == "adaptive"
        self.adapt_xi = s["adapt_xi"]
        self.table = table = setup.table
        self.surface = setup.surface
        self.modifier = Modifier(table, self.surface, cfg["task"]["elbow"],
                                 s["transition_depth_m"])
        self.supervisor = Supervisor(cfg)
        self.beta_hat = np.array(s["beta0"], dtype=float)
        self.xi_hat = s["xi0"]
        self.e_vfn = 0.0
        self.sigma_mode = 1.0 if s["tangential_model"] == "along" else -1.0
        self._travel = [1.0 if x >= 0.0 else -1.0 for x in table["surf"][:, 1].tolist()]

    def new_cycle(self, cycle: int) -> None:
        """A new cycle plans against the believed surface again, its force integral at 0."""
        self.modifier.reset()
        self.e_vfn = 0.0

    def step(self, inp: LawInput) -> LawOutput:
        k, q, qd = inp.k, inp.q, inp.qd
        dec = self.supervisor.step(inp.phase, inp.cycle, inp.f_n)
        law = dec.law
        if dec.impact:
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
            sigma = self.sigma_mode * self._travel[k]
            tau, ev, e_fn, dxi = hybrid_law(q, qd, d.q, d.qd, d.qdd, self.beta_hat, g.fv,
                                            g.lam, g.beta_f, g.gamma_f, self.surface.geom,
                                            self.l1, self.l2, inp.f_n, inp.f_nd, self.e_vfn,
                                            self.xi_hat, sigma)
            self.e_vfn += self.period * e_fn
            if self.adapt_xi:
                self.xi_hat += self.period * dxi
        b, dq, dqd = self.beta_hat, d.q, d.qd
        return _output((tau, law, (dq[0], dq[1], dqd[0], dqd[1], ev[0], ev[1], b[0], b[1],
                                   b[2], self.xi_hat, self.e_vfn)))

    def prime(self) -> None:
        """Call every compiled kernel once on the first table row, with the desired rows
        read-only (the plan's, as the servo passes them) and writable (the modified
        trajectory's), so numba has loaded both before the run. No state changes."""
        t, g = self.table, self.gains
        q, qd = t["q"][0].copy(), t["qd"][0].copy()  # the resolver reading is writable
        for rows in ((_read_only(t["q"][0]), _read_only(t["qd"][0]), _read_only(t["qdd"][0])),
                     (q, qd, t["qdd"][0].copy())):
            motion_law(q, qd, *rows, self.beta_hat, g.fv, g.lam, g.adapt)
            transition_law(q, qd, *rows, self.beta_hat, g.fv, g.lam, g.lambda_tn,
                           g.sign_boundary, self.surface.geom, self.l1, self.l2)
            hybrid_law(q, qd, *rows, self.beta_hat, g.fv, g.lam, g.beta_f, g.gamma_f,
                       self.surface.geom, self.l1, self.l2, 0.0, 0.0, 0.0, self.xi_hat, -1.0)
        self.modifier.prime()
        forward_kinematics(q, self.l1, self.l2)  # where the impact locates the surface


def _read_only(a: np.ndarray) -> np.ndarray:
    """A read-only view (the plan's rows are; a deep copy of the law, as a prime may run
    on, would not be)."""
    v = a.view()
    v.flags.writeable = False
    return v
