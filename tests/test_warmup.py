"""rig.warmup: a cold kernel cache compiled in two processes at once."""

from __future__ import annotations

import pytest

from rig import warmup


def test_an_unknown_part_is_refused_in_one_line():
    with pytest.raises(ValueError, match="no part 'nope'"):
        warmup.compile_part("nope")


def test_a_part_that_fails_fails_the_warm_up_and_names_it(monkeypatch):
    monkeypatch.setattr(warmup, "PARTS", ("nope",))  # its process exits with status 1
    with pytest.raises(RuntimeError, match="compiling nope failed"):
        warmup.warm(timeout_s=120)


def test_a_run_that_finds_no_kernel_cached_compiles_them_first_and_says_how_far(
        monkeypatch):
    from shared import jitcache

    told = []
    monkeypatch.setattr(jitcache, "cold", lambda: True)
    monkeypatch.setattr(jitcache, "uncompiled", lambda: 40)
    files = iter([5, 5, 25, 45])  # the caches' index files: before, then as they come
    monkeypatch.setattr(jitcache, "cached_files", lambda: next(files))

    def fake_warm(timeout_s=600.0, progress=None):  # noqa: ANN001, ANN202
        progress()
        progress()
        progress()

    monkeypatch.setattr(warmup, "warm", fake_warm)
    with jitcache.watch_compiles(lambda done, of: told.append((done, of))):
        warmup.warm_if_cold()
    assert told == [(0, 40), (0, 40), (20, 40), (40, 40)]


def test_a_run_with_its_kernels_cached_does_not_warm_up(monkeypatch):
    from shared import jitcache

    monkeypatch.setattr(jitcache, "cold", lambda: False)
    monkeypatch.setattr(warmup, "warm", lambda **_: pytest.fail("warmed up"))
    warmup.warm_if_cold()


def test_a_failed_warm_up_leaves_the_compile_to_the_run(monkeypatch):
    from shared import jitcache

    monkeypatch.setattr(jitcache, "cold", lambda: True)

    def failing(**_):  # noqa: ANN202
        raise RuntimeError("rig.warmup: compiling plant failed")

    monkeypatch.setattr(warmup, "warm", failing)
    warmup.warm_if_cold()  # no error: the run compiles in its own process


@pytest.mark.slow
def test_rig_run_warms_up_first(monkeypatch):
    from rig import api

    calls = []
    monkeypatch.setattr(warmup, "warm_if_cold", lambda: calls.append(1))
    api.run(clock="inline", set=["run.duration_s=0.2"])
    assert calls == [1]
