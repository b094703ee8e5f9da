"""Does a board keep the contract of PROTOCOL.md? The check a firmware author runs.

`caterpillar check-board PORT` talks to a board (real, or the emulator) the way the
bridge does and checks each clause of the protocol, one line per clause with what
was measured. It moves the motors: to mid-range, to the top of the range, and back
to rest (angle_min of the calibration, full length), so run it with the robot free.

    handshake          HELLO_ACK with protocol 1 and the configured segment count
    hello              every HELLO answered, round trip p99 < 50 ms (or the bound given)
    sensor frames      n per SENSOR = segment count; board time increasing
    stream clean       no bad frames and no sequence gaps from the board
    command applied    the encoders reach a mid-range command (within 5 % of the range) in 2 s
    clamping           a command beyond the range: AT_LIMIT set, encoders stay inside the range
    bad frame ignored  a COMMAND with a bad CRC moves nothing and is counted (STATUS or BAD_FRAME_SEEN)
    command timeout    no COMMAND for the advertised timeout: COMMAND_TIMEOUT within 100 ms of it;
                       cleared within 100 ms of the next COMMAND
    status             STATUS at least once a second, with the sequence of the last command applied
    command latency    COMMAND -> next SENSOR p50 / p99 (measured, not judged)
    sensor rate        SENSOR frames at the advertised rate (within 10 %), over the whole check

Pure Python on top of SerialBackend; no ROS.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from . import protocol as p
from .serial_backend import Calibration, HardwareError, SerialBackend


@dataclass
class Check:
    """One clause checked: its name, PASS or FAIL (None: INFO, a measurement) and what was measured."""

    name: str
    ok: bool | None  # None: a measurement, not judged
    detail: str

    def __post_init__(self) -> None:
        if self.ok is not None:
            self.ok = bool(self.ok)  # numpy comparisons give numpy bools

    def line(self) -> str:
        """The report line: PASS, FAIL or INFO, the name and the detail."""
        mark = {True: "PASS", False: "FAIL", None: "INFO"}[self.ok]
        return f"{mark}  {self.name:<18} {self.detail}"


class _Probe:
    """The board's frames, timed on arrival."""

    def __init__(self, hw: SerialBackend) -> None:
        self.hw = hw
        self.sensors: list[tuple[float, p.Sensor]] = []
        self.statuses: list[tuple[float, tuple[int, int, int]]] = []
        self.wrong_n = 0

    def poll(self) -> list[p.Frame]:
        frames = self.hw.poll()
        now = time.monotonic()
        for f in frames:
            try:
                if f.type == p.SENSOR:
                    s = p.unpack_sensor(f.payload)
                    self.sensors.append((now, s))
                    self.wrong_n += len(s.angles) != self.hw.n
                elif f.type == p.STATUS:
                    self.statuses.append((now, p.unpack_status(f.payload)))
            except p.ProtocolError:
                pass  # counted by the backend as a bad frame
        return frames

    def run_for(self, seconds: float, command=None) -> None:
        """Poll for `seconds`, sending `command` (pulley angles) every 5 ms if given."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if command is not None:
                self.command(command)
            self.poll()
            time.sleep(0.005)

    def command(self, angles) -> None:
        self.hw.send(p.COMMAND, p.pack_command(angles))

    def angles(self) -> np.ndarray:
        return np.array(self.sensors[-1][1].angles) if self.sensors else np.full(self.hw.n, np.nan)

    def flags_since(self, t: float) -> int:
        flags = 0
        for when, s in self.sensors:
            if when >= t:
                flags |= s.status
        for when, st in self.statuses:
            if when >= t:
                flags |= st[0]
        return flags

    def first_flag_after(self, t: float, flag: int, present: bool = True) -> float | None:
        times = [when for when, s in self.sensors if when >= t and bool(s.status & flag) == present]
        times += [when for when, st in self.statuses if when >= t and bool(st[0] & flag) == present]
        return min(times) if times else None


@dataclass
class _Bench:
    """What every clause's check uses: the board, the probe on it, its handshake, the calibrated range."""

    hw: SerialBackend
    probe: "_Probe"
    t_begin: float
    rest: np.ndarray
    mid: np.ndarray
    hi: np.ndarray
    tol: np.ndarray
    round_trip_ms: float = 50.0

    @property
    def ack(self):
        """The board's handshake answer."""
        return self.hw.ack


