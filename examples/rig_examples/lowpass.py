"""A first-order low-pass force filter on the host, as a plug-in ForceFilter: each record's
force through y += a (x - y), a = 1 - exp(-2 pi f_c dt), dt the time since the previous
record (so it keeps its cut-off whatever the record rate). It takes the 30-40 Hz
components of the sensor signal (docs/model.md) down by 4-6 dB at f_c = 20 Hz, for a
group delay of 1/(2 pi f_c) (8 ms): more smoothing than mode 4's 8-sample average at
2 kHz (1.75 ms), and more delay. It filters Fx, Fy, Fz, the columns the host forwards,
in plain Python floats."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shared.force_filter import HOST, FilteredForce, FilterSetup, ForceFilter, ForceSamples


class FirstOrderLowPass(ForceFilter):
    """y' = 2 pi f_c (x - y) per record, started at the first record."""

    where = HOST

    @dataclass(frozen=True)
    class Params:
        """host.filter_params."""

        cutoff_hz: float = 20.0

        def __post_init__(self) -> None:
            if not self.cutoff_hz > 0:
                raise ValueError("cutoff_hz must be > 0")

    def __init__(self, setup: FilterSetup) -> None:
        super().__init__(setup)
        self.w = 2.0 * math.pi * setup.params.cutoff_hz
        self.y: list[float] | None = None  # Fx, Fy, Fz
        self.last_ns = 0
        # the moving-average length of the same group delay, logged as the field's window
        self.equivalent = max(1, round(2.0 * setup.rate_hz / self.w + 1.0))

    def filter(self, batch: ForceSamples) -> FilteredForce:
        n = batch.wrench.shape[0]
        out = []
        y = self.y
        for t, x in zip(batch.sample_ns.tolist(), batch.wrench[:, :3].tolist(), strict=True):
            if y is None:
                y = x
            else:
                a = 1.0 - math.exp(-self.w * (t - self.last_ns) * 1e-9)
                y = [y[0] + a * (x[0] - y[0]), y[1] + a * (x[1] - y[1]),
                     y[2] + a * (x[2] - y[2])]
            self.last_ns = t
            out.append(y)
        self.y = y
        return FilteredForce(np.arange(n), np.array(out).reshape(n, 3),
                             np.full(n, self.equivalent, np.int32))

    def group_delay_s(self) -> float:
        return 1.0 / self.w
