"""`rig bench`: the formulas it sets beside the measurements, the jitter that makes the
contacts fall anywhere in the servo tick, the measured filter delay, and short real
benches through the CLI (the figures themselves belong to the benchmark, not here)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rig import bench
from rig.faults import RigFaultError
from rig.summary import summarize
from shared.config import CONFIG_DIR, RigConfig, layer, load_config
from tests.conftest import run_rig

MS = 1e-3


@pytest.mark.parametrize("mode, sample, switch", [
    # docs/model.md's mode table with T_s = 4 ms, dt = 0.6 ms; modes 3-5 at 2 kHz, dT_f = 3.5 t_s
    (1, (4.6, 4.6), (4.6, 4.6)),
    (2, (0.6, 0.85), (0.85, 0.85)),       # 4 kHz: t_s = 0.25 ms
    (3, (2.35, 6.35), (2.35, 10.35)),
    (4, (2.35, 2.85), (2.35, 6.35)),
    (5, (2.35, 2.85), (0.6, 4.6)),
])
def test_the_thesis_formulas_are_evaluated_with_the_modes_own_timing(mode, sample, switch):
    f = bench.thesis_delays_s(bench.mode_config(mode, None))
    assert np.allclose(f["sample_delay_s"], np.array(sample) * MS)
    assert np.allclose(f["switching_delay_s"], np.array(switch) * MS)


def test_a_verdict_says_which_bound_a_measurement_crosses():
    f = [1 * MS, 2 * MS]
    assert bench.verdict({"min": 1.2 * MS, "p50": 1.5 * MS, "max": 1.9 * MS}, f) == "within"
    assert bench.verdict({"min": 0.5 * MS, "p50": 1.5 * MS, "max": 1.9 * MS}, f) == \
        "min 0.50 ms below"
    assert "max 1.00 ms above" in bench.verdict({"min": 1.5 * MS, "p50": 2 * MS, "max": 3 * MS}, f)


def test_contacts_share_their_jitter_across_modes_and_cover_a_publication_period():
    m3, m4 = bench.mode_config(3, None), bench.mode_config(4, None)
    zetas, phases3, phases4 = [], [], []
    for i in range(40):
        a, b = bench.contact_overrides(m3, i, 7), bench.contact_overrides(m4, i, 7)
        assert a[0] == b[0] and a[1] == b[1]  # same wall and seed for contact i in each mode
        zetas.append(float(a[0].split("=")[1]))
        phases3.append(float(a[2].split("=")[1]))
        phases4.append(float(b[2].split("=")[1]))
    assert abs(max(zetas) - bench.ZETA_M) <= bench.ZETA_JITTER_M
    assert len(set(zetas)) == 40
    # mode 3 publishes a block every 4 ms, mode 4 every sample (0.5 ms)
    assert 0 <= min(phases3) and max(phases3) < 4 * MS and max(phases3) > 2 * MS
    assert max(phases4) < 0.5 * MS
    assert bench.contact_overrides(m3, 0, 7) != bench.contact_overrides(m3, 0, 8)


def test_a_block_average_pays_for_holding_its_block_and_a_sliding_one_does_not():
    k = np.arange(100, 200)
    T = 4_000_000
    mode4 = bench.mode_config(4, None, ["force_dsp.phase_s=0.0"])
    # sliding average of 8 at 2 kHz, newest sample as fresh as the chain allows
    chain = 150_000
    newest = np.floor((k * T - chain) / 500_000) * 500_000
    tick4 = {"k": k, "sample_ns": newest.astype(np.int64), "window": np.full(k.size, 8)}
    assert np.allclose(bench.measured_filter_delay_s(mode4, tick4), 3.5 * 0.5 * MS)
    # block of 8 ending 3 ms before the tick: the servo also waits for the next block
    mode3 = bench.mode_config(3, None, ["force_dsp.phase_s=0.0"])
    tick3 = {"k": k, "sample_ns": (k * T - 3_000_000).astype(np.int64),
             "window": np.ones(k.size, int)}
    d3 = bench.measured_filter_delay_s(mode3, tick3)
    assert np.allclose(d3, 3.5 * 0.5 * MS + 2.5 * MS)


@pytest.mark.slow
def test_bench_modes_runs_every_mode_and_writes_its_table_csv_json_and_pictures(tmp_path):
    r = run_rig("bench", "modes", "--contacts", "1", "--clock", "inline", "--out",
                str(tmp_path), "--json", timeout=300)
    assert r.returncode == 0, r.stderr
    rows = json.loads(r.stdout)
    assert [row["mode"] for row in rows] == [1, 2, 3, 4, 5]
    for row in rows:
        for key in ("force_rate_hz", "contacts", "filter_delay_s", "peak_normal_force_N",
                    "force_rise_time_s", "force_overshoot_pct", "noise_30_40Hz_N"):
            assert key in row
        assert set(row["switching_delay_s"]) == {"min", "p50", "max"}
        assert set(row["sample_delay_s"]) == {"min", "p50", "p99", "max"}
        for key in ("sample_delay_s", "switching_delay_s"):
            d = row[key]
            assert d["min"] <= d["p50"] <= d.get("p99", d["p50"]) <= d["max"]
        for key in ("formula_sample_delay_s", "formula_switching_delay_s"):
            lo, hi = row[key]
            assert 0 <= lo <= hi
    for name in ("modes.json", "modes.csv", "modes.md", "transients.png", "spectra.png"):
        assert (tmp_path / name).stat().st_size > 0
    assert (tmp_path / "transients.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "| mode |" in (tmp_path / "modes.md").read_text()


@pytest.mark.slow
def test_bench_modes_at_several_force_rates_runs_modes_2_4_5_at_each():
    rows = bench.mode_rows(bench.bench_modes(_inline, 1, 3, [1000.0, 3000.0],
                                             ["run.duration_s=3.8"]))
    got = [(r["mode"], r["force_rate_hz"]) for r in rows]
    assert got == [(1, 250.0), (2, 1000.0), (2, 3000.0), (3, 2000.0), (4, 1000.0),
                   (4, 3000.0), (5, 1000.0), (5, 3000.0)]


def _inline(cfg: RigConfig) -> tuple[dict, dict]:
    from rig.inline import run_inline

    return run_inline(cfg, None)


@pytest.mark.slow
def test_bench_transition_runs_both_controls_over_every_zeta_and_speed(tmp_path):
    r = run_rig("bench", "transition", "--clock", "inline", "--set", "run.duration_s=4.0",
                "--out", str(tmp_path), timeout=300)
    assert r.returncode == 0, r.stderr
    rows = json.loads((tmp_path / "transition.json").read_text())
    assert len(rows) == 16
    assert {(x["speed"], x["zeta_m"], x["control"]) for x in rows} == {
        (s, z, c) for s in ("low", "high") for z in bench.TRANSITION_ZETAS_M
        for c in ("transition", "direct")}
    assert "| speed | zeta mm |" in r.stdout and (tmp_path / "transition.png").exists()
    # three cycles by default, each with its own figures (a 4 s run holds the first)
    assert all(x["cycles"] == 3 and len(x["observed_rebounds_per_cycle"]) == 1
               and len(x["observed_peak_per_cycle_N"]) == 1 for x in rows)
    assert all(x["estimate_drift"] is not None for x in rows)


def test_a_bad_force_rate_list_is_refused_with_one_line():
    r = run_rig("bench", "modes", "--force-rates", "250,abc", timeout=60)
    assert r.returncode == 2 and "--force-rates" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def _row(mode: int, rate: float, **kw) -> dict:
    base = {"mode": mode, "force_rate_hz": rate, "sample_delay_s": {"p50": 1e-3},
            "switching_delay_s": {"p50": 4e-3}, "switching_delays_s": [4e-3, 4e-3],
            "filter_delay_s": 1e-3, "noise_30_40Hz_N": 0.02, "peak_normal_force_N": 68.0,
            "peak_normal_forces_N": [68.0, 68.0], "force_rise_time_s": 0.05}
    base.update(kw)
    return base


def test_findings_without_any_30_40hz_content_say_so():
    """Contacts too short for the band's spectrum give no 30-40 Hz figure in any mode: the
    findings say that instead of failing."""
    rows = [_row(m, r, noise_30_40Hz_N=None)
            for m, r in ((1, 250.0), (2, 4000.0), (3, 2000.0), (4, 2000.0), (5, 2000.0))]
    f = bench.mode_findings(rows)
    assert any("30-40 Hz content: no mode has any" in x for x in f)
    assert any(x.startswith("largest filter delay: mode") for x in f)


def test_findings_compare_modes_at_their_own_rates_and_pair_contacts():
    rows = [_row(1, 250.0, sample_delay_s={"p50": 4.6e-3}),
            _row(2, 4000.0, sample_delay_s={"p50": 0.9e-3}),
            _row(3, 2000.0, filter_delay_s=3e-3, noise_30_40Hz_N=0.03),
            _row(4, 2000.0, switching_delays_s=[5e-3, 4e-3]),
            _row(5, 2000.0, switching_delays_s=[4e-3, 4e-3])]
    f = bench.mode_findings(rows)
    assert any("mode 2 at 4000 Hz" in x and "(lower)" in x for x in f)
    assert any(x.startswith("largest filter delay: mode 3") for x in f)
    assert any("smallest 30-40 Hz content: mode 1" in x and "NOT mode 3" in x for x in f)
    paired = next(x for x in f if x.startswith("mode 5 vs mode 4"))
    assert "shorter in 1, equal in 1, longer in 0 of 2" in paired
    # a sweep without a mode's own rate leaves it out of the comparisons between modes
    swept = [_row(1, 250.0), _row(3, 2000.0), _row(4, 250.0), _row(4, 1000.0),
             _row(5, 250.0), _row(5, 1000.0, noise_30_40Hz_N=0.03)]
    f = bench.mode_findings(swept)
    assert f[0].startswith("modes 4, 5 did not run at their own rate")
    assert any(x.startswith("smallest 30-40 Hz content among modes 1, 3 only: mode") for x in f)
    assert any(x.startswith("mode 4 by force rate: 250 Hz") for x in f)
    by_rate = next(x for x in f if x.startswith("mode 5 by force rate"))
    assert "30-40 Hz 0.0200 N" in by_rate and "its 30-40 Hz content grows" in by_rate
    assert "content does NOT always grow" in next(x for x in f if x.startswith("mode 4 by"))


@pytest.mark.slow
@pytest.mark.parametrize("sets", [
    ["force_dsp.safety_limit_N=20.0"],  # trips at the first impact
    # one of the bench's own: the direct switch at 5 mm trips in its second cycle
    ["plant.wall.zeta_m=0.005", 'servo.control="direct"', "task.cycles=3"],
])
def test_a_safe_stop_under_a_four_process_clock_hands_over_the_inline_telemetry(sets):
    """The launcher hands over what it recorded up to the servo's safe stop with its
    RigFaultError, as the inline clock does, and it is the same telemetry (its fault
    event too), so the bench's row of a faulted case is the same under both."""
    from rig.inline import run_inline
    from rig.launcher import run_processes
    from rig.recorder import channels_equal

    cfg = load_config([CONFIG_DIR / "experiments" / "wall-transition.toml"],
                      [*sets, "run.clock=virtual"])
    inline_cfg = layer(cfg, values={"run.clock": "inline"})
    with pytest.raises(RigFaultError, match="servo_dsp safe stop") as virtual:
        run_processes(cfg, None)
    with pytest.raises(RigFaultError, match="servo_dsp safe stop") as inline:
        run_inline(inline_cfg, None)
    (mv, fv), (mi, fi) = (bench._until_safe_stop(e.value) for e in (virtual, inline))
    assert channels_equal(mv, mi) == []  # /rig/faults too: the same stop, the same words
    assert fv["sim_time_s"] == fi["sim_time_s"]
    sv, si = summarize(cfg, mv, fv), summarize(inline_cfg, mi, fi)
    assert bench.transition_figures(cfg, sv) == bench.transition_figures(inline_cfg, si)
    assert sv["faults"] and sv["sim_time_s"] < cfg.task.cycles * 12.0  # ended at the trip
    with pytest.raises(RigFaultError, match="plant exited"):  # not a row: the bench stops
        bench._until_safe_stop(RigFaultError("plant", "plant exited with status 9",
                                             partial=(mv, fv)))