def check_board(port: str, n_segments: int = 4, calibration: Calibration | None = None,
                round_trip_ms: float = 50.0) -> list[Check]:
    """Check the board on `port` against PROTOCOL.md: one Check per clause, in the order of the module
    docstring. It moves the motors. A failed handshake gives that one Check; a link that fails later adds a
    failed "link" Check after the clauses run so far. The port is closed at the end. `round_trip_ms`: the
    hello clause's bound on the p99 round trip (PROTOCOL.md's 50 ms; more for a link with a latency of
    its own)."""
    cal = calibration or Calibration.default(n_segments)
    t_begin = time.monotonic()
    try:
        hw = SerialBackend(port, n_segments, cal)
    except HardwareError as exc:
        return [Check("handshake", False, str(exc))]
    a = hw.ack
    results = [Check("handshake", True, f"protocol {a.protocol_version}, firmware {a.firmware_version:#06x}, "
                                        f"{a.n_segments} segments, sensor rate {a.sensor_rate_hz} Hz, "
                                        f"command timeout {a.command_timeout_ms} ms")]
    lo, hi = np.asarray(cal.angle_min), np.asarray(cal.angle_max)
    bench = _Bench(hw, _Probe(hw), t_begin, rest=lo, mid=(lo + hi) / 2, hi=hi, tol=0.05 * (hi - lo),
                   round_trip_ms=round_trip_ms)
    try:
        for clause in CLAUSES:
            results += clause(bench)
        bench.probe.run_for(0.5, command=bench.rest)
    except HardwareError as exc:
        results.append(Check("link", False, str(exc)))
    finally:
        hw.close()
    return results


def _hello(b: _Bench) -> list[Check]:
    """Round trips: 20 HELLOs, each answered within 200 ms, p99 under the bound (50 ms)."""
    rtts, unanswered = [], 0
    for _ in range(20):
        t0 = time.monotonic()
        b.hw.send(p.HELLO, p.pack_hello())
        while not any(f.type == p.HELLO_ACK for f in b.probe.poll()):
            if time.monotonic() - t0 > 0.2:
                unanswered += 1
                break
        else:
            rtts.append(time.monotonic() - t0)
    r = np.array(rtts or [np.inf]) * 1e3
    return [Check("hello", unanswered == 0 and np.percentile(r, 99) < b.round_trip_ms,
                  f"{len(rtts)}/20 answered, round trip p50 {np.median(r):.1f} ms, p99 {np.percentile(r, 99):.1f} ms")]


def _sensor_stream(b: _Bench) -> list[Check]:
    """The sensor stream at rest for 1 s: every frame of the right size, the board's time increasing."""
    probe = b.probe
    n_before = len(probe.sensors)
    probe.run_for(1.0, command=b.rest)
    stream = probe.sensors[n_before:]
    board_t = [s.board_time_us for _, s in stream]
    increasing = all(y > x for x, y in zip(board_t, board_t[1:]))
    return [Check("sensor frames", probe.wrong_n == 0 and increasing and len(stream) > 0,
                  f"{probe.wrong_n} with a wrong segment count; board time "
                  f"{'increasing' if increasing else 'NOT increasing'}")]


def _command_applied(b: _Bench) -> list[Check]:
    """A COMMAND moves the encoders to mid-range within 2 s."""
    probe, mid = b.probe, b.mid
    t0 = time.monotonic()
    reached = None
    while time.monotonic() - t0 < 2.0:
        probe.run_for(0.02, command=mid)
        if np.all(np.abs(probe.angles() - mid) <= b.tol):
            reached = time.monotonic() - t0
            break
    return [Check("command applied", reached is not None,
                  f"mid-range reached in {reached:.2f} s" if reached is not None else
                  f"encoders {np.round(probe.angles(), 3).tolist()} after 2 s, commanded {np.round(mid, 3).tolist()}")]


def _clamping(b: _Bench) -> list[Check]:
    """A command beyond angle_max is clamped (the encoders stay within tolerance) and flagged AT_LIMIT."""
    probe = b.probe
    t0 = time.monotonic()
    probe.run_for(0.6, command=b.hi + 1.0)
    peak = max(np.max(np.array(s.angles) - b.hi) for when, s in probe.sensors if when >= t0)
    at_limit = bool(probe.flags_since(t0) & p.AT_LIMIT)
    probe.run_for(0.6, command=b.mid)  # back to mid-range
    return [Check("clamping", at_limit and peak <= b.tol.max(),
                  f"AT_LIMIT {'set' if at_limit else 'NOT set'}; encoders at most {peak:+.3f} rad beyond angle_max")]


def _bad_frame(b: _Bench) -> list[Check]:
    """A frame with a bad CRC is dropped (the encoders do not move) and counted in STATUS."""
    hw, probe = b.hw, b.probe
    bad_before = hw.stats.board_bad_frames
    before = probe.angles()
    t0 = time.monotonic()
    frame = bytearray(p.encode(p.COMMAND, hw.seq, p.pack_command(b.hi)))
    frame[-1] ^= 0xFF  # the CRC
    hw.port.write(bytes(frame))
    probe.run_for(min(0.15, 0.5 * b.ack.command_timeout_ms / 1e3))  # well within the command timeout
    moved = float(np.max(np.abs(probe.angles() - before)))
    probe.run_for(1.1, command=b.mid)  # one STATUS at least
    counted = hw.stats.board_bad_frames > bad_before or bool(probe.flags_since(t0) & p.BAD_FRAME_SEEN)
    return [Check("bad frame ignored", moved <= b.tol.max() and counted,
                  f"encoders moved {moved:.3f} rad; {'counted' if counted else 'NOT counted'} "
                  f"(STATUS bad frames {bad_before} -> {hw.stats.board_bad_frames})")]


