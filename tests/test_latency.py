"""`rig latency`: the mechanisms behind the figures, never the figures (this machine's speed
is not a property of the rig). The ring across processes delivers every record in order or
counts exactly what it lost; every transport's ping-pong gives ordered, finite, positive
percentiles for both record sizes; the JSON has its documented keys; nothing is left in
/dev/shm, also when a peer dies. Every child process is bounded by a timeout."""

from __future__ import annotations

import glob
import json
import math
import os
import re

import pytest

from rig import latency
from rig.latency import RECORD_SIZES, TRANSPORTS, ring_throughput, run_latency
from tests.conftest import run_rig

FIGURES = ("p50_us", "p99_us", "p999_us", "max_us")


def _segments() -> set[str]:
    """Latency segments whose creator is gone (a leak) or is this process; those of other
    live processes (rigs and benchmarks may run beside the tests) are theirs."""
    out = set()
    for path in glob.glob("/dev/shm/riglat*"):
        pid = int(re.match(r".*riglat(\d+)_", path).group(1))
        if pid == os.getpid() or not os.path.exists(f"/proc/{pid}"):
            out.add(path)
    return out


def _check_ordered(fig: dict) -> None:
    vals = [fig[k] for k in FIGURES]
    assert all(math.isfinite(v) and v > 0 for v in vals), fig
    assert vals == sorted(vals), fig  # p50 <= p99 <= p99.9 <= max


def test_record_layouts_have_the_sizes_they_are_named_by():
    for size in RECORD_SIZES:
        assert latency.record_dtype(size).itemsize == size


def test_the_ring_delivers_every_record_in_order_across_processes():
    before = _segments()
    r = ring_throughput(20_000, 64, slots=32_768)  # never lapped: nothing may be lost
    assert r["received"] == 20_000 and r["lost"] == 0 and r["missing"] == 0
    assert r["in_order"] and r["last_seq"] == 19_999  # contiguous 0 .. 19999
    assert r["records_per_s"] > 0
    assert _segments() == before


def test_a_slow_reader_of_a_small_ring_is_told_exactly_how_many_records_it_lost():
    before = _segments()
    r = ring_throughput(20_000, 1024, slots=8, reader_pause_s=0.002)
    assert r["lost"] > 0
    # every sequence number the reader never saw is one the ring counted as lost
    assert r["lost"] == r["missing"] and r["received"] + r["lost"] == 20_000
    assert r["in_order"] and r["last_seq"] == 19_999  # the newest is never lost
    assert _segments() == before


@pytest.mark.slow
def test_a_short_run_gives_ordered_finite_figures_for_every_transport_and_size():
    before = _segments()
    affinity = os.sched_getaffinity(0)
    steps: list[str] = []
    res = run_latency(round_trips=200, throughput_records=2_000, rig_seconds=0,
                      step=steps.append)
    assert _segments() == before
    assert os.sched_getaffinity(0) == affinity  # the pinning is undone
    assert len(steps) == latency.steps(0)
    for t in TRANSPORTS:
        assert set(res[t]) == {str(s) for s in RECORD_SIZES}
        for s in RECORD_SIZES:
            _check_ordered(res[t][str(s)])
            assert res[t][str(s)]["round_trips"] == 200
    assert res["ring_records_per_s"] > 0 and res["wall_rig"] is None
    assert all(res["ring_throughput"][str(s)]["lost"] == 0 for s in RECORD_SIZES)


def _dead_echo(*_args) -> None:
    ready = _args[-1]
    ready.set()  # says it is ready, then never answers


@pytest.mark.parametrize("transport", ["register", "ring", "pipe", "pipe_bytes", "queue"])
def test_a_peer_that_stops_answering_ends_the_run_and_leaves_nothing(monkeypatch, transport):
    monkeypatch.setattr(latency, "WAIT_S", 0.3)
    monkeypatch.setattr(latency, "_echo_main", _dead_echo)
    before = _segments()
    with pytest.raises(latency.BenchmarkError, match="no echo"):
        latency.ping_pong(transport, 64, 10, warmup=0)
    assert _segments() == before


@pytest.mark.slow
def test_json_has_the_documented_keys_and_a_wall_rig_per_process():
    before = _segments()
    r = run_rig("latency", "--json", "--round-trips", "100", "--throughput-records", "1000",
                "--rig-seconds", "3", timeout=300)
    assert _segments() == before
    res = json.loads(r.stdout)
    assert {"method", "date", "round_trips", "record_sizes_B", "pinned_cpus",
            "load_average_1min", "cpus"} <= set(res)
    for t in ("register", "ring", "pipe", "queue"):
        for s in ("64", "1024"):
            _check_ordered(res[t][s])
    assert res["ring_records_per_s"] > 0
    assert set(res["ring_throughput"]) == {"64", "1024"}
    for pipe, dpram in latency.RATIOS:
        for s in ("64", "1024"):
            assert res[f"{pipe}_p50_over_{dpram}_p50"][s] == pytest.approx(
                res[pipe][s]["p50_us"] / res[dpram][s]["p50_us"])
    rig = res["wall_rig"]
    assert set(rig) >= {"mode", "sim_time_s", "wall_time_s", "fault", "processes"}
    if rig["fault"] is None:  # a busy machine can make the 4 kHz DSP fall behind
        assert r.returncode == 0, r.stderr
        assert set(rig["processes"]) == {"plant", "force_dsp", "host", "servo_dsp"}
        for p in rig["processes"].values():
            assert 0 <= p["p50_us"] <= p["p99_us"] <= p["max_us"]
            assert isinstance(p["deadline_misses"], int) and p["deadline_misses"] >= 0
    else:  # then the figures still print, and the exit status says it faulted
        assert r.returncode == 1 and "wall-clock rig faulted" in r.stderr


@pytest.mark.slow
def test_markdown_is_the_default_and_help_says_how_latency_is_measured():
    r = run_rig("latency", "--round-trips", "50", "--throughput-records", "500",
                "--rig-seconds", "0", timeout=120)
    assert r.returncode == 0, r.stderr
    assert "| DPRAM register | 64 B |" in r.stdout and "| mp.Queue | 1024 B |" in r.stdout
    assert "| mp.Pipe (bytes) | 64 B |" in r.stdout
    assert "DPRAM ring below mp.Pipe (bytes) by" in r.stdout  # the ratio line
    h = run_rig("latency", "--help", timeout=60)
    text = " ".join(h.stdout.split())
    assert "round trip / 2" in text and "CLOCK_MONOTONIC" in text and "spin" in text


@pytest.mark.parametrize("args,needle", [
    (["--rig-seconds", "-1"], "--rig-seconds"),
    (["--round-trips", "0"], "--round-trips"),
    (["--throughput-records", "many"], "--throughput-records"),
])
def test_bad_latency_flags_are_one_line_and_exit_2(args, needle):
    r = run_rig("latency", *args, timeout=60)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], r.stderr
