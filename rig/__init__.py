"""The bench around the emulated machine: the CLI, the launcher and the clocks' drivers,
the recorder, the run summary, the benches, reports, sweeps, the latency benchmark and
the free-impact study. It sits above the four boards (plant, force_dsp, host, servo_dsp)
and shared/; none of them imports it.

From Python (rig/api.py):

    import rig
    r = rig.run(clock="inline")            # or rig.load("runs/latest")
    r.summary["peak_normal_force_N"], r.frame("/servo/tick")

The names below load on first use, so `import rig` (which the `rig` command does) stays
as cheap as the command's own imports."""

from __future__ import annotations

import importlib
from typing import Any

_API = ("run", "load", "Run", "bench_modes", "bench_transition", "UsageError",
        "RigFaultError")
__all__ = [*_API, "sweep"]


def __getattr__(name: str) -> Any:
    if name in _API:
        return getattr(importlib.import_module("rig.api"), name)
    if name == "sweep":
        # the module rig/sweep.py, which calls as rig.api.sweep (a package attribute
        # cannot be both a submodule and a function)
        return importlib.import_module("rig.sweep")
    raise AttributeError(f"module 'rig' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
