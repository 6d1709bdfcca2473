"""Observed metrics (rig.observed): what a once-per-tick record of the force shows."""

import numpy as np
import pytest

from rig.observed import OFF_N, ON_N, observed_peak, observed_rebounds


def test_a_clean_landing_has_no_rebound():
    f = np.r_[np.zeros(5), np.linspace(0, 60, 6), np.full(20, 45.0)]
    assert observed_rebounds(f) == 0
    assert observed_peak(f) == 60.0


def test_each_fall_to_zero_and_return_is_one_rebound():
    bounce = np.r_[30.0, 0.0, 0.0]
    f = np.r_[np.zeros(3), np.tile(bounce, 3), np.full(10, 45.0)]
    assert observed_rebounds(f) == 3


def test_a_dip_that_does_not_reach_zero_is_not_a_rebound():
    # falls to 2 N (above OFF_N): still in contact, as the thesis's plots would show it
    f = np.r_[0.0, 40.0, 2.0, 40.0, 45.0]
    assert OFF_N < 2.0
    assert observed_rebounds(f) == 0


def test_a_loss_without_return_is_not_a_rebound():
    # lift-off at the end of the contact: lost, never back
    f = np.r_[0.0, 40.0, 45.0, 0.0, 0.0]
    assert observed_rebounds(f) == 0


def test_noise_below_the_contact_threshold_never_counts():
    rng = np.random.default_rng(1)
    f = np.abs(rng.normal(0.0, 0.5 * ON_N / 3, 1000))
    assert observed_rebounds(f) == 0


def test_a_bounce_between_two_reads_is_invisible():
    # the true force (at 10 kHz) bounces three times within 6 ms; reads every 4 ms see
    # contact at the first read after the touch and never see it break
    t = np.arange(0, 0.05, 1e-4)
    true = np.where((t > 0.010) & (t < 0.0115), 80.0, 0.0)
    true += np.where((t > 0.0125) & (t < 0.0135), 40.0, 0.0)
    true += np.where(t >= 0.0145, 45.0, 0.0)
    reads = true[::40]
    assert observed_rebounds(true) == 2
    assert observed_rebounds(reads) == 0
    assert observed_peak(reads) < observed_peak(true)


def test_thresholds_must_be_ordered():
    with pytest.raises(ValueError):
        observed_rebounds(np.zeros(3), on_n=1.0, off_n=2.0)
