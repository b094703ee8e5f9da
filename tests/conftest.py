"""Shared fixtures: every test that starts ROS nodes gets its own ROS_DOMAIN_ID.

After the run it frees the shared memory that Fast DDS processes killed by the tests could not.

And a backstop for a test that hangs where pytest-timeout cannot reach it. Its signal method
interrupts Python code only: a test stuck inside a C call (an rclpy call into Fast DDS in
this process, say) never sees the alarm, and the suite would hang until CI kills it with
nothing printed. `HANG_GRACE` seconds (env CATERPILLAR_TEST_HANG_GRACE) after a test's timeout, faulthandler prints every
thread's stack and ends the run with a failure.
"""

import faulthandler
import itertools
import os
import subprocess
import sys
from pathlib import Path

import pytest

_counter = itertools.count()
# test_msgs.py uses pid % 200 + 20; graph tests take ids from 1..232 spaced by pid and a counter.
_BASE = (os.getpid() * 37) % 200
HANG_GRACE = float(os.environ.get("CATERPILLAR_TEST_HANG_GRACE", "120"))  # s after a test's pytest-timeout


@pytest.fixture(autouse=True)
def _no_process_outlives_its_test(request):
    """Every exit path leaves no process behind: what still runs with the test's tmp_path on
    its command line (a launcher's node processes carry its log folder and parameters file)
    is killed after the test and named on the terminal. A test that kills only a launcher
    (SIGKILL) orphans its nodes; one such composed run was found still running an hour on."""
    path = str(request.getfixturevalue("tmp_path")) if "tmp_path" in request.fixturenames else None
    yield
    if path is None:
        return
    left = subprocess.run(["pgrep", "-f", "--", path], capture_output=True, text=True).stdout.split()
    left = [pid for pid in left if int(pid) != os.getpid()]
    if left:
        subprocess.run(["kill", "-KILL", *left], capture_output=True)
        if _terminal is not None:
            _terminal.write(f"\n{request.node.nodeid}: killed {len(left)} process(es) it left behind\n")
            _terminal.flush()


@pytest.fixture
def ros_domain() -> int:
    domain = 1 + (_BASE + 11 * next(_counter)) % 232
    assert 0 <= domain <= 232
    return domain


_terminal = None  # the run's real stderr, for the dump: fd 2 is pytest's capture file while a test runs


def pytest_configure(config):
    global _terminal
    capturing = getattr(config.pluginmanager.getplugin("capturemanager"), "_global_capturing", None)
    fd = getattr(getattr(capturing, "err", None), "targetfd_save", None)  # set when pytest captures fd 2
    _terminal = os.fdopen(os.dup(fd if fd is not None else sys.__stderr__.fileno()), "w")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    marker = item.get_closest_marker("timeout")
    timeout = float(marker.args[0]) if marker and marker.args else float(item.config.getini("timeout") or 0)
    if timeout > 0:
        faulthandler.dump_traceback_later(timeout + HANG_GRACE, exit=True, file=_terminal)
    try:
        yield
    finally:
        if timeout > 0:
            faulthandler.cancel_dump_traceback_later()


def pytest_sessionfinish(session, exitstatus):
    """Fast DDS keeps its shared-memory transport's segments in /dev/shm, and a process that is
    killed (the respawn, fault and teardown tests SIGKILL nodes) cannot remove its own: a whole
    suite left some 650 files (47 MB) there, run after run. The vendor's `fastdds shm clean`
    removes each segment whose owner is gone (its lock file is free to lock), never one in use,
    so a run going on beside this one keeps its own."""
    tool = Path(sys.executable).with_name("fastdds")
    if not tool.exists():
        return
    try:
        out = subprocess.run([str(tool), "shm", "clean"], capture_output=True, text=True, timeout=120).stdout
    except (OSError, subprocess.TimeoutExpired) as exc:
        out = f"failed: {exc}"
    if _terminal is not None:
        _terminal.write("\nfastdds shm clean (what killed nodes left in /dev/shm): " + " ".join(out.split()) + "\n")
        _terminal.flush()
