"""The Python API (rig/api.py): rig.run and rig.load give the same Run (summary, config,
channels, DataFrames), the same one-line errors as the CLI as exception types, the
benches and sweeps as DataFrames; `import rig` loads nothing heavy."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

import rig
from rig.cli import main

# the wall task at high speed, its segments a quarter as long: two 3 s cycles
SHORT = {"task.wall.high_speed_time_scale": 0.25}


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    out = tmp_path_factory.mktemp("api") / "run"
    return rig.run(clock="inline", speed="high", cycles=2, set=SHORT, out=out), out


def test_run_writes_its_files_and_keeps_the_summary(made):
    r, out = made
    assert r.path == out and (out / "run.mcap").is_file()
    assert json.loads((out / "summary.json").read_text()) == r.summary
    assert r.config.task.cycles == 2 and r.config.run.clock == "inline"
    assert r.config.task.wall.high_speed_time_scale == 0.25
    assert r.summary["clock"] == "inline" and r.summary["peak_normal_force_N"] > 0


def test_frame_flattens_batches_with_times_in_seconds(made):
    r, _ = made
    truth = r.frame("/plant/truth")
    batches = r.messages["/plant/truth"]
    assert len(truth) == sum(len(m["t_ns"]) for _, m in batches) > len(batches)
    t_ns = np.concatenate([m["t_ns"] for _, m in batches])
    assert "t_ns" not in truth and np.array_equal(truth["t_s"].to_numpy(), t_ns * 1e-9)
    assert np.all(np.diff(truth["t_s"].to_numpy()) > 0)
    assert list(truth.columns) == ["t_s", "q1", "q2", "qd1", "qd2", "f_n", "f_t", "pen"]
    assert truth["f_n"].max() == pytest.approx(r.summary["peak_normal_force_N"])
    tick = r.frame("/servo/tick")
    assert len(tick) == round(r.summary["sim_time_s"] / r.config.servo.period_s)
    # a tick without a force sample has sample_ns -1: no time, not -1 ns
    assert tick["sample_s"].isna().any() and (tick["sample_s"].dropna() >= 0).all()
    events = r.frame("/plant/events")
    assert events["kind"].iloc[0] == "touch"
    assert events["t_s"].iloc[0] == pytest.approx(r.summary["first_contact_s"])
    faults = r.frame("/rig/faults")  # a channel without messages: its columns, no rows
    assert faults.empty and list(faults.columns) == ["t_s", "process", "reason"]


def test_load_opens_the_folder_or_the_mcap_the_same_way(made):
    r, out = made
    for where in (out, out / "run.mcap"):
        back = rig.load(where)
        assert back.summary == r.summary and back.config == r.config
        assert back.frame("/servo/tick").equals(r.frame("/servo/tick"))
    # the log's channels and schemas are those a new run advertises
    assert back.channels == r.channels
    assert back.channels["/servo/tick"].schema_encoding == "protobuf"
    assert back.channels["/servo/events"].message_encoding == "json"


def test_a_log_alone_gets_its_summary_from_the_log(made, tmp_path):
    r, out = made
    (tmp_path / "run.mcap").write_bytes((out / "run.mcap").read_bytes())
    back = rig.load(tmp_path / "run.mcap")
    for key in ("peak_normal_force_N", "rebounds", "first_contact_s", "switch_s",
                "sim_time_s", "force_error_l2"):
        assert back.summary[key] == r.summary[key], key
    assert back.summary["wall_time_s"] is None


@pytest.mark.slow
def test_report_of_a_run_in_memory(tmp_path):
    r = rig.run(clock="inline", set={"run.duration_s": 4.0})
    assert r.path is None and r.mcap is None
    with pytest.raises(rig.UsageError, match="give the report's out"):
        r.report()
    written = r.report(tmp_path / "rep")
    assert [p.name for p in written][-1] == "index.html"
    assert all(p.is_file() and p.stat().st_size > 0 for p in written)


@pytest.mark.parametrize(("kwargs", "argv"), [
    ({"experiment": "nope"}, ["--experiment", "nope"]),
    ({"mode": 9}, ["--mode", "9"]),
    ({"set": {"servo.nosuch.deeper": 1}}, ["--set", "servo.nosuch.deeper=1"]),
    ({"set": ["plant.wall.zeta_m=0.2"]}, ["--set", "plant.wall.zeta_m=0.2"]),
    ({"inject": ["host:kill@99"]}, ["--inject", "host:kill@99"]),
    ({"set": {"plant.wall.d_believed_m": 0.9}}, ["--set", "plant.wall.d_believed_m=0.9"]),
])
def test_errors_are_the_clis_one_line_as_usage_error(kwargs, argv, capsys, tmp_path):
    with pytest.raises(rig.UsageError) as e:
        rig.run(clock="inline", out=tmp_path / "o", **kwargs)
    assert not (tmp_path / "o").exists()
    assert main(["run", "--clock", "inline", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    mode_word = "--mode: unknown mode '9'"  # argparse refuses it first, with its own words
    assert len(err) == 1 and (err[0] == f"error: {e.value}" or mode_word in err[0]), err
    assert "\n" not in str(e.value)


def test_a_fault_is_a_rig_fault_error(capsys, tmp_path):
    sets = {"force_dsp.safety_limit_N": 40.0, "run.duration_s": 4.0}
    with pytest.raises(rig.RigFaultError, match="force over the sensor's safety limit") as e:
        rig.run(clock="inline", set=sets)
    assert e.value.process == "servo_dsp"
    # what the run showed up to the trip: the servo's ticks end there, the read force
    # crossed the limit
    shown = e.value.run
    assert shown is not None and shown.path is None
    tick = shown.frame("/servo/tick")
    assert 3.0 < tick.t_s.iloc[-1] < 4.0
    assert shown.summary["observed_peak_normal_force_N"] > 0.8 * 40.0
    argv = [x for k, v in sets.items() for x in ("--set", f"{k}={v}")]
    assert main(["run", "--clock", "inline", "--out", str(tmp_path), *argv]) == 1
    assert capsys.readouterr().err.strip() == f"error: rig run: {e.value}"


def test_load_refuses_what_is_not_a_run(tmp_path):
    with pytest.raises(rig.UsageError, match="no run.mcap there"):
        rig.load(tmp_path)
    (tmp_path / "run.mcap").write_bytes(b"not a run log\n")
    with pytest.raises(rig.UsageError, match="not a readable run log"):
        rig.load(tmp_path)


def test_frame_without_pandas_names_the_extra(made, monkeypatch):
    r, _ = made
    monkeypatch.setitem(sys.modules, "pandas", None)  # `import pandas` fails
    with pytest.raises(rig.UsageError, match=r"analysis extra.*\[analysis\]"):
        r.frame("/servo/tick")
    with pytest.raises(rig.UsageError, match="no channel '/nope'"):
        monkeypatch.undo()
        r.frame("/nope")


def test_import_rig_loads_nothing_heavy():
    code = ("import sys, rig; heavy = {'numpy', 'pandas', 'numba', 'matplotlib', 'mcap'};"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in heavy or "
            "m.startswith('rig.')))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=60, check=True)
    assert r.stdout.strip() == "[]"
    assert {"run", "load", "Run", "sweep", "bench_modes"} <= set(dir(rig))


@pytest.mark.slow
def test_sweep_and_bench_give_dataframes(tmp_path):
    spec = tmp_path / "tiny.toml"
    spec.write_text('[base]\nclock = "inline"\nrun.duration_s = 4.0\n[axes]\nmode = [1, 5]\n')
    table = rig.sweep(spec, tmp_path / "sw", workers=1)
    assert list(table["mode"]) == [1, 5] and set(table["status"]) == {"done"}
    assert (table["first_contact_s"] > 3.0).all()
    from rig import sweep  # still the module, whose functions the CLI uses

    assert sweep.load_spec(spec).axis_names == ["mode"]
    rows = rig.bench_modes(contacts=1, clock="inline")
    assert list(rows["mode"]) == [1, 2, 3, 4, 5]
    assert "switching_delay_s.p50" in rows.columns or "switching_delay_s" in rows.columns
