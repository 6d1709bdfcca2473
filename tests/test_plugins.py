"""Plug-in control laws and force filters (docs/plugins.md): the loader's one-line errors,
the built-ins reached by import path like any plug-in, the example pair in every clock,
and the safe stop when a loaded law fails. Runs are cut short with run.duration_s."""

from __future__ import annotations

import glob
import os
import re

import numpy as np
import pytest

from rig.faults import RigFaultError
from rig.inline import InlineRig, run_inline
from rig.launcher import run_processes
from rig.recorder import channels_equal, read_channels
from servo_dsp.core import FAULT_LAW, FAULT_NAMES
from shared.config import CONFIG_DIR, ConfigError, RigConfig, load_config
from shared.force_filter import make_filter
from shared.plugins import PluginError
from shared.records import STOPPED
from tests.conftest import run_rig

EXAMPLE = CONFIG_DIR / "experiments" / "impedance-example.toml"
SHORT = "run.duration_s=5.0"  # past the first impact (about 3.4 s) on the default wall task


def _cfg(*overrides: str, files: tuple = ()) -> RigConfig:
    return load_config(list(files), ['run.clock="inline"', *overrides])


def _law(name: str) -> str:
    return f'servo.law="tests.sample_plugins:{name}"'


def _rig_segments() -> set[str]:
    return set(glob.glob(f"/dev/shm/rig{os.getpid()}_*"))


def _joined(messages: dict, topic: str) -> dict[str, np.ndarray]:
    msgs = [m for _, m in messages[topic]]
    return {k: np.concatenate([np.atleast_1d(m[k]) for m in msgs]) for k in msgs[0]}


@pytest.mark.parametrize("setting,needle", [
    ("servo.law=complete_task", "servo.law: expected an import path 'module.path:Name'"),
    ("host.filter=boxcar", "expected none, sliding, variable or an import path"),
    ("force_dsp.filter=a.b", "expected block, none or an import path"),
])
def test_a_malformed_plugin_setting_is_refused_when_the_config_loads(setting, needle):
    with pytest.raises(ConfigError, match=needle):
        load_config(overrides=[setting])


@pytest.mark.parametrize("overrides,needle", [
    ([_law("Missing")], "module tests.sample_plugins has no 'Missing'"),
    (['servo.law="nosuch.pkg:Law"'], "no module named 'nosuch' on this machine's Python path"),
    ([_law("NotALaw")], "class NotALaw does not implement servo_dsp.law_api.ServoLaw"),
    ([_law("NoStepLaw")], "NoStepLaw does not implement ServoLaw.step"),
    ([_law("BrokenConstructorLaw")],
     "building BrokenConstructorLaw raised RuntimeError: no gains found"),
    ([_law("CompleteTaskCopy"), "servo.law_params.gain=2"],
     "servo.law_params: CompleteTaskCopy takes no parameters, got gain"),
    ([_law("GainLaw")], "servo.law_params.gain: GainLaw needs this parameter"),
    ([_law("GainLaw"), "servo.law_params.gain=1", "servo.law_params.gian=2"],
     "servo.law_params.gian: unknown parameter of GainLaw \\(it takes: gain, label, limits"),
    ([_law("GainLaw"), 'servo.law_params.gain="high"'],
     "servo.law_params.gain: expected a number, got str"),
    ([_law("GainLaw"), "servo.law_params.gain=1", "servo.law_params.limits=[1, true]"],
     "servo.law_params.limits\\[1\\]: expected a number, got bool"),
])
def test_a_law_that_cannot_be_loaded_is_one_line_naming_the_key(overrides, needle):
    with pytest.raises(PluginError, match=needle) as err:
        InlineRig(_cfg(*overrides))
    assert "\n" not in str(err.value)


def test_a_filter_is_loaded_only_where_it_says_it_runs():
    cfg = _cfg('force_dsp.filter="tests.sample_plugins:HostPassThrough"')
    with pytest.raises(PluginError, match="HostPassThrough runs on 'host' .*not 'force_dsp'"):
        make_filter(cfg, "force_dsp")
    assert make_filter(_cfg('host.filter="tests.sample_plugins:HostPassThrough"'),
                       "host") is not None
    assert make_filter(_cfg(), "force_dsp") is None  # "none": no filter at all


def test_the_cli_says_a_bad_law_in_one_line_and_exits_2(tmp_path):
    r = run_rig("run", "--clock", "inline", "--out", str(tmp_path), "--set",
                'servo.law="nosuch.pkg:Law"', timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "error: rig run: servo.law = 'nosuch.pkg:Law': no module named 'nosuch' on this machine's "
        "Python path"]


def test_declared_params_and_telemetry_reach_the_law_and_the_log():
    cfg = _cfg(_law("GainLaw"), "servo.law_params.gain=3", "servo.law_params.limits=[1, 2.5]",
               "run.duration_s=0.2")
    rig = InlineRig(cfg)
    assert rig.servo.core.law.setup.params.limits == [1.0, 2.5]
    messages: dict = {}
    rig.sink = lambda topic, t, msg: messages.setdefault(topic, []).append((t, msg))
    rig.run()
    law = np.concatenate([m for _, m in messages["/servo/law"]])
    assert law.dtype.names == ("k", "t_ns", "gain") and np.all(law["gain"] == 3.0)
    tick = np.concatenate([m for _, m in messages["/servo/tick"]])
    assert np.all(tick["xi_hat"] == 0.5)  # an estimate column, filled by name
    assert np.all(tick["beta1"] == 0.0)   # one it does not report


