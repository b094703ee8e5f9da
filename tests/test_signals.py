"""A second signal that lands inside the first one's handler (SIGINT then SIGTERM, as a
launcher stopping a run sends them) must not hang the node: segment_controller.signals."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

# A threading.Event whose set() is interrupted by a signal while it holds the event's lock,
# as in the hung composed run (four nested handlers, stuck in Condition.__enter__); the
# body is Event.set's own, with the signal raised in the middle.
PROGRAM = r"""
import os, signal, sys, threading
from segment_controller import signals

class Interrupted(threading.Event):
    def set(self):
        with self._cond:
            os.kill(os.getpid(), signal.SIGUSR1)  # the second signal, while the lock is held
            for _ in range(10_000):  # bytecodes: Python runs the pending handler in here
                pass
            self._flag = True
            self._cond.notify_all()

stop = Interrupted()
handler = signals.setter(stop) if sys.argv[1] == "setter" else (lambda *_: stop.set())
signal.signal(signal.SIGUSR1, handler)
handler()  # the first signal
print("stopped", stop.is_set(), flush=True)
"""


def run(kind: str):
    return subprocess.run([sys.executable, "-c", PROGRAM, kind], capture_output=True, text=True, timeout=20)


def test_a_signal_inside_the_handler_returns_and_the_event_is_set():
    p = run("setter")
    assert p.returncode == 0 and p.stdout.strip() == "stopped True", (p.stdout, p.stderr)


def test_the_plain_handler_it_replaces_hangs_there():
    """The hazard is real: `lambda *_: event.set()` waits for its own lock forever."""
    with pytest.raises(subprocess.TimeoutExpired):
        subprocess.run([sys.executable, "-c", PROGRAM, "plain"], capture_output=True, text=True, timeout=5)


def test_kill_usr1_prints_where_every_thread_of_a_command_is():
    """A command that seems stuck answers SIGUSR1 with the stack of each of its threads on stderr,
    and goes on, request after request (here `emulate-robot`, which runs until stopped, its board
    thread busy meanwhile)."""
    import os
    import signal

    exe = os.path.join(os.path.dirname(sys.executable), "caterpillar")
    proc = subprocess.Popen([exe, "emulate-robot"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    dumps = []
    try:
        assert proc.stdout.readline().startswith("/dev/pts/")  # running
        for _ in range(5):
            proc.send_signal(signal.SIGUSR1)
            dump = []
            while (line := proc.stderr.readline()) and "cli/__init__.py" not in line:  # the main thread's bottom
                dump.append(line)
            dumps.append("".join(dump))
            assert proc.poll() is None, f"SIGUSR1 ended the command (status {proc.poll()}):\n{dumps[-1]}"
    finally:
        proc.terminate()
        proc.communicate(timeout=20)
    for text in dumps:
        assert "(most recent call first)" in text and "emulate" in text and "Thread 0x" in text, text


CHURN = """
import sys, threading, time
from segment_controller import signals
assert signals.stacks_on_request()
def deep(n):
    return 0 if n == 0 else deep(n - 1) + 1
def churn():  # 900 frames deep and back: the frames' memory is taken and given back all the time
    while True:
        deep(900)
for _ in range(2):
    threading.Thread(target=churn, daemon=True).start()
print("ready", flush=True)
sys.stdin.readline()  # until the test closes it: each request is answered between two reads
print("done", flush=True)
"""


def test_stacks_on_request_survives_threads_that_run_meanwhile(tmp_path):
    """The stacks are read while no other thread runs Python: with faulthandler's own handler of
    SIGUSR1 this program died of SIGSEGV within three requests (it read a frame whose memory its
    thread had just given back); here it answers a hundred, each with both busy threads' stacks."""
    import signal

    err = tmp_path / "stderr"
    with open(err, "w") as f:
        proc = subprocess.Popen([sys.executable, "-c", CHURN], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                stderr=f, text=True)
    try:
        assert proc.stdout.readline() == "ready\n", err.read_text()
        for i in range(100):
            proc.send_signal(signal.SIGUSR1)
            time.sleep(0.005)
            assert proc.poll() is None, f"request {i + 1} ended the program, status {proc.returncode}"
        out, _ = proc.communicate(timeout=60)  # closes its input: it ends once every request is answered
        assert proc.returncode == 0 and out == "done\n", (proc.returncode, out, err.read_text()[-2000:])
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=20)
    text = err.read_text()
    dumps = text.count("Current thread")  # requests that came together are answered once
    assert dumps >= 1 and text.count("Thread 0x") == 2 * dumps and "in deep" in text, text[-2000:]


def _with_shutdown_bound(program: str, seconds: str) -> subprocess.CompletedProcess:
    """`program` run by this Python with CATERPILLAR_SHUTDOWN_S = `seconds`, its output captured."""
    import os

    return subprocess.run([sys.executable, "-c", program], capture_output=True, text=True, timeout=30,
                          env=dict(os.environ, CATERPILLAR_SHUTDOWN_S=seconds))