def test_a_bench_table_names_a_plug_in_law_and_not_the_thesiss_own():
    row = {"speed": "low", "zeta_m": 0.005, "control": "transition", "cycles": 1,
           "observed_peak_normal_force_N": 50.0, "observed_peak_per_cycle_N": [50.0],
           "observed_rebounds_per_cycle": [0], "peak_normal_force_N": 60.0, "rebounds": 0,
           "estimate_drift": 0.01, "force_error_l2": 4.0, "fault": None}
    own = bench.transition_markdown([{**row, "law": "servo_dsp.complete_task:CompleteTask"}])
    plug = bench.transition_markdown([{**row, "law": "mylaws.impedance:Impedance"}])
    assert own.startswith("| speed |")
    assert plug.splitlines()[0].startswith("Control law: mylaws.impedance:Impedance")


def _wall(row: dict, stalled: list[bool], stalls: int = 0, longest: float = 0.0,
          stolen: float | None = 0.0, others: float | None = 0.1) -> dict:
    return {**row, "stall_threshold_s": 1e-3, "stall_rule_s": 4e-3,
            "contacts_stalled": stalled, "stalls": stalls,
            "longest_stall_s": longest, "stolen_share_max": stolen, "others_share_max": others}


def test_a_wall_comparison_whose_contacts_stalled_says_it_is_unreliable():
    m4 = _wall(_row(4, 2000.0, switching_delays_s=[5e-3, 4e-3, 8e-3]), [False, False, True],
               stalls=3, longest=12e-3, stolen=0.004, others=0.45)
    m5 = _wall(_row(5, 2000.0, switching_delays_s=[4e-3, 4e-3, 4e-3]), [False, True, False],
               stalls=1, longest=2e-3)
    f = bench.mode_findings([_row(1, 250.0), m4, m5])
    paired = next(x for x in f if x.startswith("mode 5 vs mode 4 on the same contacts"))
    assert paired.endswith("[unreliable: 2 of 6 contacts stalled longer than a servo period "
                           "(4 ms); 4 stalls over 1 ms in all, longest 12.0 ms; stolen up to "
                           "0.4 %, other programs up to 45.0 % of the cores]")
    assert not any(x.startswith("wall clock, sample delay") for x in f)  # no p99 given
    # and again on the contacts that stalled in neither mode: the first alone
    clean = next(x for x in f if x.startswith("mode 5 vs mode 4 on the contacts that stalled"))
    assert "shorter in 1, equal in 0, longer in 0 of 1" in clean
    line = next(x for x in bench.mode_findings(
        [_wall(_row(2, 4000.0, sample_delay_s={"p50": 1e-3, "p99": 3e-3}), [True, False])])
        if x.startswith("wall clock"))
    assert line.endswith("by mode: 2 at 4000 Hz 1.00 / 3.00 ms, 1 of 2")
    # no stall, no flag; the lock-step clocks' rows have no stall fields at all
    calm = [_wall(_row(4, 2000.0), [False, False]), _wall(_row(5, 2000.0), [False, False])]
    assert bench.reliability(calm) == "" and bench.reliability([_row(4, 2000.0)]) == ""
    assert not any("unreliable" in x or "stalled in neither" in x
                   for x in bench.mode_findings([_row(1, 250.0), *calm]))