@pytest.mark.slow
def test_the_built_in_law_and_filters_reached_by_import_path_give_the_default_run():
    default, _ = run_inline(_cfg(SHORT), None)
    copy, _ = run_inline(_cfg(SHORT, _law("CompleteTaskCopy"),
                              'host.filter="tests.sample_plugins:VariableSlidingAverageCopy"'),
                         None)
    assert channels_equal(default, copy) == []
    mode3 = CONFIG_DIR / "modes" / "mode3.toml"
    block, _ = run_inline(_cfg(SHORT, files=(mode3,)), None)
    block_copy, _ = run_inline(_cfg(
        SHORT, 'force_dsp.filter="tests.sample_plugins:BlockAverageCopy"', files=(mode3,)),
        None)
    assert channels_equal(block, block_copy) == []


@pytest.mark.slow
def test_the_example_law_and_filter_give_identical_virtual_and_inline_logs():
    before = _rig_segments()
    cfg = load_config([EXAMPLE], [SHORT])
    virtual, _ = run_processes(cfg, None)
    inline, _ = run_inline(cfg, None)
    assert channels_equal(virtual, inline) == []
    assert _rig_segments() == before
    tick = _joined(inline, "/servo/tick")
    law = _joined(inline, "/servo/law")
    assert law["k"].tolist() == tick["k"].tolist()  # its telemetry, every tick
    assert set(law) == {"k", "t_ns", "f_cmd_n", "force_integral", "e_t"}
    assert not tick["fault"].any()
    assert 40.0 < np.max(tick["f_n"]) < 60.0  # it pressed, with a bounded force
    # the low-pass ran: its window is the moving average of the same delay, 2 rate tau + 1
    assert np.all(_joined(inline, "/host/force_field")["window"] == 33)


@pytest.mark.slow
def test_the_example_runs_under_the_wall_clock():
    # the task squeezed as in tests/test_wall.py, stopped after its first contact
    cfg = load_config([EXAMPLE], ["run.clock=wall", "task.speed=high",
                                  "task.wall.high_speed_time_scale=0.25", "run.duration_s=1.5"])
    before = _rig_segments()
    messages, facts = run_processes(cfg, None)
    assert _rig_segments() == before
    tick = _joined(messages, "/servo/tick")
    n = round(1.5 / cfg.servo.period_s)
    assert tick["k"].tolist() == list(range(n))
    assert _joined(messages, "/servo/law")["k"].tolist() == list(range(n))
    assert FAULT_LAW not in tick["fault"]
    assert set(facts["lateness_s"]) == {"plant", "force_dsp", "host", "servo_dsp"}


def _run_failing(name: str) -> tuple[InlineRig, dict]:
    rig = InlineRig(_cfg(_law(name), "run.duration_s=1.2"))
    messages: dict = {}
    rig.sink = lambda topic, t, msg: messages.setdefault(topic, []).append((t, msg))
    rig.run()
    return rig, messages


def _assert_safe_stop(tick, events: list, at_s: float = 1.0) -> None:
    stopped = tick["t_ns"] >= round(at_s * 1e9)
    assert np.all(tick["fault"][stopped] == FAULT_LAW) and not tick["fault"][~stopped].any()
    assert np.all(tick["law"][stopped] == STOPPED)
    assert np.all(tick["tau1"][stopped] == 0.0) and np.all(tick["tau2"][stopped] == 0.0)
    assert events[-1]["detail"] == f"stopped ({FAULT_NAMES[FAULT_LAW]})"


@pytest.mark.parametrize("name,what", [
    ("RaisesLaw", "raised ZeroDivisionError: float division by zero"),
    ("WrongShapeLaw", "returned a torque of shape (3,) float64, not a (2,) float64 array"),
    ("ListTorqueLaw", "returned a torque of type list, not a (2,) float64 array"),
    ("ReturnsNoneLaw", "returned NoneType, not a LawOutput"),
    ("TextTelemetryLaw", "returned an output the servo cannot use (ValueError: could not "
                         "convert string to float: 'high')"),
])
def test_a_law_that_raises_or_returns_the_wrong_shape_trips_the_safe_stop(name, what):
    rig, messages = _run_failing(name)
    core = rig.servo.core
    assert core.fault == FAULT_LAW
    assert core.fault_detail == (f"control law error: tests.sample_plugins:{name} {what} "
                                 "at t = 1.000 s")
    tick = np.concatenate([m for _, m in messages["/servo/tick"]])
    _assert_safe_stop(tick, [m for _, m in messages["/servo/events"]])


@pytest.mark.slow
def test_a_non_finite_torque_trips_the_safe_stop_in_the_virtual_rig(tmp_path):
    before = _rig_segments()
    for name in ("virtual", "inline"):
        (tmp_path / name).mkdir()
    cfg = load_config(overrides=[_law("NonFiniteLaw"), "run.duration_s=1.5"])
    detail = ("control law error: tests.sample_plugins:NonFiniteLaw returned a non-finite "
              "torque (nan, 1.0) at t = 1.000 s")
    with pytest.raises(RigFaultError, match=f"servo_dsp safe stop: {re.escape(detail)}"):
        run_processes(cfg, tmp_path / "virtual")
    assert _rig_segments() == before
    virtual = read_channels(tmp_path / "virtual" / "run.mcap")
    events = [m for _, m in virtual["/servo/events"]]
    _assert_safe_stop(_joined(virtual, "/servo/tick"), events)
    # the fault event says which law and what it did, and the log is the inline one
    assert [e["detail"] for e in events if e["kind"] == "fault"] == [
        f"safe stop, zero torque: {detail}"]
    with pytest.raises(RigFaultError, match=re.escape(detail)):
        run_inline(cfg, tmp_path / "inline")
    inline = read_channels(tmp_path / "inline" / "run.mcap")
    for topic in ("/servo/tick", "/servo/events", "/plant/truth"):
        assert virtual[topic] == inline[topic]
