"""Signal handlers that set a threading.Event, safe when a second signal lands inside the first.

`signal.signal(SIGINT, lambda *_: stop.set())` can hang a process for good: Event.set
takes the event's lock (a plain Lock), and Python runs a handler between two bytecodes
of whatever the main thread was doing, including the first handler's own Event.set. A
second signal there (SIGINT then SIGTERM, as a launcher that stops a run sends them)
waits for a lock its own thread holds. A composed run hit that way stayed alive, stuck in
four nested handlers, until it was killed. Pure: no rclpy.
"""

from __future__ import annotations

import faulthandler
import signal
import sys
import threading


def setter(event: threading.Event):
    """A handler for signal.signal that sets `event`, once; a signal that lands while it is
    setting it returns at once."""
    busy = [False]

    def handler(*_):
        if busy[0] or event.is_set():
            return
        busy[0] = True
        try:
            event.set()
        finally:
            busy[0] = False

    return handler


def stop_on(event: threading.Event, signals=(signal.SIGINT, signal.SIGTERM)) -> dict:
    """Install `setter(event)` for `signals`; returns the previous handlers, to put back."""
    handler = setter(event)
    return {sig: signal.signal(sig, handler) for sig in signals}


def interruptible() -> None:
    """SIGINT stops this process even when it was started with SIGINT ignored.

    A shell without job control starts a background job (`cmd &` in a script, a CI
    runner's step) with SIGINT and SIGQUIT ignored, and Python then installs no
    KeyboardInterrupt handler. The project's processes are stopped by SIGINT, by a user's
    Ctrl-C or `kill -INT` and by the launcher stopping its children, so each one takes it
    back, as `ros2 launch` does; a handler of its own that a process already has is kept.
    Call it from the main thread, first thing.
    """
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def stacks_on_request(sig: int = signal.SIGUSR1) -> bool:
    """`kill -USR1 PID` prints the Python stack of every thread of this process to its standard
    error, and a fatal signal (SIGSEGV, SIGABRT, ...) prints them before the process dies
    (faulthandler). True if installed: not when standard error is no file (a caller that captured
    it), nor from another thread than the main one.

    The stacks are printed by a Python handler, so with the interpreter held: faulthandler's own
    handler of a signal reads the other threads' frames while they run, and a frame freed under
    it crashed the process (SIGSEGV, about one request in 40). A main thread inside a native call
    answers when the call returns; one that never returns does not (at shutdown,
    `runtime.bound_shutdown` prints the stacks of a process stuck so)."""
    try:
        faulthandler.enable(file=sys.stderr, all_threads=True)
    except (AttributeError, ValueError, OSError, RuntimeError):  # no fileno (io.StringIO), a closed stream
        return False

    def dump(*_):
        try:
            faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
        except (ValueError, OSError, RuntimeError):  # standard error closed since
            pass

    try:
        signal.signal(sig, dump)
    except ValueError:  # not the main thread: only it may set a handler
        return False
    return True
