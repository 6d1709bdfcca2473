"""The force DSP's work for one servo tick, as the inline scheduler and the DSP process
both run it: take the analog lines up to t_k+1, sample them on the DSP's clock in
[t_k, t_k+1) through the ADC, process, and publish every record finished by t_k+1 (the
rest wait for the next tick: the DSP's watermark says "all my records up to t_k+1")."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from force_dsp.adc import Adc
from force_dsp.core import ForceDspCore, published, sample_indices, sample_times_ns, sampling_clock
from shared.analog import AnalogLines, BoardLines
from shared.config import RigConfig
from shared.held import Held
from shared.records import FORCE_RECORD, to_ns
from shared.telemetry import FORCE_SAMPLES

Sink = Callable[[str, int, dict], None]

# Ticks of sampling instants the lock-step stage computes at a time (a few milliseconds of
# numpy per window; the window's instants and bounds, not the run's, stay in memory).
_WINDOW = 1000


class Schedule:
    """The run's sampling instants, sample_times_ns(cfg, 0, end_ns), as a sequence whose
    items are computed when indexed (schedule[i], schedule.size), not an array as long
    as the run."""

    def __init__(self, cfg: RigConfig, end_ns: int) -> None:
        self.period, self.phase = sampling_clock(cfg)
        self.first, last = sample_indices(cfg, 0, end_ns)
        self.size = max(0, last - self.first)

    def __len__(self) -> int:
        return self.size

    def __getitem__(self, i: int) -> int:
        if not 0 <= i < self.size:
            raise IndexError(f"sampling instant {i} of {self.size}")
        # round() halves to even as np.rint does; the product is the same double
        return self.phase + round((self.first + i) * self.period)


class ForceDspStage:
    def __init__(self, cfg: RigConfig, n_ticks: int, sink: Sink, history_s: float = 0.0) -> None:
        self.core = ForceDspCore(cfg)
        self.adc = Adc.from_config(cfg)
        h = cfg.plant.integration.step_s
        self.T = to_ns(cfg.servo.period_s)
        # the lines the DSP can still sample: two servo periods under the lock-step clocks,
        # history_s under the wall clock, where the plant may run ahead of a late DSP
        keep = max(4, int(round(max(2 * cfg.servo.period_s, history_s) / h)) + 2)
        self.lines = AnalogLines(h, keep)
        self.cfg, self.n_ticks = cfg, n_ticks
        # the lock-step clocks' sampling instants, a window of _WINDOW ticks at a time (the
        # whole run's would grow with its length): tick k samples _times[b[j]:b[j+1]],
        # j = k - _k0
        self._k0 = -1
        self._times = np.zeros(0, np.int64)
        self._b: list[int] = []
        self._schedule: Schedule | None = None
        self.held = Held(FORCE_RECORD, published)  # records published after t_k+1
        self.sink = sink

    @property
    def schedule(self) -> Schedule:
        """Every sampling instant of the run (ns; the wall clock's interrupt schedule),
        each computed when indexed."""
        if self._schedule is None:
            self._schedule = Schedule(self.cfg, self.n_ticks * self.T)
        return self._schedule

    def _window(self, k: int) -> None:
        """The sampling instants of the window of ticks holding tick k: the run's schedule
        (sample_times_ns from 0 to the run's end) cut at the ticks by value, as one
        schedule of the whole run would be (a tick's margin each side covers rounding)."""
        k0 = k - k % _WINDOW
        k1 = min(k0 + _WINDOW, self.n_ticks)
        T = self.T
        self._times = sample_times_ns(self.cfg, max(0, (k0 - 1) * T),
                                      min(self.n_ticks, k1 + 1) * T)
        self._b = np.searchsorted(self._times, np.arange(k0, k1 + 1) * T).tolist()
        self._k0 = k0

    def prime(self) -> None:
        """Load the DSP's compiled kernels before the run (see ServoCore.prime)."""
        self.core.prime(self.adc)
        published(np.zeros(1, FORCE_RECORD), 0)

    def receive(self, rows: np.ndarray) -> None:
        """Analog-line rows from the plant (in step order)."""
        self.lines.append_lines(rows)

    def sample_in_place(self, lines: BoardLines) -> None:
        """Sample the analog board's ring in place from now on (lock-step clocks only:
        shared.analog.BoardLines says why), not a copy of it."""
        self.lines = lines

    def start(self, bus: dict) -> None:
        """Before tick 0: the lines at t = 0, if they came as values (inline)."""
        rows = bus.pop("analog.lines", None)
        if rows is not None:
            self.receive(rows)

    def update(self, k: int, bus: dict) -> None:
        """Lock-step tick k on the ports' values: the lines to t_k+1 in (as values inline;
        sampled in place on the board otherwise), the records published by t_k+1 out."""
        rows = bus.pop("analog.lines", None)
        if rows is not None:
            self.receive(rows)
        bus["force.records"] = self.step(k)

    can_stop = False  # (stopped(): never)

    def stopped(self, k: int) -> bool:
        return False

    def step(self, k: int) -> np.ndarray:
        """Sample [t_k, t_k+1); the records published by t_k+1."""
        t1 = (k + 1) * self.T
        j = k - self._k0
        if k < self.n_ticks and not 0 <= j < len(self._b) - 1:
            self._window(k)
            j = k - self._k0
        i0, i1 = (self._b[j], self._b[j + 1]) if k < self.n_ticks else (0, 0)
        if i1 > i0:
            self.held.add(self.sample(self._times[i0:i1]))
        return self.held.release(t1)

    def sample(self, times: np.ndarray, clock: Callable[[], int] | None = None) -> np.ndarray:
        """Sample the lines at times (ns, in order) and process them: the records they
        complete, logged. With a clock (the wall clock's: it waits out the modelled
        processing time and reads rig time), they carry the measured time they are
        published instead of the modelled one."""
        recs = self.core.sample_and_process(self.lines, self.adc, times)
        if recs.size:
            if clock is not None:
                recs["publish_ns"] = clock()
            self.sink(FORCE_SAMPLES.topic, int(recs["sample_ns"][0]), recs)
        return recs

    def covers(self, t_ns: int) -> bool:
        """Whether the lines reach t_ns yet (the plant has integrated that far)."""
        return self.lines.span()[1] >= t_ns * 1e-9 - 1e-12