def test_the_wall_bench_runs_fewer_contacts_by_default():
    assert bench.default_contacts("wall") < bench.default_contacts("virtual") \
        == bench.default_contacts("inline") == 20


@pytest.mark.slow
def test_a_wall_contact_that_ends_in_a_safe_stop_is_left_out_and_said(tmp_path):
    """Under the wall clock a machine that starves the rig trips the servo's interlocks:
    the bench counts that contact, says why, pairs the rest, and goes on; under a
    lock-step clock a fault is the rig's own and ends the bench."""
    from rig.inline import run_inline

    def runner(cfg):  # noqa: ANN001, ANN202 - the real run, inline; mode 4's second faults
        i = cfg.run.seed % 1000
        if cfg.mode.number == 4 and i == 1:
            raise RigFaultError("servo_dsp", "servo_dsp safe stop: stale resolver readings")
        messages, facts = run_inline(layer(cfg, values={"run.clock": "inline"}), None)
        if cfg.mode.number == 5:  # stalls of 3 ms, then 6 ms: only the second one counts
            longest = 0.003 * (i + 1)
            facts["stalls"] = {"plant": {"count": 2, "longest_s": longest, "total_s": 0.01}}
            facts["machine"] = {"stolen_share": 0.0, "others_share": 0.3}
        return messages, facts

    results = bench.bench_modes(runner, 2, 1, None, ["run.clock=wall"])
    rows = bench.mode_rows(results)
    m4, m5 = rows[3], rows[4]
    assert m4["contacts"] == 1 and m4["contacts_faulted"] == {
        "1": "servo_dsp safe stop: stale resolver readings"}
    assert m4["contacts_stalled"] == [False, True] and m5["contacts_stalled"] == [False, True]
    assert m5["stalls"] == 4 and m5["longest_stall_s"] == pytest.approx(0.006)
    assert m4["switching_delays_s"][1] is None and len(m5["switching_delays_s"]) == 2
    f = bench.mode_findings(rows)
    assert any(x.startswith("mode 4 at 2000 Hz, contact 1: left out") for x in f)
    paired = next(x for x in f if x.startswith("mode 5 vs mode 4 on the same contacts"))
    assert ("unreliable: 2 of 4 contacts stalled longer than a servo period (4 ms), 1 of "
            "them into a safe stop; 4 stalls over 1 ms in all" in paired)
    clean = next(x for x in f if x.startswith("mode 5 vs mode 4 on the contacts that stalled"))
    assert " of 1;" in clean  # contact 0 alone
    from rig.bench_plots import _label, save_mode_plots

    assert _label(results[3]).endswith("1 of 2 contacts stalled > a servo period)")
    assert all(p.stat().st_size > 0 for p in save_mode_plots(results, tmp_path))
    with pytest.raises(RigFaultError):
        bench.bench_modes(runner, 2, 1, None, ["run.clock=virtual"])