def test_a_shutdown_stuck_in_native_code_holding_the_interpreter_ends_with_its_stacks():
    """runtime.bound_shutdown: a process whose shutdown hangs in a C call that holds the GIL (here
    sleep through ctypes.PyDLL, as a call into Fast DDS can) ends after CATERPILLAR_SHUTDOWN_S with
    status 1 and every thread's stack, where no Python handler of SIGTERM could have run."""
    program = ("from segment_controller import runtime\n"
               "assert runtime.bound_shutdown() == 1.0\n"
               "import ctypes\nctypes.PyDLL(None).sleep(60)\n")
    p = _with_shutdown_bound(program, "1")
    assert p.returncode == 1, (p.returncode, p.stderr)
    assert "Timeout (0:00:01)!" in p.stderr and "most recent call first" in p.stderr, p.stderr


def test_a_node_close_stuck_until_just_before_the_bound_ends_the_process_with_its_status():
    """runtime.end_nodes: a node process whose endpoints are still closing just before its shutdown bound
    (Fast DDS retrying a TLS handshake with a peer that has ended) says so and ends at once with the
    status its run gave, not with the bound's status 1; a close that finishes returns and cancels
    the exit it had armed."""
    program = ("import threading, time\n"
               "from segment_controller import runtime\n"
               "class Node:\n"
               "    def __init__(self, name, hang): self.name, self.hang = name, hang\n"
               "    def get_name(self): return self.name\n"
               "    def destroy_node(self):\n"
               "        if self.hang: threading.Event().wait()\n"
               "import faulthandler\n"
               "bound = runtime.bound_shutdown()\n"
               "runtime.end_nodes([Node('quick', False)], 3, bound)\n"
               "faulthandler.cancel_dump_traceback_later()\n"  # the bound it set again, not what is tested here
               "time.sleep(5)\n"  # past the exit timer of that close (3.9 s), which it cancelled
               "print('closed', flush=True)\n"
               "runtime.end_nodes([Node('segment_1', True)], 3, runtime.bound_shutdown())\n"
               "print('not reached', flush=True)\n")
    p = _with_shutdown_bound(program, "4")
    assert p.returncode == 3, (p.returncode, p.stdout, p.stderr)
    assert p.stdout == "closed\n", p.stdout
    assert "note: segment_1: the DDS endpoints were still closing after 3.7 s" in p.stderr, p.stderr
    assert "Timeout" not in p.stderr, p.stderr


def test_a_node_close_stuck_holding_the_interpreter_ends_with_its_status_and_stacks():
    """runtime.end_nodes: a close that holds the interpreter (a C call that keeps the GIL, here
    sleep through ctypes.PyDLL, as rclpy's destroy of a Fast DDS endpoint can) still ends the
    process with its run's status, from a C timer, after faulthandler printed the stacks; the
    bound's status 1 is not what ends it."""
    program = ("import ctypes\n"
               "from segment_controller import runtime\n"
               "class Node:\n"
               "    def get_name(self): return 'segment_2'\n"
               "    def destroy_node(self): ctypes.PyDLL(None).sleep(60)\n"
               "runtime.end_nodes([Node()], 4, runtime.bound_shutdown())\n"
               "print('not reached', flush=True)\n")
    p = _with_shutdown_bound(program, "4")
    assert p.returncode == 4, (p.returncode, p.stdout, p.stderr)
    assert p.stdout == "", p.stdout
    assert "Timeout (0:00:03" in p.stderr and "in destroy_node" in p.stderr, p.stderr


def test_a_plant_that_completed_its_run_then_went_past_its_shutdown_bound_ends_the_run_with_a_warning(
        tmp_path, capsys):
    """Fast DDS's teardown can hold a process after its run is complete and every message is out;
    the process's bound then ends it with status 1 and the stacks on its log. The launcher counts
    that run complete and says so; any other status 1 is the failure it was."""
    from types import SimpleNamespace

    from caterpillar_bringup.run import launch

    log = tmp_path / "plant.log"
    log.write_text("[INFO] run complete at tick 300\npublished {}\n[INFO] shutting down at tick 300: the simulated "
                   "chain holds still\nTimeout (0:00:04)!\nThread 0x00007f732ee8b4c0 (most recent call first):\n"
                   "  <no Python frame>\n")
    plant, complete = SimpleNamespace(log=log), SimpleNamespace(plant_state="complete")
    assert launch.completed_then_held(plant, 1, complete)
    assert "completed the run, then its shutdown went past its bound" in capsys.readouterr().err
    assert not launch.completed_then_held(plant, 1, SimpleNamespace(plant_state="running"))
    assert not launch.completed_then_held(plant, 5, complete)
    log.write_text("Timeout (0:00:04)!\nThread 0x01 (most recent call first):\n  File \"node.py\", line 3\n")
    assert not launch.completed_then_held(plant, 1, complete)  # a hang before its shutdown: a failure
    assert capsys.readouterr().err == ""
