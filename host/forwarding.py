"""The host's force forwarding in polling mode: every poll period it takes the records the
force DSP has published since the last poll from the force DPRAM ring, runs each through
the mode's filter, and writes the newest result into the servo DPRAM's force field,
forward_time after the poll. The force field keeps the sample time of the newest sample
it was made from, so the servo's sample delay is measured end to end."""

from __future__ import annotations

import numpy as np

from host.filters import make_filter
from shared.records import FORCE_FIELD, to_ns


class ForwarderCore:
    """Step function: forward(records) -> force-field writes (one per poll that found data)."""

    def __init__(self, cfg: dict) -> None:
        h = cfg["host"]
        self.poll_ns = to_ns(h["poll_period_s"])
        self.forward_ns = to_ns(h["forward_time_s"])
        self.filter = make_filter(cfg)
        self.seq = 0

    def poll_time(self, publish_ns: np.ndarray) -> np.ndarray:
        """The first poll at or after each publication."""
        return -(-publish_ns // self.poll_ns) * self.poll_ns

    def forward(self, records: np.ndarray) -> np.ndarray:
        """Field writes for records (FORCE_RECORD, in publish order)."""
        if records.size == 0:
            return np.zeros(0, FORCE_FIELD)
        polls = self.poll_time(records["publish_ns"])
        out = np.zeros(records.size, FORCE_FIELD)
        m = 0
        for i in range(records.size):
            value, window = self.filter.step(records["wrench"][i, :3])
            last_of_poll = i + 1 == records.size or polls[i + 1] != polls[i]
            if last_of_poll:
                w = out[m]
                w["sample_ns"] = records["sample_ns"][i]
                w["write_ns"] = polls[i] + self.forward_ns
                w["seq"] = self.seq
                w["force"] = value
                w["window"] = window
                w["flags"] = records["flags"][i]
                self.seq += 1
                m += 1
        return out[:m]


