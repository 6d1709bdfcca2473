"""The rig's boards (docs/rig.md, "Boards"): what each segment holds and who writes it. Every
part has exactly one writer; watermarks are tick counts ("all my output for ticks below w
is written").

clock    the watermarks, heartbeats, asleep flags and pids of the four processors, the table
         size, the start instant (the handshake's go), the abort flag, the processor
         that faulted and the operator's e-stop button (launcher), the DSP the host's
         executive found silent (host)
motor    torque commands (servo -> plant), resolver readings (plant -> servo)
analog   the sensor's analog lines, one row per plant step (plant -> force DSP)
force    force records (force DSP -> host)
servo    force-field writes (host -> servo), the downloaded trajectory table and the
         emergency-stop line (host -> servo)
telemetry one mailbox per processor (-> the recorder)
command  the host's command mailbox to the force DSP
"""

from __future__ import annotations

import numpy as np

from shared.board import MailboxSpec, RegisterSpec, RingSpec
from shared.records import ANALOG, FORCE_FIELD, FORCE_RECORD, RESOLVER, TORQUE

I64 = np.dtype(np.int64)
PROCESSORS = ("plant", "force_dsp", "host", "servo_dsp")

TABLE_ROW = np.dtype([
    ("q", np.float64, 2), ("qd", np.float64, 2), ("qdd", np.float64, 2),
    ("phase", np.int64), ("cycle", np.int64), ("contact_force", np.float64),
    ("surf", np.float64, 6),
])

TELEMETRY_BYTES = 1 << 21
COMMAND_BYTES = 1 << 12


def layouts(table_rows: int) -> dict[str, tuple]:
    """Board name -> its parts, for a run whose table has table_rows rows."""
    return {
        "clock": tuple(RegisterSpec(f"wm_{p}", I64) for p in PROCESSORS)
        + tuple(RegisterSpec(f"hb_{p}", I64) for p in PROCESSORS)
        + tuple(RegisterSpec(f"asleep_{p}", I64) for p in PROCESSORS)
        + tuple(RegisterSpec(f"pid_{p}", I64) for p in PROCESSORS)
        + (RegisterSpec("table_rows", I64), RegisterSpec("start_ns", I64),
           RegisterSpec("abort", I64), RegisterSpec("faulted", I64),
           RegisterSpec("estop_request", I64), RegisterSpec("silent_dsp", I64),
           RegisterSpec("release", I64)),
        "motor": (RingSpec("torque", TORQUE, 64), RingSpec("resolver", RESOLVER, 64)),
        "analog": (RingSpec("lines", ANALOG, 2048),),
        "force": (RingSpec("records", FORCE_RECORD, 4096),),
        "servo": (RingSpec("field", FORCE_FIELD, 1024),
                  RingSpec("table", TABLE_ROW, max(1, table_rows)), RegisterSpec("estop", I64)),
        "telemetry": tuple(MailboxSpec(p, TELEMETRY_BYTES) for p in PROCESSORS),
        "command": (MailboxSpec("force_dsp", COMMAND_BYTES),),
    }


def table_to_rows(table: dict) -> np.ndarray:
    rows = np.zeros(table["phase"].size, TABLE_ROW)
    for k in ("q", "qd", "qdd", "phase", "cycle", "contact_force", "surf"):
        rows[k] = table[k]
    return rows


def rows_to_table(rows: np.ndarray, period: float) -> dict:
    t = {k: rows[k].copy() for k in ("q", "qd", "qdd", "cycle", "contact_force", "surf")}
    t["phase"] = rows["phase"].astype(np.int8)
    t["cycle"] = t["cycle"].astype(np.int32)
    t["period"] = period
    return t
