"""Record layouts that cross a processor boundary. Each is a numpy structured dtype, so
the same bytes serve a DPRAM ring slot, a batch in the inline scheduler and a log row.
Every record carries the time its information was born (sample_ns) and the time it was
published (publish_ns), so delays are measured, not inferred. Times are integer
nanoseconds of rig time: exact, and identical in every clock mode."""

from __future__ import annotations

import numpy as np

# Host -> servo (the downloaded trajectory table): the phase of the complete task, per row.
FREE, APPROACH, CONTACT, LEAVE, RETURN = 0, 1, 2, 3, 4
PHASE_NAMES = ("free", "approach", "contact", "leave", "return")

# Servo -> recorder (the tick telemetry's law field): which control law ran.
MOTION, TRANSITION, CONSTRAINED, STOPPED = 0, 1, 2, 3
LAW_NAMES = ("motion", "transition", "constrained", "stopped")

# Servo -> recorder (the tick telemetry's fault field): what tripped the safe stop
# (docs/faults.md).
FAULT_NONE, FAULT_JOINT_LIMIT, FAULT_ESTOP, FAULT_NONFINITE = 0, 1, 2, 3
FAULT_FORCE_LIMIT, FAULT_RIG, FAULT_LAW, FAULT_SATURATION = 4, 5, 6, 7
FAULT_NAMES = ("none", "joint limit", "emergency stop", "non-finite value",
               "force over the sensor's safety limit", "rig fault", "control law error",
               "torque saturation")

# Force DSP -> host (the force DPRAM ring): one processed sample, or one block average.
FORCE_RECORD = np.dtype([
    ("sample_ns", np.int64),   # the newest sample the record contains
    ("publish_ns", np.int64),  # when the DSP finished it
    ("seq", np.int64),
    ("wrench", np.float64, 6),  # tool frame: Fx, Fy, Fz N; Mx, My, Mz N m
    ("count", np.int32),       # samples averaged into it
    ("flags", np.uint32),
])

# Host -> servo (the force field register of the servo DPRAM).
FORCE_FIELD = np.dtype([
    ("sample_ns", np.int64),
    ("write_ns", np.int64),
    ("seq", np.int64),
    ("force", np.float64, 3),  # tool frame Fx, Fy, Fz after the host's filter
    ("window", np.int32),      # samples in the host filter's window (1 with no filter)
    ("flags", np.uint32),
])

# Flags a sample can carry (force DSP's checks).
FLAG_SATURATED = 1 << 0     # an ADC channel clipped
FLAG_OVER_LIMIT = 1 << 1    # force above the sensor's safety limit

NS = 1_000_000_000


def join(parts: list[np.ndarray]) -> np.ndarray:
    """Records of one layout, joined in order. By bytes: np.concatenate promotes a
    structured dtype field by field in Python (0.5 ms for 26 small parts, against 8 us)."""
    if len(parts) == 1:
        return parts[0]
    return np.frombuffer(bytearray(b"".join([p.tobytes() for p in parts])), parts[0].dtype)


def to_ns(seconds: float) -> int:
    """Seconds to whole nanoseconds (rounded)."""
    return int(round(seconds * NS))

# Plant -> servo (motor/resolver I/O board): the resolver converter's output at a tick.
RESOLVER = np.dtype([
    ("k", np.int64),           # the tick this reading is for (time k T_s)
    ("q", np.float64, 2),      # quantised joint angles, rad
    ("qd", np.float64, 2),     # resolver-to-digital velocity, rad/s
])

# Servo -> plant (motor amplifier input): the torque command of tick k.
TORQUE = np.dtype([
    ("k", np.int64),
    ("out_ns", np.int64),      # when it reaches the amplifiers (t_k + dt)
    ("tau", np.float64, 2),
])

# One integrated step of the plant: the columns of its step records (plant.dynamics).
PLANT_STEP = np.dtype([(name, np.float64) for name in (
    "t", "q1", "q2", "qd1", "qd2", "fx", "fy", "f_n", "f_t", "pen")])

# Plant -> telemetry (its true state at every step), as the log keeps it: the step's time
# in ns and its state in float32 (36 bytes a step, not 80: at 10 kHz these rows are most
# of what goes through the telemetry mailboxes). The plant's kernel writes them.
TRUTH = np.dtype([("t_ns", np.int64), *((name, np.float32) for name in (
    "q1", "q2", "qd1", "qd2", "f_n", "f_t", "pen"))])

# Plant -> force DSP (the sensor's analog lines): one row per plant step.
ANALOG = np.dtype([
    ("step", np.int64),
    ("v", np.float64, 7),      # six bridge voltages after the anti-alias filter, and the
                               # temperature channel (degC)
])
