"""Shared fixtures and backstops of the suite.

- Every test that starts ROS nodes gets its own ROS_DOMAIN_ID (`ros_domain`, `new_domain`).
- A process a test leaves running is killed after it, and named.
- A test that hangs where pytest-timeout cannot reach it: its signal method interrupts Python
  code only, and a test stuck inside a C call (an rclpy call into Fast DDS in this process, say)
  never sees the alarm. `HANG_GRACE` seconds (env CATERPILLAR_TEST_HANG_GRACE) after the test's
  timeout, faulthandler prints every thread's stack and ends the process. In pytest's own process
  that ends the run, with the stacks; in pytest-xdist workers (`make test TEST_WORKERS=1`,
  `make test-quick`) it ends one worker: its test fails as "crashed", with the stacks above it,
  a new worker takes the next test, and the run goes on. After the run, what a crashed worker's
  test left (processes, simulated hosts) is removed.
- After the run, the shared memory that Fast DDS processes killed by the tests could not free.
"""

import faulthandler
import itertools
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

_counter = itertools.count()
# Domains 1..232 (0 is everyone's default; Fast DDS refuses 233 and up). Under pytest-xdist the
# workers of one run share a base (from the run's id) and take every W-th domain from it, worker w
# the ones congruent to w: no two tests that run at once share a domain. A run of its own (no
# workers) starts from its pid, so a pytest run inside a test keeps apart from the one outside.
_WORKER = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw") or 0)
_WORKERS = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
_RUN = os.environ.get("PYTEST_XDIST_TESTRUNUID")
_BASE = (int(_RUN[:8], 16) if _RUN else os.getpid() * 37) % 232 // _WORKERS * _WORKERS
HANG_GRACE = float(os.environ.get("CATERPILLAR_TEST_HANG_GRACE", "30"))  # s after a test's pytest-timeout


