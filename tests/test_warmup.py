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
