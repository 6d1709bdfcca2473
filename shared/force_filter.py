"""The interface of a force filter, and where it runs: on the force DSP (force_dsp.filter:
it sees every calibrated sample at the sampling rate and may publish fewer records than
samples, as mode 3's block average does) or on the host (host.filter: it sees every record
the DSP published as the host forwards it, as modes 4 and 5's sliding averages do). The
built-in filters are implementations like any plug-in; a config names one by import path
("module.path:Name") or a built-in by its name (shared.plugins.BUILTIN_FILTERS).
docs/plugins.md is the guide.

A filter is causal and keeps its own state: each call gets the next batch of samples in
time order (a batch may hold zero, one or many; how the samples fall into batches depends
on the clock and must not change the result) and returns what it outputs after them."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import numpy as np
from numba import njit

from shared.config import RigConfig
from shared.plugins import PluginError, filter_path, load_class, make_params

FORCE_DSP, HOST = "force_dsp", "host"


@dataclass(frozen=True)
class FilterSetup:
    """What a filter is built from, before time starts."""

    path: str                  # its import path
    where: str                 # "force_dsp" or "host": the processor it runs on
    rate_hz: float             # the force DSP's sampling rate (a DSP filter that publishes
                               # fewer records lowers the host's record rate below it)
    length: int                # force_dsp.block_length on the DSP, host.filter_length on
                               # the host (the built-in averages' n)
    contact_threshold_N: float  # host.contact_threshold_N (mode 5's window collapse)
    params: Any                # the filter's Params from its filter_params table (None: none)
    cfg: RigConfig     # the run's resolved config (read, do not change)


class ForceSamples(NamedTuple):
    """A batch of force samples in time order, the filter's declared input."""

    sample_ns: np.ndarray  # (n,) int64: when each was sampled, rig time, ns
    wrench: np.ndarray     # (n, 6) float64: Fx, Fy, Fz N, Mx, My, Mz N m, tool frame
    count: np.ndarray      # (n,) int32: raw sensor samples behind each (1 on the DSP)


class FilteredForce(NamedTuple):
    """The filter's declared output: m <= n values, each after one input sample. The rig
    reads it before it calls the filter again, so the arrays may be views of buffers the
    filter reuses."""

    index: np.ndarray   # (m,) integers, increasing: the input sample each output follows
                        # (its sample time stamps the output); all of arange(n) for a
                        # filter that outputs once per sample
    wrench: np.ndarray  # (m, 6) float64, the filtered wrench; on the host (m, 3) will do:
                        # it forwards Fx, Fy, Fz only
    window: np.ndarray  # (m,) integers: input samples behind each output (logged as the
                        # DSP record's count, or the host field's window)


class ForceFilter(ABC):
    """A causal force filter that runs on the processor `where` names.

    Subclass it, set `where`, implement filter, and name the class in force_dsp.filter or
    host.filter (whichever `where` is). The processor builds it once, in its own process,
    before time starts (``cls(setup)``)."""

    where: ClassVar[str]  # "force_dsp" or "host"
    # The filter's parameters: a dataclass whose fields are the keys its filter_params
    # table may set; None: it takes none.
    Params: ClassVar[type | None] = None

    def __init__(self, setup: FilterSetup) -> None:
        self.setup = setup

    @abstractmethod
    def filter(self, batch: ForceSamples) -> FilteredForce:
        """The outputs after the next batch of samples."""

    def group_delay_s(self) -> float | None:
        """The delay the filter adds to a slow signal, s (summary.json's filter_delay_s);
        None if it does not say."""
        return None

    def prime(self) -> None:  # noqa: B027 - an optional hook
        """Load or compile whatever the filter calls, before time starts, without changing
        its state."""


def sampling_rate_hz(cfg: RigConfig) -> float:
    """The force DSP's sampling rate: its own clock, or (mode 1) the servo's."""
    d = cfg.force_dsp
    return 1.0 / cfg.servo.period_s if d.sync_with_servo else d.rate_hz