def _children(pid: int) -> set[int]:
    """Every process below `pid` (children, theirs, ...), read from /proc."""
    parent: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                parent[int(entry)] = int(Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
    below, frontier = set(), {pid}
    while frontier:
        frontier = {c for c, p in parent.items() if p in frontier} - below
        below |= frontier
    return below


def _running(pid: int) -> str | None:
    """The command (its first words) of a live, not zombie, process; None otherwise."""
    try:
        if Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z":
            return None
        words = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        return " ".join(w.decode(errors="replace").rsplit("/", 1)[-1] for w in words[:3] if w)
    except (OSError, IndexError):
        return None


@pytest.fixture(autouse=True)
def _own_runs_list(tmp_path_factory, monkeypatch):
    """Each test has its own list of this host's runs (run/registry.py): a tool that a test starts
    with no domain follows that test's run, never another test's."""
    monkeypatch.setenv("CATERPILLAR_RUNS_DIR", str(tmp_path_factory.mktemp("runs")))


@pytest.fixture(autouse=True)
def _no_process_outlives_its_test(request):
    """Every exit path leaves no process behind, and each is named on the terminal: what this test
    started (a process below the test's own that was not there before it) and what still runs with
    the test's tmp_path on its command line (a launcher's node processes carry its log folder and
    parameters file, and outlive a launcher that a test SIGKILLs; one such composed run was found
    still running an hour on). A Foxglove bridge that did not stop on its Ctrl-C once stayed for
    the rest of a run, and the Ctrl-C tests after it failed."""
    path = str(request.getfixturevalue("tmp_path")) if "tmp_path" in request.fixturenames else None
    before = _children(os.getpid())
    yield
    left = _children(os.getpid()) - before
    if path is not None:
        left |= {int(p) for p in subprocess.run(["pgrep", "-f", "--", path], capture_output=True,
                                                text=True).stdout.split()}
    left = {p: name for p in left - {os.getpid()} if (name := _running(p)) is not None}
    if left:
        names = sorted(set(left.values()))
        subprocess.run(["kill", "-KILL", *map(str, left)], capture_output=True)
        if _terminal is not None:
            _terminal.write(f"\n{request.node.nodeid}: killed {len(left)} process(es) it left behind: "
                            f"{', '.join(names)[:300]}\n")
            _terminal.flush()


# `make test-quick`: the tests that start no nodes, and one end-to-end run of each kind.
QUICK = {
    "test_graph.py::test_lockstep_graph_equals_the_reference_integrator[model_ii-4-3.0]",
    "test_graph.py::test_realtime_run_moves_forward_with_an_anterograde_wave",
    "test_graph.py::test_ctrl_c_stops_everything[as a background job]",
    "test_hosts.py::test_lockstep_across_three_hosts_equals_the_reference[model_ii-0.0]",
    "test_replay.py::test_replay_is_complete_and_keeps_the_timing",
    "test_hardware.py::test_corrupted_bytes_on_the_line_are_counted_and_the_run_goes_on",
    "test_foxglove.py::test_replay_foxglove_broadcasts_the_recordings_time",
    "test_secure.py::test_only_a_certificate_of_the_run_authority_gets_through_the_handshake",
    "test_hostile.py::test_a_second_publisher_mixing_values_into_a_lockstep_run_fails_it_naming_both",
    "test_api.py::test_the_api_follows_steers_stops_and_refuses",
    "test_lifecycle.py::test_the_plant_is_a_managed_node_driven_through_the_standard_services_from_another_process",
}


def pytest_collection_modifyitems(config, items):
    found = set()
    for item in items:
        key = item.nodeid.removeprefix("tests/")
        if key in QUICK:
            item.add_marker(pytest.mark.quick)
            found.add(key)
    selecting = config.getoption("markexpr") or config.getoption("keyword")
    if len(items) > 100 and not selecting and found != QUICK:  # the whole suite: every quick test exists
        raise pytest.UsageError(f"conftest.QUICK names tests that do not exist: {sorted(QUICK - found)}")


def new_domain() -> int:
    """A ROS_DOMAIN_ID that no other test of this run is using now."""
    domain = 1 + (_BASE + _WORKER + _WORKERS * next(_counter)) % (232 // _WORKERS * _WORKERS)
    assert 1 <= domain <= 232
    return domain


@pytest.fixture
def ros_domain() -> int:
    return new_domain()


@pytest.fixture(scope="session")
def domains():
    """`new_domain` for fixtures of a wider scope and for tests that need several."""
    return new_domain


LOG_TAIL = 12  # lines of each log a failed test shows

# model seconds for a run that its test stops itself: a day, so that no graph, however fast, ends
# it first (a composed lockstep N = 5 run goes 600 s of model time in about 35 s here)
UNTIL_STOPPED = 86400


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """A test that fails shows what its processes said: the last lines of every log and stderr file
    under its tmp_path (the launcher's --log-dir holds one per node), as a section of its report."""
    outcome = yield
    report = outcome.get_result()
    path = getattr(item, "funcargs", {}).get("tmp_path")
    if not report.failed or path is None:
        return
    logs = sorted(p for p in Path(path).rglob("*") if p.suffix in (".log", ".err") and p.is_file())
    for log in logs[:40]:
        try:
            lines = log.read_text(errors="replace").splitlines()
        except OSError:
            continue
        if lines:
            report.sections.append((f"{log.relative_to(path)} (last {min(len(lines), LOG_TAIL)} of "
                                    f"{len(lines)} lines)", "\n".join(lines[-LOG_TAIL:])))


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


def _remove_what_crashed_tests_left(session) -> None:
    """A worker that crashed (the hang backstop) ran no teardown: its test's processes (their command
    lines name the test's folder under the run's base folder) and its simulated hosts (named by the
    dead worker's pid) are removed here, once every worker is done."""
    base = str(session.config._tmp_path_factory.getbasetemp()) if hasattr(session.config, "_tmp_path_factory") else ""
    if base:
        left = subprocess.run(["pgrep", "-f", "--", base + "/"], capture_output=True, text=True).stdout.split()
        left = [pid for pid in left if int(pid) != os.getpid()]
        if left:
            subprocess.run(["kill", "-KILL", *left], capture_output=True)
            if _terminal is not None:
                _terminal.write(f"\nkilled {len(left)} process(es) that crashed tests left behind\n")
    if os.geteuid() == 0:
        try:
            from caterpillar_bringup.net import hosts as nethosts

            gone = nethosts.cleanup_stale()
        except Exception as exc:  # no `ip`, say: nothing of ours can be there
            gone = [f"(not checked: {exc})"]
        if gone and _terminal is not None:
            _terminal.write(f"\nremoved simulated hosts that crashed tests left behind: {' '.join(gone)}\n")


def pytest_sessionfinish(session, exitstatus):
    if hasattr(session.config, "workerinput"):
        return  # a worker: the controller does both once every worker is done
    _remove_what_crashed_tests_left(session)
    _clean_fast_dds_shared_memory()


def _clean_fast_dds_shared_memory() -> None:
    """Fast DDS keeps its shared-memory transport's files in /dev/shm, and a process that is killed
    (the respawn, fault and teardown tests SIGKILL nodes) cannot remove its own: a whole suite left
    some 650 files (47 MB) there, run after run. `net.shm.clean` removes those whose owners are gone,
    never one in use, so a run going on beside this one keeps its own."""
    from caterpillar_bringup.net import shm

    before = shm.count()
    try:
        result = str(shm.clean())
    except OSError as exc:
        result = f"failed: {exc}"
    if _terminal is not None:
        _terminal.write(f"\n/dev/shm: {before} files of Fast DDS after the suite; {result}\n")
        _terminal.flush()


@pytest.fixture
def probe(ros_domain):
    from tests.helpers import Probe

    p = Probe(ros_domain)
    yield p
    p.close()


@pytest.fixture
def leaves_nothing(tmp_path):
    from tests.helpers import our_namespaces

    yield
    assert our_namespaces() == [], "namespaces left behind"
    time.sleep(0.5)
    left = subprocess.run(["pgrep", "-f", str(tmp_path)], capture_output=True, text=True).stdout.split()
    assert left == [], f"processes left behind: {left}"
