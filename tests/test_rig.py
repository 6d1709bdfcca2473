"""The complete task on the inline rig: calibration against the thesis's transition study,
force regulation, the five modes' delays, the log and summary contracts, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rig import protolog
from shared.config import RigConfig
from shared.telemetry import BY_TOPIC
from tests.conftest import run_rig
from tests.rigrun import run

DESIGN_KEYS = (
    "experiment", "mode", "control", "clock", "zeta_m", "seed", "sim_time_s", "wall_time_s",
    "realtime_factor", "first_contact_s", "switch_s", "switching_delay_s", "sample_delay_s",
    "filter_delay_s", "peak_normal_force_N", "rebounds", "force_rise_time_s",
    "force_overshoot_pct", "force_error_l2", "force_error_rms_N", "normal_error_rms_m",
    "tangential_error_rms_m", "xi_true", "xi_hat_final", "beta_hat_final", "noise_30_40Hz_N",
    "deadline_misses", "lost_records", "faults",
)


def cycles_as_read(*overrides: str) -> tuple[dict, RigConfig]:
    """(summary, config) of a three-cycle wall-transition run, as the servo read it: a run
    the force interlock stops gives its summary up to the safe stop (the bench's row)."""
    s, _, cfg = run("wall-transition", None, "task.cycles=3", *overrides, until_safe_stop=True)
    return s, cfg


@pytest.mark.slow
@pytest.mark.parametrize("control", ["transition", "direct"])
def test_transition_study_without_uncertainty(control):
    """zeta = 0: both controls peak inside 45-80 N as read and never rebound (the thesis:
    about 56 N with transition control, 62-74 N with direct switch, no rebound)."""
    s, _ = cycles_as_read("plant.wall.zeta_m=0.0", f'servo.control="{control}"')
    assert 45.0 <= s["observed_peak_normal_force_N"] <= 80.0
    assert s["observed_rebounds"] == 0 and s["rebounds"] == 0


@pytest.mark.slow
@pytest.mark.parametrize("speed", ["low", "high"])
def test_transition_control_beats_direct_switch_at_5mm(speed):
    """zeta = 5 mm over the thesis's three cycles, as read: the direct switch peaks at least
    twice as high and rebounds at least three times; transition control rebounds at most
    once a landing, never at low speed, and switches on the impact (the direct switch never
    does)."""
    t, _ = cycles_as_read("plant.wall.zeta_m=0.005", f'task.speed="{speed}"')
    d, _ = cycles_as_read("plant.wall.zeta_m=0.005", f'task.speed="{speed}"',
                          'servo.control="direct"')
    assert d["observed_peak_normal_force_N"] >= 2.0 * t["observed_peak_normal_force_N"]
    assert d["observed_rebounds"] >= 3
    assert max(t["observed_rebounds_per_cycle"]) <= (0 if speed == "low" else 1)
    assert t["switching_delay_s"] is not None and d["switch_s"] is None


@pytest.mark.slow
def test_the_direct_switchs_adaptation_drifts_in_contact_and_its_landings_worsen():
    """The direct switch ignores contact, so its unconstrained adaptive law runs while the
    wall holds the tip (from the early touch to A, and from B until the plan leaves the
    true wall): the wall's reaction is a torque its regressor does not model, and the
    adaptation integrates it into beta_hat (parameter drift). The estimates carry into the
    next cycle, whose landing is worse, until the force interlock stops it. Held at beta0
    (computed torque) nothing drifts and every cycle lands alike; transition control, whose
    adaptive law meets the wall only while the plan leaves it, drifts a tenth as much."""
    def three(*sets: str) -> dict:
        s, cfg = cycles_as_read("plant.wall.zeta_m=0.005", *sets)
        s = {**s}  # the run is cached for the session: not its summary to change
        s["drift"] = max(abs(b - b0) / b0 for b, b0 in
                         zip(s["beta_hat_final"], cfg.servo.beta0, strict=True))
        return s

    adaptive = three('servo.control="direct"')
    held = three('servo.control="direct"', 'servo.motion_law="computed-torque"')
    transition = three()
    assert adaptive["drift"] > 1.0 and held["drift"] == 0.0
    assert transition["drift"] < 0.1 * adaptive["drift"]
    peaks = adaptive["observed_peak_per_cycle_N"]
    assert len(peaks) >= 2 and peaks[-1] > 1.5 * peaks[0]
    assert adaptive["observed_rebounds_per_cycle"][-1] > adaptive["observed_rebounds_per_cycle"][0]
    flat = held["observed_peak_per_cycle_N"]
    assert len(flat) == 3 and max(flat) < 1.05 * min(flat)
    assert max(transition["observed_rebounds_per_cycle"]) == 0
    ratio = adaptive["observed_peak_normal_force_N"] / transition["observed_peak_normal_force_N"]
    assert ratio > 2.0


@pytest.mark.parametrize("force", [20.0, 40.0])
def test_wall_following_regulates_the_normal_force(force):
    s, _, _ = run("wall-following", None, f"task.force_N={force}")
    assert s["force_error_rms_N"] < 0.05 * force
    assert s["rebounds"] == 0


@pytest.mark.parametrize("mode", [1, 2, 3, 4, 5])
def test_each_mode_runs_with_delays_where_its_mechanics_put_them(mode):
    s, tel, cfg = run(None, mode)
    lo, hi = s["expected"]["sample_delay_s"]
    d = s["sample_delay_s"]
    assert lo - 1e-9 <= d["min"] <= d["max"] <= hi + 1e-9
    assert s["switching_delay_s"] >= s["expected"]["switching_delay_s"][0] - 1e-9
    if mode == 1:
        assert d["min"] == pytest.approx(cfg.servo.period_s + cfg.servo.compute_time_s)
    if mode == 3:
        assert s["filter_delay_s"] == pytest.approx(7 / 2 / 2000.0)


def test_mode_3_block_average_kills_the_30_40hz_alias_that_mode_2_passes():
    m2, _, _ = run(None, 2)
    m3, _, _ = run(None, 3)
    assert m3["noise_30_40Hz_N"] < 0.2 * m2["noise_30_40Hz_N"]


@pytest.mark.slow
def test_rig_run_writes_a_readable_log_and_the_summary_contract(tmp_path):
    from mcap.reader import make_reader

    r = run_rig("run", "--out", str(tmp_path), "--json", timeout=180)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    for key in DESIGN_KEYS:
        assert key in s, key
    assert s["mode"] == 5 and s["control"] == "transition" and s["zeta_m"] == 0.005
    assert s["clock"] == "virtual"
    # each process's peak RSS (pages shared by fork are counted in every process)
    assert all(0 < v < 400 for v in s["peak_rss_mb"].values()), s["peak_rss_mb"]
    assert (tmp_path / "run.mcap").stat().st_size < 20e6
    assert json.loads((tmp_path / "summary.json").read_text()) == s
    with open(tmp_path / "run.mcap", "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        topics = {c.topic for c in summary.channels.values()}
        assert {"/plant/truth", "/servo/tick", "/force_dsp/records", "/host/force_field"} <= topics
        encodings = {}
        for ch in summary.channels.values():
            schema = summary.schemas[ch.schema_id]
            encodings[ch.topic] = (schema.encoding, ch.message_encoding)
            if schema.encoding == "jsonschema":
                assert ch.message_encoding == "json" and json.loads(schema.data)["properties"]
            else:  # a FileDescriptorSet naming every field of the channel
                assert (schema.encoding, ch.message_encoding) == ("protobuf", "protobuf")
                lay = protolog.layout_of_schema(schema.data, schema.name)
                assert [f[0] for f in lay.fields] == list(BY_TOPIC[ch.topic].fields)
        assert encodings["/plant/truth"] == ("protobuf", "protobuf")
        assert encodings["/servo/events"] == ("jsonschema", "json")
        n = 0
        checked = set()
        for schema, ch, msg in reader.iter_messages():
            n += 1
            if ch.message_encoding == "protobuf" and ch.topic not in checked:
                # the protobuf library itself (what Foxglove's decoder follows) reads the
                # message as the rig's own decoder does
                checked.add(ch.topic)
                ours = protolog.decode(protolog.layout_of_schema(schema.data, schema.name),
                                       msg.data)
                theirs = _protobuf_class(schema.data, schema.name).FromString(msg.data)
                for name, values in ours.items():
                    np.testing.assert_array_equal(np.asarray(getattr(theirs, name)), values)
                assert ours[next(iter(ours))].size > 1
    assert n > 100 and len(checked) == 4


def _protobuf_class(data: bytes, name: str):  # noqa: ANN202
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    pool = descriptor_pool.DescriptorPool()
    for f in descriptor_pb2.FileDescriptorSet.FromString(data).file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


@pytest.mark.slow
def test_same_seed_same_run_other_seed_other_noise():
    a, ta, _ = run(None, None, "task.cycles=1", "run.seed=3")
    b, tb, _ = run(None, None, "task.cycles=1", "run.seed=3", "plant.sensor.tip_offset_m=0.1")
    c, tc, _ = run(None, None, "task.cycles=1", "run.seed=4")
    np.testing.assert_array_equal(ta["/servo/tick"]["tau1"], tb["/servo/tick"]["tau1"])
    assert not np.array_equal(ta["/servo/tick"]["f_n"], tc["/servo/tick"]["f_n"])


@pytest.mark.parametrize("args,needle", [
    (["run", "--experiment", "nope"], "valid: cylinder-following"),
    (["run", "--mode", "6"], "valid: 1, 2, 3, 4, 5"),
    (["run", "--set", "task.home_m=[0.9, 0.0]"], "outside the arm's reach"),
    (["run", "--set", "task.wall.contact_centre_m=0.5"], "leaves the workspace"),
    (["run", "--set", "plant.motor.torque_limit=[245.0, 0.5]"], "over its limit"),
    (["run", "--set", "task.free2.radius_m=0.4", "--experiment", "free-motion-2"], "reach"),
    (["run", "--speed", "medium"], "--speed"),
    (["run", "--zeta", "-1"], "--zeta"),
    (["run", "--clock", "wall", "--set", "wall.spin_s=-1"], "wall.spin_s"),
])
@pytest.mark.slow
def test_bad_runs_are_refused_with_one_line(args, needle, tmp_path):
    r = run_rig(*args, "--out", str(tmp_path), timeout=120)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], r.stderr
