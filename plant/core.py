"""The plant core: one object that holds the physical state and advances it under a held
motor torque. A process main (or the inline scheduler) calls advance(); nothing here
knows about clocks or DPRAM."""

from __future__ import annotations

import numpy as np

from plant.burrs import burrs
from plant.contact import contact_params
from plant.dynamics import RECORD_WIDTH, advance, write_record
from plant.ground_truth import ContactMonitor
from plant.resolver import Resolver
from plant.sensor import AnalogFrontEnd
from shared.arm import ArmParams, arm_params, saturate
from shared.surface import true_surface


class Plant:
    """Arm + workpiece + contact + sensor front end, stepped at plant.integration.step_s.

    tangential overrides the tool's f_t / f_n ratio (the impact study's wall friction)."""

    def __init__(self, cfg: dict, seed: int, q0: np.ndarray, qd0: np.ndarray | None = None,
                 tangential: float | None = None) -> None:
        self.arm: ArmParams = arm_params(cfg)
        self.contact = contact_params(cfg, tangential)
        self.surface = true_surface(cfg)
        rng = np.random.default_rng([int(seed), 0xB0B])
        self.burr_pos, self.burr_h, self.burr_w = burrs(cfg, rng)
        self.h: float = cfg["plant"]["integration"]["step_s"]
        qd0 = np.zeros(2) if qd0 is None else qd0
        self.state = np.array([q0[0], q0[1], qd0[0], qd0[1]], dtype=float)
        self.steps = 0
        self.front_end = AnalogFrontEnd(cfg, seed)
        self.monitor = ContactMonitor(cfg["plant"]["contact"]["loss_gap_m"])
        self.resolver = Resolver(cfg["plant"]["resolver"]["counts_per_rev"])
        self.saturated_steps = 0
        # The signals exist from t = 0: the sensor can be sampled at the initial instant.
        first = self.record()
        self.front_end.process(first)
        self.monitor.update(first)

    def record(self) -> np.ndarray:
        """The plant's record (columns of plant.dynamics) at the current instant, (1, w)."""
        row = np.empty((1, RECORD_WIDTH))
        q1, q2, qd1, qd2 = (float(x) for x in self.state)
        write_record(q1, q2, qd1, qd2, self.t, self.arm, self.contact, self.surface,
                     self.burr_pos, self.burr_h, self.burr_w, row[0])
        return row

    @property
    def t(self) -> float:
        """Plant time: a whole number of steps, so it never drifts."""
        return self.steps * self.h

    @property
    def q(self) -> np.ndarray:
        return self.state[:2].copy()

    @property
    def qd(self) -> np.ndarray:
        return self.state[2:].copy()

    def advance(self, tau: np.ndarray, n_steps: int, tau_next: np.ndarray | None = None,
                n_first: int | None = None) -> np.ndarray:
        """Integrate n_steps under the held torque command tau (or tau for the first
        n_first steps and tau_next after); returns the step records (columns in
        plant.dynamics) and feeds them to the sensor and the contact monitor."""
        ta = self._saturated(tau, n_first if tau_next is not None else n_steps)
        tb = ta if tau_next is None else self._saturated(tau_next, n_steps - n_first)
        out = np.empty((n_steps, RECORD_WIDTH))
        advance(self.state, ta, tb, n_steps if tau_next is None else n_first, self.steps,
                self.h, self.arm, self.contact, self.surface, self.burr_pos, self.burr_h,
                self.burr_w, out)
        self.steps += n_steps
        self.monitor.update(out)
        self.front_end.process(out)
        return out

    def _saturated(self, tau: np.ndarray, steps: int) -> np.ndarray:
        a = self.arm
        t1, t2 = float(tau[0]), float(tau[1])
        if abs(t1) <= a.tau_max1 and abs(t2) <= a.tau_max2:
            return tau
        self.saturated_steps += steps
        return np.array(saturate(t1, t2, a))

