"""The monitor's body samples (run/samples.py): every sample of a run up to the store's capacity,
and memory that stays flat however long the run goes on."""

from __future__ import annotations

import numpy as np
import pytest

from caterpillar_bringup.run.samples import BodySamples
from caterpillar_bringup.science import analysis

EVERY = 10  # ticks between two samples (record_dt 0.1 s at dt 0.01 s)


def steady(tick: int) -> tuple[np.ndarray, np.ndarray]:
    """A body moving at 0.5 cm/s (positions) with phases 0.3 rad apart turning at pi rad/s."""
    t = tick * 0.01
    x = 0.5 * t + np.arange(4.0)
    theta = np.pi * t - 0.3 * np.arange(3)
    return x, theta


def test_up_to_its_capacity_the_store_keeps_every_sample_exactly():
    s = BodySamples(capacity=64)
    for tick in range(0, 64 * EVERY, EVERY):
        s.add(tick, EVERY, *steady(tick))
    ticks, x, theta = s.arrays()
    assert list(ticks) == list(range(0, 640, EVERY)) and s.stride == 1
    np.testing.assert_array_equal(x[5], steady(50)[0])
    got = s.get(630)
    np.testing.assert_array_equal(got[1], steady(630)[1])
    assert s.get(635) is None and s.get(10_000) is None
    assert list(s.arrays(upto=205)[0]) == list(range(0, 210, EVERY))
    s.add(630, EVERY, *steady(0))  # a state heard again is not a new sample
    np.testing.assert_array_equal(s.get(630)[0], steady(630)[0])


def test_a_run_many_times_longer_keeps_the_first_sample_and_an_even_spacing_in_the_same_memory():
    s = BodySamples(capacity=64)
    s.add(0, EVERY, *steady(0))
    nbytes = s.nbytes
    n_ticks = 100 * 64 * EVERY  # a hundred times the capacity
    for tick in range(EVERY, n_ticks + 1, EVERY):
        s.add(tick, EVERY, *steady(tick))
    ticks, x, theta = s.arrays()
    assert len(s) <= 64 and s.nbytes == nbytes > 0
    assert s.stride == 128  # 6400 samples halved until they fit: 64 * 128 >= 6400 > 64 * 64
    assert ticks[0] == 0 and set(np.diff(ticks[:-1])) == {EVERY * 128}
    assert ticks[-1] == n_ticks  # the newest, off the spacing, is kept too: the distance ends there
    np.testing.assert_array_equal(x[-1], steady(n_ticks)[0])
    np.testing.assert_array_equal(s.get(n_ticks)[1], steady(n_ticks)[1])
    # the summary over the thinned samples is the steady body's own: its speed and lags
    summary = analysis.summarize(ticks * 0.01, x, theta)
    assert summary["distance_cm"] == pytest.approx(0.5 * n_ticks * 0.01, abs=1e-9)
    assert summary["speed_cm_s"] == pytest.approx(0.5, abs=1e-12)
    assert summary["pair_lags_rad"] == pytest.approx([0.3, 0.3], abs=1e-12)


def test_a_monitor_that_joined_late_keeps_its_first_sample_through_the_thinning():
    s = BodySamples(capacity=8)
    for tick in range(7 * EVERY, 200 * EVERY, EVERY):
        s.add(tick, EVERY, *steady(tick))
    ticks, x, _ = s.arrays()
    assert ticks[0] == 7 * EVERY and len(ticks) <= 9 and ticks[-1] == 199 * EVERY
    np.testing.assert_array_equal(x[0], steady(7 * EVERY)[0])
    assert all(t % (EVERY * s.stride) == 0 for t in ticks[1:-1])
