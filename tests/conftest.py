"""Shared fixtures: every test that starts ROS nodes gets its own ROS_DOMAIN_ID."""

import itertools
import os

import pytest

_counter = itertools.count()
# test_msgs.py uses pid % 200 + 20; graph tests take ids from 1..232 spaced by pid and a counter.
_BASE = (os.getpid() * 37) % 200


@pytest.fixture
def ros_domain() -> int:
    domain = 1 + (_BASE + 11 * next(_counter)) % 232
    assert 0 <= domain <= 232
    return domain
