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
        value, window = self.filter.run(records["wrench"][:, :3])
        last = np.flatnonzero(np.r_[polls[1:] != polls[:-1], True])  # newest of each poll
        out = np.zeros(last.size, FORCE_FIELD)
        out["sample_ns"] = records["sample_ns"][last]
        out["write_ns"] = polls[last] + self.forward_ns
        out["seq"] = self.seq + np.arange(last.size)
        out["force"] = value[last]
        out["window"] = window[last]
        out["flags"] = records["flags"][last]
        self.seq += last.size
        return out
