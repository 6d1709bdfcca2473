"""Plug-ins for tests/test_plugins.py, named by import path ("tests.sample_plugins:Name")
like a user's own: copies of the built-ins, laws that fail in each way the servo must
catch, and classes that do not fit the interfaces."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from force_dsp.block import BlockAverage
from host.filters import VariableSlidingAverage
from servo_dsp.complete_task import CompleteTask
from servo_dsp.law_api import LawInput, LawOutput, ServoLaw
from shared.force_filter import FilteredForce, ForceFilter, ForceSamples

FAIL_AT_S = 1.0  # the failing laws run the thesis's law until this rig time


class CompleteTaskCopy(CompleteTask):
    """The built-in law, reached from outside the rig's packages."""


class BlockAverageCopy(BlockAverage):
    """The built-in mode 3 filter, reached from outside."""


class VariableSlidingAverageCopy(VariableSlidingAverage):
    """The built-in mode 5 filter, reached from outside."""


class RaisesLaw(CompleteTask):
    def step(self, inp: LawInput) -> LawOutput:
        out = super().step(inp)
        if inp.t >= FAIL_AT_S:
            gain = 1.0 / (inp.t - inp.t)  # a bug: float division by zero
            return out._replace(tau=gain * out.tau)
        return out


class WrongShapeLaw(CompleteTask):
    def step(self, inp: LawInput) -> LawOutput:
        out = super().step(inp)
        return out._replace(tau=np.zeros(3)) if inp.t >= FAIL_AT_S else out


class NonFiniteLaw(CompleteTask):
    def step(self, inp: LawInput) -> LawOutput:
        out = super().step(inp)
        return out._replace(tau=np.array([np.nan, 1.0])) if inp.t >= FAIL_AT_S else out


class ReturnsNoneLaw(CompleteTask):
    def step(self, inp: LawInput) -> LawOutput:
        out = super().step(inp)
        return None if inp.t >= FAIL_AT_S else out  # type: ignore[return-value]


class ListTorqueLaw(CompleteTask):
    def step(self, inp: LawInput) -> LawOutput:
        out = super().step(inp)
        return out._replace(tau=[0.0, 0.0]) if inp.t >= FAIL_AT_S else out


class TextTelemetryLaw(CompleteTask):
    def step(self, inp: LawInput) -> LawOutput:
        out = super().step(inp)
        bad = ("high",) * len(out.telemetry)
        return out._replace(telemetry=bad) if inp.t >= FAIL_AT_S else out


class NotALaw:
    """Has a step, but is no ServoLaw."""

    def step(self, inp: LawInput) -> LawOutput:
        return LawOutput(np.zeros(2))


class NoStepLaw(ServoLaw):
    """Forgets step."""


class BrokenConstructorLaw(CompleteTask):
    def __init__(self, setup: object) -> None:
        raise RuntimeError("no gains\nfound")


class GainLaw(ServoLaw):
    """Zero torque; declares parameters and telemetry."""

    @dataclass(frozen=True)
    class Params:
        gain: float
        label: str = "x"
        limits: list[float] | None = None

    telemetry = ("gain", "xi_hat")

    def step(self, inp: LawInput) -> LawOutput:
        return LawOutput(np.zeros(2), telemetry=(self.setup.params.gain, 0.5))


class HostPassThrough(ForceFilter):
    """A host filter, named where the DSP's belongs."""

    where = "host"

    def filter(self, batch: ForceSamples) -> FilteredForce:
        n = batch.wrench.shape[0]
        return FilteredForce(np.arange(n), batch.wrench, np.ones(n, np.int32))
