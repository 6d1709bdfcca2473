"""Malformed input as a user meets it (issue 6): every case below is one line on stderr
that names the problem (the key, flag or file), exit status 2 and never a traceback, and it
is refused before anything starts: no rig process, no benchmark, no output folder. Most
cases run in-process through rig.cli.main (fast); a few run end to end as the `rig`
command. tests/test_cli.py and tests/test_config.py hold the older cases; none is
repeated here."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

import rig.impact
import rig.inline
import rig.latency
import rig.launcher
from rig import cli
from tests.conftest import run_rig

# Files a case can hand to --config (or RUN), by name: "{name}" in a case's argv.
FILES: dict[str, bytes] = {
    "toml_missing_value": b"[plant.arm]\np1 = \n",
    "toml_unterminated": b'[task]\nkind = "wall\n',
    "toml_duplicate_key": b"plant.arm.p1 = 1\nplant.arm.p1 = 2\n",
    "toml_duplicate_table": b"[servo]\nperiod_s = 0.004\n[servo]\ncompute_time_s = 0.001\n",
    "toml_units": b"[servo]\nperiod_s = 4ms\n",
    "toml_bad_escape": b'[task]\nkind = "wall\\q"\n',
    "not_utf8": b"\xff\xfe[servo]\n",
    "unknown_top": b"bogus = 1\n",
    "unknown_table": b"[plant.motors]\ntorque_limit = [1.0, 2.0]\n",
    "string_for_number": b'[servo]\nperiod_s = "fast"\n',
    "list_for_scalar": b"[servo]\nperiod_s = [0.004]\n",
    "table_for_value": b"[servo]\nperiod_s = {a = 1}\n",
    "bool_for_int": b"[task]\ncycles = true\n",
    "string_for_list": b'[task.wall]\nsegment_times_s = "2,2,4,2,2"\n',
    "list_item_type": b'[servo]\nfv = [20.0, "x"]\n',
    "zeta_out_of_range": b"[plant.wall]\nzeta_m = 0.2\n",
    "inject_malformed": b'[inject]\nevents = ["host:delay=2"]\n',
    "not_mcap": b"not a run log\n",
}

ZEROS = "[" + ",".join(["[0,0,0,0,0,0]"] * 6) + "]"
CYL = ["--set", "plant.contact.surface=cylinder", "--set", "task.kind=cylinder"]


def case(name: str, *argv: str, needles: tuple[str, ...]) -> object:
    return pytest.param(list(argv), needles, id=name)


CASES = [
    # TOML syntax errors (test_config has the unclosed table header)
    case("toml-missing-value", "run", "--config", "{toml_missing_value}",
         needles=("TOML syntax error", "line 2")),
    case("toml-unterminated-string", "run", "--config", "{toml_unterminated}",
         needles=("TOML syntax error", "line 2")),
    case("toml-duplicate-key", "run", "--config", "{toml_duplicate_key}",
         needles=("TOML syntax error", "overwrite")),
    case("toml-duplicate-table", "run", "--config", "{toml_duplicate_table}",
         needles=("TOML syntax error", "twice")),
    case("toml-units-in-a-number", "bench", "modes", "--config", "{toml_units}",
         needles=("TOML syntax error",)),
    case("toml-bad-escape", "impact", "--config", "{toml_bad_escape}",
         needles=("TOML syntax error",)),
    case("config-not-utf8", "run", "--config", "{not_utf8}", needles=("not UTF-8",)),
    case("config-is-a-directory", "run", "--config", "{dir}", needles=("is a directory",)),
    case("set-malformed-key", "run", "--set", "servo..period_s=1",
         needles=("--set servo..period_s=1", "malformed key")),
    # unknown keys
    case("unknown-top-level-key", "run", "--config", "{unknown_top}",
         needles=("bogus: unknown key",)),
    case("unknown-nested-table", "run", "--config", "{unknown_table}",
         needles=("plant.motors: unknown key",)),
    case("set-unknown-deep-key", "run", "--set", "servo.nosuch.deeper=1",
         needles=("--set servo.nosuch: unknown key",)),
    case("set-unknown-top-key-bench", "bench", "transition", "--set", "nosuch=1",
         needles=("--set nosuch: unknown key",)),
    case("set-key-under-a-value", "run", "--set", "servo.period_s.x=1",
         needles=("servo.period_s: expected a number, got table",)),
    # wrong types
    case("string-for-number", "run", "--config", "{string_for_number}",
         needles=("servo.period_s: expected a number, got string 'fast'",)),
    case("list-for-scalar", "run", "--config", "{list_for_scalar}",
         needles=("servo.period_s: expected a number, got list",)),
    case("table-for-value", "run", "--config", "{table_for_value}",
         needles=("servo.period_s: expected a number, got table",)),
    case("bool-for-int", "run", "--config", "{bool_for_int}",
         needles=("task.cycles: expected an integer, got boolean",)),
    case("float-for-int", "run", "--set", "task.cycles=1.5",
         needles=("task.cycles: expected an integer, got number 1.5",)),
    case("word-for-bool", "run", "--set", "plant.tool.running=yes",
         needles=("plant.tool.running: expected a boolean, got string 'yes'",)),
    case("string-for-list", "run", "--config", "{string_for_list}",
         needles=("task.wall.segment_times_s: expected a list",)),
    case("wrong-item-type", "run", "--config", "{list_item_type}",
         needles=("servo.fv[1]: expected a number",)),
    case("matrix-wrong-shape", "run", "--set", "plant.sensor.calibration=[[1,2],[3,4]]",
         needles=("plant.sensor.calibration: expected 6 items, got 2",)),
    case("value-for-table", "run", "--set", "servo=1",
         needles=("servo: expected a table, got integer",)),
    case("inline-table-wrong-type", "run", "--set", 'servo={period_s="x"}',
         needles=("servo.period_s: expected a number",)),
    case("bad-choice-in-list", "impact", "--set", 'impact.elbows=["left"]',
         needles=("impact.elbows", "'left' is not one of down, up")),
    case("number-too-large", "run", "--set", "plant.arm.p1=1" + "0" * 400,
         needles=("plant.arm.p1", "too large")),
    # impossible values
    case("negative-period", "run", "--set", "servo.period_s=-0.004",
         needles=("servo.period_s: must be >= 0.0001",)),
    case("zeta-out-of-range", "run", "--config", "{zeta_out_of_range}",
         needles=("plant.wall.zeta_m: must be <= 0.05",)),
    case("nan-via-set", "run", "--set", "servo.period_s=nan",
         needles=("servo.period_s: must be finite, got nan",)),
    case("inf-via-set", "run", "--set", "plant.contact.stiffness=inf",
         needles=("plant.contact.stiffness: must be finite, got inf",)),
    case("servo-compute-not-under-period", "run", "--set", "servo.compute_time_s=0.004",
         needles=("servo.compute_time_s (0.004 s) must be shorter than servo.period_s",)),
    case("period-off-the-plant-step", "run", "--set", "servo.period_s=0.00405",
         needles=("servo.period_s (0.00405 s)", "plant.integration.step_s")),
    case("poll-does-not-divide-period", "run", "--set", "host.poll_period_s=0.003",
         needles=("host.poll_period_s (0.003 s)",)),
    case("force-dsp-compute-over-sample-period", "run", "--set",
         "force_dsp.compute_time_s=0.001",
         needles=("force_dsp.compute_time_s (0.001 s)", "force sampling period")),
    case("force-dsp-compute-over-servo-tick-mode-1", "run", "--mode", "1", "--set",
         "force_dsp.compute_time_s=0.005",
         needles=("force_dsp.compute_time_s (0.005 s)", "force_dsp.sync_with_servo")),
    case("block-too-long-for-the-rate", "run", "--mode", "3", "--force-rate", "250",
         "--set", "force_dsp.block_length=1024",
         needles=("first force record", "a block of 1024", "approach")),
    case("force-rate-too-low-for-the-bias", "run", "--mode", "2", "--force-rate", "10",
         needles=("first force record", "force_dsp.bias_samples 32")),
    case("plant-step-overflows-analog-ring", "run", "--set",
         "plant.integration.step_s=1e-6",
         needles=("plant.integration.step_s", "analog-line ring")),
    case("wall-chunk-off-the-plant-step", "run", "--clock", "wall", "--set",
         "wall.plant_chunk_s=1.5e-4", needles=("wall.plant_chunk_s (0.00015 s)",)),
    case("watchdog-zero", "run", "--set", "run.watchdog_s=0",
         needles=("run.watchdog_s: must be > 0.0, got 0.0",)),
    case("negative-duration", "run", "--set", "run.duration_s=-1",
         needles=("run.duration_s: must be >= 0.0",)),
    case("joint-limits-inverted", "run", "--set",
         "servo.joint_limits_rad=[[3.0,-3.0],[-2.9,2.9]]",
         needles=("servo.joint_limits_rad[0]", "lower limit 3.0")),
    case("singular-calibration", "run", "--set", f"plant.sensor.calibration={ZEROS}",
         needles=("plant.sensor.calibration", "singular")),
    case("contact-segment-under-two-ticks", "run", "--set",
         "task.wall.segment_times_s=[2.0,2.0,0.004,2.0,2.0]",
         needles=("task.wall.segment_times_s[2]", "two servo periods")),
    case("empty-speed-list", "impact", "--sweep", "--set", "impact.speeds_mps=[]",
         needles=("impact.speeds_mps: must not be empty",)),
    case("zero-speed-in-list", "impact", "--sweep", "--set", "impact.speeds_mps=[0.0]",
         needles=("impact.speeds_mps: must be > 0.0",)),
    case("unknown-choice", "run", "--set", "task.speed=warp",
         needles=("task.speed: 'warp' is not one of high, low",)),
    case("cylinder-task-on-the-wall", "run", "--set", "task.kind=cylinder",
         needles=("task.kind", "plant.contact.surface")),
    case("cycles-over-the-range", "run", "--cycles", "2000",
         needles=("--cycles 2000: task.cycles: must be <= 1000",)),
    case("seed-over-the-range", "run", "--seed", "9" * 25, needles=("--seed 999", "run.seed")),
    case("inject-events-malformed", "run", "--config", "{inject_malformed}",
         needles=("inject.events", "'host:delay=2'", "PROCESS:ACTION@T")),
    case("inject-events-not-a-list", "run", "--set", 'inject.events="plant:kill@1"',
         needles=("inject.events: expected a list",)),
    case("inject-events-after-the-end", "run", "--set", 'inject.events=["plant:kill@99"]',
         needles=("inject.events", "'plant:kill@99'", "after the run ends")),
    # unreachable or infeasible trajectories
    case("wall-beyond-reach", "run", "--set", "plant.wall.d_believed_m=0.9",
         needles=("leaves the workspace", "plant.wall.d_believed_m")),
    case("cylinder-around-the-base", "run", *CYL, "--set", "plant.cylinder.center_m=[0.05,0.0]",
         needles=("plant.cylinder", "encloses the arm's base")),
    case("cylinder-inside-the-inner-reach", "run", *CYL, "--set",
         "plant.cylinder.center_m=[0.04,0.0]", "--set", "plant.cylinder.radius_m=0.01",
         needles=("leaves the workspace", "0.06 to 0.66 m", "plant.cylinder.center_m")),
    case("torque-limit-too-low-high-speed", "run", "--speed", "high", "--set",
         "plant.motor.torque_limit=[20.0,5.0]",
         needles=("joint 2", "plant.motor.torque_limit[1]")),
    case("free-motion-target-past-joint-limit", "run", "--experiment", "free-motion-1",
         "--set", "task.free1.target_rad=[1.0,3.5]",
         needles=("task.free1.target_rad[1] = 3.5", "servo.joint_limits_rad[1]")),
    case("contact-task-past-joint-limit", "run", "--set",
         "servo.joint_limits_rad=[[-3.0, 3.0], [-1.0, 2.9]]",
         needles=("joint 2's limit switch", "servo.joint_limits_rad[1]")),
    case("free-motion-circle-beyond-reach", "run", "--experiment", "free-motion-2", "--set",
         "task.free2.radius_m=0.9", needles=("leaves the workspace", "task.free2.center_m")),
    case("free-motion-circle-too-fast", "run", "--experiment", "free-motion-2", "--set",
         "task.free2.period_s=0.1",
         needles=("joint speed limit", "plant.motor.speed_limit_rev_s")),
    case("home-out-of-reach", "run", "--set", "task.home_m=[2.0,0.0]",
         needles=("task.home_m", "outside the arm's reach")),
    # bad flags: rig run
    case("run-mode-7", "run", "--mode", "7", needles=("--mode", "'7'", "valid: 1, 2, 3, 4, 5")),
    case("run-mode-x", "run", "--mode", "x", needles=("--mode", "'x'", "valid: 1, 2, 3, 4, 5")),
    case("run-experiment-nope", "run", "--experiment", "nope",
         needles=("unknown experiment 'nope'", *cli.experiments())),
    case("run-experiment-path", "run", "--experiment", "../rig",
         needles=("unknown experiment '../rig'",)),
    case("run-zeta-negative", "run", "--zeta", "-1", needles=("--zeta", "got -1")),
    case("run-force-huge", "run", "--force", "1e9", needles=("--force", "got 1e9")),
    case("run-cycles-zero", "run", "--cycles", "0", needles=("--cycles", "must be > 0")),
    case("run-seed-negative", "run", "--seed", "-3", needles=("--seed", "must be >= 0")),
    case("run-force-rate-zero", "run", "--force-rate", "0", needles=("--force-rate", "got 0")),
    case("run-force-rate-word", "run", "--force-rate", "abc",
         needles=("--force-rate", "'abc'")),
    case("run-control-unknown", "run", "--control", "sideways",
         needles=("--control", "'sideways'")),
    case("run-clock-unknown", "run", "--clock", "sundial", needles=("--clock", "'sundial'")),
    case("inject-no-action", "run", "--inject", "plant",
         needles=("--inject 'plant'", "PROCESS:ACTION@T")),
    case("inject-unknown-process", "run", "--inject", "pump:kill@1",
         needles=("unknown process 'pump'", "servo_dsp")),
    case("inject-unknown-action", "run", "--inject", "plant:explode@1",
         needles=("unknown action 'explode'",)),
    case("inject-negative-time", "run", "--inject", "plant:kill@-1",
         needles=("--inject 'plant:kill@-1'", "T must be >= 0")),
    case("inject-time-not-a-number", "run", "--inject", "plant:kill@soon",
         needles=("T must be a number", "'soon'")),
    case("inject-delay-without-seconds", "run", "--inject", "host:delay@1",
         needles=("delay needs SECONDS",)),
    case("inject-value-on-kill", "run", "--inject", "plant:kill=3@1",
         needles=("kill takes no value",)),
    case("inject-flood-under-the-wall-clock", "run", "--clock", "wall", "--inject",
         "plant:flood@1", needles=("'plant:flood@1'", "needs the virtual clock")),
    case("inject-after-the-end", "run", "--inject", "plant:kill@1e9",
         needles=("--inject 'plant:kill@1e9'", "after the run ends")),
    case("run-out-under-a-file", "run", "--out", "{file_parent}/out",
         needles=("--out", "cannot create the folder")),
    case("run-unknown-flag", "run", "--bogus", needles=("unrecognized arguments: --bogus",)),
    case("run-config-without-file", "run", "--config", needles=("--config", "expected one")),
    # bad flags: rig bench
    case("bench-contacts-zero", "bench", "modes", "--contacts", "0",
         needles=("--contacts", "must be > 0")),
    case("bench-force-rates-word", "bench", "modes", "--force-rates", "1,abc",
         needles=("--force-rates", "'abc'")),
    case("bench-force-rates-empty", "bench", "modes", "--force-rates", ",",
         needles=("--force-rates", "expected rates")),
    case("bench-force-rates-zero", "bench", "modes", "--force-rates", "0,100",
         needles=("--force-rates", "1..20000 Hz, got 0")),
    case("bench-seed-negative", "bench", "transition", "--seed", "-1", needles=("--seed",)),
    case("bench-clock-unknown", "bench", "transition", "--clock", "x", needles=("--clock",)),
    case("bench-kind-unknown", "bench", "nope", needles=("invalid choice: 'nope'",)),
    case("bench-kind-missing", "bench", needles=("required: bench",)),
    case("bench-infeasible-plan", "bench", "modes", "--set",
         "plant.motor.torque_limit=[20.0,5.0]",
         needles=("rig bench modes: mode 1", "plant.motor.torque_limit[1]")),
    case("bench-rate-too-fast-for-dsp", "bench", "modes", "--force-rates", "5000", "--set",
         "force_dsp.compute_time_s=0.0003",
         needles=("mode 2 at 5000 Hz", "force_dsp.compute_time_s")),
    case("bench-out-under-a-file", "bench", "modes", "--out", "{file_parent}/out",
         needles=("--out", "cannot create the folder")),
    # bad flags: rig report, latency, impact, no command
    case("report-nonexistent", "report", "/nonexistent", needles=("/nonexistent", "run.mcap")),
    case("report-not-a-log", "report", "{not_mcap}", needles=("not a readable run log",)),
    case("latency-round-trips-zero", "latency", "--round-trips", "0",
         needles=("--round-trips", "must be > 0")),
    case("latency-records-negative", "latency", "--throughput-records", "-5",
         needles=("--throughput-records",)),
    case("latency-rig-seconds-huge", "latency", "--rig-seconds", "500",
         needles=("--rig-seconds", "got 500")),
    case("impact-angle-nan", "impact", "--angle", "nan", needles=("--angle", "got nan")),
    case("no-command", needles=("required: command",)),
]


@pytest.fixture(autouse=True)
def nothing_starts(monkeypatch):
    """A malformed input is refused before any rig, benchmark or impact study starts."""

    def started(*_args, **_kwargs):
        raise AssertionError("a malformed input started a run")

    monkeypatch.setattr(rig.launcher, "run_processes", started)
    monkeypatch.setattr(rig.inline, "run_inline", started)
    monkeypatch.setattr(rig.latency, "run_latency", started)
    monkeypatch.setattr(rig.impact, "run_impact", started)
    monkeypatch.setattr(rig.impact, "sweep", started)


def _materialise(argv: list[str], tmp_path: Path) -> tuple[list[str], list[str]]:
    """argv with its "{name}" placeholders made real; the paths, which the line must name."""
    (tmp_path / "dir").mkdir()
    (tmp_path / "file_parent").write_text("a file, not a folder\n")
    paths = []
    out = []
    for a in argv:
        if a.startswith("{") and "}" in a:
            name, rest = a[1:].split("}", 1)
            p = tmp_path / name
            if name in FILES:
                p = tmp_path / f"{name}.toml"
                p.write_bytes(FILES[name])
            paths.append(str(p))
            a = str(p) + rest
        out.append(a)
    return out, paths


def _shm_of_this_process() -> list[str]:
    prefix = f"rig{os.getpid()}_"
    return [n for n in os.listdir("/dev/shm") if n.startswith(prefix)]


def test_there_are_enough_distinct_cases():
    ids = [p.id for p in CASES]
    assert len(ids) == len(set(ids)) and len(ids) >= 30


@pytest.mark.parametrize("argv,needles", CASES)
def test_malformed_input_is_one_line_and_exit_2(argv, needles, tmp_path, capsys):
    argv, paths = _materialise(argv, tmp_path)
    out = tmp_path / "out"
    if argv[:1] == ["run"] or argv[:2] in (["bench", "modes"], ["bench", "transition"]):
        if "--out" not in argv:
            argv += ["--out", str(out)]
    rc = cli.main(argv)
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert rc == 2, cap.err
    assert len(lines) == 1, cap.err
    assert lines[0].startswith("error: ") and "Traceback" not in cap.err
    for needle in (*needles, *paths):
        assert needle in lines[0], f"{needle!r} not in {lines[0]!r}"
    assert cap.out == ""
    assert not out.exists(), "an output folder was made for a malformed input"
    assert not _shm_of_this_process()


@pytest.mark.parametrize("args,needle", [
    # would crash the force DSP process with a traceback if it got that far
    (["run", "--set", "plant.integration.step_s=1e-6"], "analog-line ring"),
    (["run", "--config", "{not_utf8}"], "not UTF-8"),
    (["run", "--inject", "pump:kill@1"], "unknown process 'pump'"),
    (["bench", "modes", "--force-rates", "1,abc"], "--force-rates"),
    (["report", "/nonexistent"], "/nonexistent"),
])
@pytest.mark.slow
def test_end_to_end_no_traceback(args, needle, tmp_path):
    argv, _ = _materialise(args, tmp_path)
    out = tmp_path / "out"
    if argv[0] in ("run", "bench"):
        argv += ["--out", str(out)]
    r = run_rig(*argv, timeout=60)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, r.stderr
    assert len(lines) == 1 and needle in lines[0], r.stderr
    assert "Traceback" not in r.stderr and r.stdout == ""
    assert not out.exists()
