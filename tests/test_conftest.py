"""The suite's backstops: a test that hangs in C, where pytest-timeout's alarm never lands; a
process a test leaves running; the shared memory of the Fast DDS processes it killed."""

from __future__ import annotations

import fcntl
import os
import secrets
import shutil
import subprocess
import sys
import time
from pathlib import Path

HANGS_IN_C = '''
import ctypes
import subprocess
import sys

import pytest


@pytest.mark.timeout(1)
def test_stuck_in_a_c_call(tmp_path):
    subprocess.Popen([sys.executable, "-c", "import time; time.sleep(300)", str(tmp_path)])  # no teardown kills it
    mutex = ctypes.create_string_buffer(64)  # zeroed: PTHREAD_MUTEX_INITIALIZER, a normal mutex
    libc = ctypes.CDLL(None)
    libc.pthread_mutex_lock(mutex)
    libc.pthread_mutex_lock(mutex)  # locks itself out: no signal ends this wait


def test_the_next_one():
    assert True
'''


def test_a_test_stuck_in_c_is_dumped_fails_and_the_run_goes_on(tmp_path: Path):
    shutil.copy(Path(__file__).with_name("conftest.py"), tmp_path / "conftest.py")
    (tmp_path / "test_hang.py").write_text(HANGS_IN_C)
    (tmp_path / "pytest.ini").write_text("[pytest]\ntimeout = 300\n")
    env = dict(os.environ, CATERPILLAR_TEST_HANG_GRACE="2")
    base = tmp_path / "base"
    start = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-n", "1", f"--basetemp={base}",
                           str(tmp_path / "test_hang.py")], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=120)
    took = time.monotonic() - start
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "Timeout (0:00:03)!" in proc.stderr, proc.stderr  # the test's 1 s timeout + 2 s of grace
    assert 'test_hang.py", line 15 in test_stuck_in_a_c_call' in proc.stderr, proc.stderr  # where it was stuck
    assert "crashed while running 'test_hang.py::test_stuck_in_a_c_call'" in proc.stdout, proc.stdout
    assert "1 failed, 1 passed" in proc.stdout, proc.stdout  # the run went on
    assert "killed 1 process(es) that crashed tests left behind" in proc.stderr, proc.stderr
    assert subprocess.run(["pgrep", "-f", str(base)], capture_output=True).returncode == 1
    assert took < 60, took


LEAVES_A_PROCESS = '''
import subprocess, sys


def test_leaves_a_child_running(tmp_path):
    p = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(300)", str(tmp_path)])
    (tmp_path.parent.parent / "pid").write_text(str(p.pid))
'''


def test_a_process_a_test_leaves_behind_is_killed_after_it(tmp_path: Path):
    shutil.copy(Path(__file__).with_name("conftest.py"), tmp_path / "conftest.py")
    (tmp_path / "test_leak.py").write_text(LEAVES_A_PROCESS)
    (tmp_path / "pytest.ini").write_text("[pytest]\ntimeout = 300\n")
    base = tmp_path / "base"
    base.mkdir()
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", f"--basetemp={base}/t",
                           str(tmp_path / "test_leak.py")], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    pid = int((base / "pid").read_text())
    time.sleep(0.5)
    state = Path(f"/proc/{pid}/stat")
    assert not state.exists() or state.read_text().rsplit(")", 1)[1].split()[0] == "Z", "the child still runs"
    assert "killed 1 process(es) it left behind" in proc.stderr + proc.stdout


def test_the_shared_memory_of_killed_fast_dds_processes_is_freed_after_the_run(tmp_path: Path):
    """A Fast DDS segment is a file in /dev/shm and a lock file beside it ("_el") that its owner
    holds while it lives: one whose lock is free is a killed process's, and goes after the run;
    one whose lock is held (here by this test, as a live node would) stays."""
    shm = Path("/dev/shm")
    dead, live = (shm / f"fastrtps_{secrets.token_hex(8)}" for _ in range(2))
    made = [dead, Path(f"{dead}_el"), live, Path(f"{live}_el")]
    try:
        for f in made:
            f.write_bytes(b"\0" * 64)
        with open(f"{live}_el", "ab") as held:
            fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
            shutil.copy(Path(__file__).with_name("conftest.py"), tmp_path / "conftest.py")
            (tmp_path / "test_ok.py").write_text("def test_ok():\n    assert True\n")
            proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(tmp_path)],
                                  cwd=tmp_path, capture_output=True, text=True, timeout=180)
            assert proc.returncode == 0, proc.stdout + proc.stderr
            assert not dead.exists() and not Path(f"{dead}_el").exists(), "a dead process's segment stayed"
            assert live.exists() and Path(f"{live}_el").exists(), "a live process's segment was removed"
            assert "files of Fast DDS no process uses removed" in proc.stderr, proc.stderr
    finally:
        for f in made:
            f.unlink(missing_ok=True)