def make_filter(cfg: RigConfig, where: str) -> ForceFilter | None:
    """The filter the config names for `where` ("force_dsp" or "host"), built; None for
    "none". Loads the class in the calling process."""
    section = getattr(cfg, where)
    key = f"{where}.filter"
    path = filter_path(where, section.filter)
    if path is None:
        return None
    cls = load_class(key, path, ForceFilter)
    if getattr(cls, "where", None) != where:
        raise PluginError(f"{key} = {section.filter!r}: {cls.__name__} runs on "
                          f"{getattr(cls, 'where', None)!r} (its `where`), not {where!r}")
    params = make_params(cls, f"{where}.filter_params", section.filter_params)
    length = section.block_length if where == FORCE_DSP else section.filter_length
    threshold = cfg.host.contact_threshold_N
    setup = FilterSetup(path, where, sampling_rate_hz(cfg), length, threshold, params, cfg)
    try:
        return cls(setup)
    except PluginError:
        raise
    except Exception as e:  # noqa: BLE001 - whatever the filter's constructor raises
        raise PluginError(f"{key} = {section.filter!r}: building {cls.__name__} raised "
                          f"{type(e).__name__}: {' '.join(str(e).split())}") from None


_I64 = np.dtype(np.int64)
_F64 = np.dtype(np.float64)
_I32 = np.dtype(np.int32)
_ARRAY = np.ndarray
_HOST_COLUMNS = {HOST: 3, FORCE_DSP: 6}  # the host forwards Fx, Fy, Fz: 3 columns will do


def check_output(f: ForceFilter, n: int, out: object
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """out as (index int64, wrench float64, window int32), if it is a FilteredForce of
    fitting shapes for a batch of n (wrench columns: 6, or on the host 3 or 6); else a
    RuntimeError that names the filter (a broken filter stops the processor that runs
    it). That the index increases within 0..n-1 is checked where it is used (compiled)."""
    if type(out) is FilteredForce:
        index, wrench, window = out
        if (type(index) is _ARRAY and type(wrench) is _ARRAY and type(window) is _ARRAY
                and index.dtype is _I64 and wrench.dtype is _F64 and window.dtype is _I32):
            shape, m = wrench.shape, index.shape[0]  # the usual output: checked quickly
            if (wrench.ndim == 2 and index.ndim == 1 and window.ndim == 1 and m <= n
                    and shape[0] == m and window.shape[0] == m
                    and (shape[1] == 6 or shape[1] == _HOST_COLUMNS[f.setup.where])):
                return index, wrench, window
        return _check_slowly(f, n, index, wrench, window)
    raise RuntimeError(f"{f.setup.where}.filter {f.setup.path} returned "
                       f"{type(out).__name__}, not a FilteredForce")


@njit(cache=True)
def index_increases(index: np.ndarray, n: int) -> bool:
    """Whether a filter output's index increases strictly within 0..n-1: the last check of
    check_output, made inside the compiled kernels that use the index."""
    prev = -1
    for j in range(index.shape[0]):
        if index[j] <= prev or index[j] >= n:
            return False
        prev = index[j]
    return True


def _check_slowly(f: ForceFilter, n: int, index: Any, wrench: Any, window: Any
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """check_output for arrays of other integer or float types (converted) or a bad output
    (a RuntimeError that says what is wrong)."""
    if (type(index) is _ARRAY and type(wrench) is _ARRAY and type(window) is _ARRAY
            and index.ndim == 1 and wrench.ndim == 2 and window.ndim == 1):
        m, c = index.shape[0], wrench.shape[1]
        if (m <= n and window.shape[0] == m and wrench.shape[0] == m
                and (c == 6 or c == _HOST_COLUMNS[f.setup.where])
                and index.dtype.kind in "iu" and window.dtype.kind in "iu"
                and wrench.dtype.kind in "fiu"):
            return index.astype(_I64), wrench.astype(_F64), window.astype(_I32)
    cols = "6" if f.setup.where == FORCE_DSP else "3 or 6"
    raise RuntimeError(
        f"{f.setup.where}.filter {f.setup.path} returned index, wrench, window of "
        f"{_what(index)}, {_what(wrench)}, {_what(window)} for {n} samples; expected "
        f"integer (m,), float (m, {cols}), integer (m,) arrays with m <= {n}")


def _what(v: Any) -> str:
    return f"{v.shape} {v.dtype}" if isinstance(v, np.ndarray) else type(v).__name__
