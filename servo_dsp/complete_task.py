"""The thesis's complete-task controller (docs/model.md), the servo's built-in law and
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
        s = cfg.servo
        a = cfg.plant.arm
        self.l1, self.l2 = a.l1, a.l2
        self.period = s.period_s
        self.gains = Gains.from_config(cfg)
        self.adaptive = s.motion_law == "adaptive"
        self.adapt_xi = s.adapt_xi
        self.table = table = setup.table
        self.surface = setup.surface
        self.modifier = Modifier(table, self.surface, cfg.task.elbow,
                                 s.transition_depth_m)
        self.supervisor = Supervisor(cfg)
        self.beta_hat = tuple(float(b) for b in s.beta0)  # (p1, p2, p3)
        self.xi_hat = s.xi0
        self.e_vfn = 0.0
        self.sigma_mode = 1.0 if s.tangential_model == "along" else -1.0
        self._travel = [1.0 if x >= 0.0 else -1.0 for x in table["surf"][:, 1].tolist()]

    def new_cycle(self, cycle: int) -> None:
        """A new cycle plans against the believed surface again, its force integral at 0."""
        self.modifier.reset()
        self.e_vfn = 0.0

    def step(self, inp: LawInput) -> LawOutput:
        q, qd = inp.q, inp.qd
        dec = self.supervisor.step(inp.phase, inp.cycle, inp.f_n)
        law = dec.law
        if dec.impact:
            self.modifier.activate(q)
        if dec.settled:
            self.modifier.settle(q)
        d = self.modifier.desired(inp.row)
        g = self.gains
        if law == MOTION:
            t1, t2, ev1, ev2, db1, db2, db3 = motion_law(q, qd, d, self.beta_hat, g.fv, g.lam,
                                                         g.adapt)
            if self.adaptive:
                b1, b2, b3 = self.beta_hat
                T = self.period
                self.beta_hat = (b1 + T * db1, b2 + T * db2, b3 + T * db3)
            self.e_vfn = 0.0
        elif law == TRANSITION:
            t1, t2, ev1, ev2 = transition_law(q, qd, d, self.beta_hat, g.fv, g.lam, g.lambda_tn,
                                              g.sign_boundary, self.surface.geom, self.l1,
                                              self.l2)
        else:
            sigma = self.sigma_mode * self._travel[inp.row]
            t1, t2, ev1, ev2, e_fn, dxi = hybrid_law(
                q, qd, d, self.beta_hat, g.fv, g.lam, g.beta_f, g.gamma_f, self.surface.geom,
                self.l1, self.l2, inp.f_n, inp.f_nd, self.e_vfn, self.xi_hat, sigma)
            self.e_vfn += self.period * e_fn
            if self.adapt_xi:
                self.xi_hat += self.period * dxi
        b1, b2, b3 = self.beta_hat
        return _output((np.array((t1, t2)), law, (d[0], d[1], d[2], d[3], ev1, ev2, b1, b2,
                                                   b3, self.xi_hat, self.e_vfn)))

    def prime(self) -> None:
        """Call every compiled kernel once on the first table row, so numba has loaded
        them before the run. No state changes."""
        t, g = self.table, self.gains
        q, qd = t["q"][0].copy(), t["qd"][0].copy()  # the resolver reading is writable
        d = (*t["q"][0].tolist(), *t["qd"][0].tolist(), *t["qdd"][0].tolist())
        motion_law(q, qd, d, self.beta_hat, g.fv, g.lam, g.adapt)
        transition_law(q, qd, d, self.beta_hat, g.fv, g.lam, g.lambda_tn, g.sign_boundary,
                       self.surface.geom, self.l1, self.l2)
        hybrid_law(q, qd, d, self.beta_hat, g.fv, g.lam, g.beta_f, g.gamma_f,
                   self.surface.geom, self.l1, self.l2, 0.0, 0.0, 0.0, self.xi_hat, -1.0)
        self.modifier.prime()
        forward_kinematics(q, self.l1, self.l2)  # where the impact locates the surface
