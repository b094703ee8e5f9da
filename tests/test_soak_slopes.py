"""The soak's growth rate: the median of slopes reads a ramp's rate and leaves a single step out."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

SPEC = importlib.util.spec_from_file_location("bench_soak", Path(__file__).resolve().parents[1] / "bench" / "soak.py")
soak = sys.modules["bench_soak"] = importlib.util.module_from_spec(SPEC)  # dataclasses look it up
SPEC.loader.exec_module(soak)

T_H = np.arange(0, 210, 2.0) / 3600.0  # a 3.5-minute window sampled every 2 s, in hours


def test_a_ramp_reads_its_rate_by_either_slope():
    rss = 70.0 + 5.0 * T_H
    assert soak.robust_slope(T_H, rss) == pytest.approx(5.0)
    assert soak.slope(T_H, rss)[0] == pytest.approx(5.0)


def test_a_staircase_leak_reads_its_rate():
    # the control leak's shape: a piece every 10 s, sampled every 2 s
    rss = 30.0 + 5.0 * np.floor(T_H * 360.0) / 360.0
    assert soak.robust_slope(T_H, rss) == pytest.approx(5.0, rel=0.1)


@pytest.mark.parametrize("where", [0.1, 0.25, 0.4, 0.6, 0.75, 0.9])
def test_one_step_is_no_growth_by_the_median_of_slopes_but_is_by_least_squares(where):
    # 0.2 MB at once, as a reader's queue reaching a new high-water mark
    rss = 79.0 + 0.2 * (T_H > where * T_H[-1])
    assert soak.robust_slope(T_H, rss) == 0.0
    assert soak.slope(T_H, rss)[0] > 1.0


def test_one_step_in_the_middle_reads_as_about_the_step_over_the_window():
    rss = 79.0 + 0.2 * (T_H > 0.5 * T_H[-1])
    least_squares = soak.slope(T_H, rss)[0]
    assert least_squares == pytest.approx(1.5 * 0.2 / T_H[-1], rel=0.05)  # 5.1 MB/h
    assert soak.robust_slope(T_H, rss) == pytest.approx(0.2 / T_H[-1], rel=0.1)  # 3.5 MB/h


def test_more_points_than_it_takes_are_evenly_taken():
    t = np.arange(0, 7200, 1.0) / 3600.0  # 7,200 samples: 1,000 of them are used
    assert soak.robust_slope(t, 50.0 + 0.5 * t) == pytest.approx(0.5)
