"""PeriodClock (segment_controller/period.py): a real-time callback steps the periods that went by."""

import random

import pytest

from segment_controller.period import CAP, PeriodClock


def test_on_time_callbacks_step_once_each_with_jitter():
    """A timer fires on its grid or late, never early: up to 0.45 periods late is the period itself."""
    rng = random.Random(3)
    clock = PeriodClock(0.01)
    steps = [clock.steps(5.0 + 0.01 * k + rng.uniform(0.0, 0.0045)) for k in range(1000)]
    assert steps == [1] * 1000


def test_late_callbacks_catch_up_to_the_wall_clock():
    rng = random.Random(4)
    clock = PeriodClock(0.01)
    grid, total, first = 0, 0, None
    for _ in range(2000):  # rcl fires on the period grid, late, and skips the calls a busy process missed
        grid += rng.choice((1, 1, 1, 2, 3, 7))
        first = grid if first is None else first
        total += clock.steps(0.01 * grid + rng.uniform(0.0, 0.004))
    assert total == grid - first + 1  # every period the wall clock went through, once
    assert clock.skipped == 0


def test_a_stall_longer_than_the_cap_is_skipped_not_integrated():
    clock = PeriodClock(0.01)
    assert clock.steps(1.0) == 1
    assert clock.steps(1.01) == 1
    assert clock.steps(1.01 + 0.01 * 100) == CAP  # a 1 s stall: at most CAP periods at once
    assert clock.skipped == 100 - CAP
    assert clock.steps(1.01 + 0.01 * 101) == 1  # and on the grid again


def test_bad_periods_are_refused():
    with pytest.raises(ValueError, match="dt"):
        PeriodClock(0.0)