def _command_timeout(b: _Bench) -> list[Check]:
    """COMMAND_TIMEOUT is set when commands stop for the advertised timeout, and cleared by the next one."""
    probe, a = b.probe, b.ack
    timeout = a.command_timeout_ms / 1e3
    probe.command(b.mid)
    t_last = time.monotonic()
    probe.run_for(timeout + 0.3)
    t_flag = probe.first_flag_after(t_last, p.COMMAND_TIMEOUT)
    t_resume = time.monotonic()
    probe.run_for(0.3, command=b.mid)
    t_clear = probe.first_flag_after(t_resume, p.COMMAND_TIMEOUT, present=False)
    set_ok = t_flag is not None and timeout - 0.02 <= t_flag - t_last <= timeout + 0.1
    clear_ok = t_clear is not None and t_clear - t_resume <= 0.1
    return [Check("command timeout", set_ok and clear_ok,
                  (f"flag after {(t_flag - t_last) * 1e3:.0f} ms (timeout {a.command_timeout_ms} ms)"
                   if t_flag is not None else "flag NOT set") + "; " +
                  (f"cleared {(t_clear - t_resume) * 1e3:.0f} ms after the next COMMAND"
                   if t_clear is not None else "NOT cleared"))]


def _command_latency(b: _Bench) -> list[Check]:
    """COMMAND -> next SENSOR, 50 times (measured, not judged)."""
    probe = b.probe
    lat = []
    for _ in range(50):
        n0 = len(probe.sensors)
        t0 = time.monotonic()
        probe.command(b.mid)
        while len(probe.sensors) == n0 and time.monotonic() - t0 < 0.5:
            probe.poll()
        lat.append(time.monotonic() - t0)
    lat_ms = np.array(lat) * 1e3
    return [Check("command latency", None, f"COMMAND -> next SENSOR p50 {np.median(lat_ms):.1f} ms, "
                                           f"p99 {np.percentile(lat_ms, 99):.1f} ms")]


def _status(b: _Bench) -> list[Check]:
    """STATUS at least once a second over the whole check, echoing the last command's sequence."""
    hw, probe = b.hw, b.probe
    probe.command(b.mid)  # the last command; then silence, so every STATUS after it must echo its sequence
    last_seq = (hw.seq - 1) & 0xFFFF
    t0 = time.monotonic()
    probe.run_for(1.1)
    times = [b.t_begin] + [when for when, _ in probe.statuses] + [time.monotonic()]
    gap = max(y - x for x, y in zip(times, times[1:]))
    after = [st[2] for when, st in probe.statuses if when > t0 + 0.05]
    echoed = after[-1] if after else None
    return [Check("status", gap <= 1.2 and echoed == last_seq,
                  f"{len(probe.statuses)} STATUS frames, longest gap {gap:.2f} s; last command "
                  f"applied {echoed} (sent {last_seq})")]


def _sensor_rate(b: _Bench) -> list[Check]:
    """SENSOR frames received from the first to the last of the check (about 6 s) over that time, within
    10 % of the advertised rate: over seconds, a host that read the line late for a moment (a busy
    machine's tty worker) shifts a few frames, not a tenth of them."""
    sensors, a = b.probe.sensors, b.ack
    span = sensors[-1][0] - sensors[0][0] if len(sensors) > 1 else 0.0
    rate = (len(sensors) - 1) / span if span > 0 else 0.0
    return [Check("sensor rate", abs(rate - a.sensor_rate_hz) <= 0.1 * a.sensor_rate_hz,
                  f"{rate:.0f} SENSOR/s over {span:.1f} s, advertised {a.sensor_rate_hz}")]


def _stream_clean(b: _Bench) -> list[Check]:
    """No bad frame and no sequence gap from the board over the whole check."""
    d = b.hw.decoder
    return [Check("stream clean", d.bad_frames == 0 and d.lost_frames == 0,
                  f"{d.bad_frames} bad frames, {d.lost_frames} lost (sequence gaps) "
                  f"from the board over {time.monotonic() - b.t_begin:.1f} s")]


# the clauses after the handshake, in PROTOCOL.md's (and the module docstring's) order
CLAUSES = (_hello, _sensor_stream, _command_applied, _clamping, _bad_frame, _command_timeout, _command_latency,
           _status, _sensor_rate, _stream_clean)
