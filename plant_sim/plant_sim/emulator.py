"""An emulated motor-driver board of the 4-segment robot, behind a pseudo-terminal.

It speaks plant_sim/PROTOCOL.md. Per segment, a back-drivable motor under PD
control (torque and angle limits) winds the tendon: the RTS resting length is
L = L_bar - r * angle. The body is the simulated chain (N = 5 masses, five
prolegs, optional low-friction tape on segments 1 and 2). Each photoreflector
reads offset + gain * shear of its mass, with noise, quantised to 12 bits.
The motors are back-drivable: the compressed body pushes back on the tendon
(tension k * (L_bar - l), l the segment's actual length, k of eq. 2.1), a torque
radius * tension that unwinds the pulley, so under load the angle droops below
its command (by backdrive * k * r^2 / kp of it at rest) and relaxed motors let the
body spring back to full length.
Without a COMMAND for `command_timeout` the board holds its angles (or relaxes:
no torque) and raises the COMMAND_TIMEOUT flag. Emulator-only: a BODY frame
(type 0x40, f32 mass positions) gives tests the ground truth.

The port is a new /dev/pts/N each time; `link` makes a stable symlink to it (like
socat's link= or udev's /dev/serial/by-id), so a restarted board is found again
at the same path.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import struct
import termios
import threading
import time
import tty
from dataclasses import dataclass

import numpy as np

from . import chain, protocol as p
from .backend import BodyReading, SimulatedChain
from .errors import ParameterError


@dataclass
class RobotSpec:
    """The emulated robot and its board: geometry (cm, rad), motor control, body, sensors, link timing and
    fault injection."""

    n_segments: int = 4
    L_bar: float = 0.5  # cm
    radius: float = 0.05  # cm of tendon per rad of pulley
    angle_min: float = 0.0
    angle_max: float = 6.0  # rad: L from 0.5 down to 0.2 cm
    kp: float = 400.0  # PD on the pulley angle (per unit inertia)
    kd: float = 40.0
    accel_max: float = 2000.0  # rad/s^2, the torque limit
    backdrive: float = 80.0  # pulley acceleration per unit tendon torque (rad/s^2 per g cm^2 s^-2); 0: rigid
    p: float = 10.0
    tape: bool = False  # low-friction tape on the prolegs of segments 1 and 2 (alpha_1 = alpha_2 = 0)
    reading_offset: float = 2048.0
    reading_gain: float = 400.0  # counts per g cm s^-2
    noise: float = 2.0  # counts (std)
    sensor_rate_hz: int = 200
    command_timeout_ms: int = 250
    relax_on_timeout: bool = False
    firmware_version: int = 0x0100
    seed: int = 0
    corrupt_every: int = 0  # fault injection: flip a byte in every n-th frame sent (0: never)
    body: chain.ChainParams | None = None  # the body's physics (masses, springs, grip); None: p on every mass


class RobotEmulator:
    """An emulated board (of `spec`; the 4-segment robot by default) on a pseudo-terminal: a bridge opens
    `port` (the `link` symlink if given). `start` runs it in a thread, `stop` ends it."""

    def __init__(self, spec: RobotSpec | None = None, link: str | None = None) -> None:
        self.spec = s = spec or RobotSpec()
        n = s.n_segments + 1
        params = s.body or chain.ChainParams(alpha=(s.p,) * n)
        if params.n_masses != n:
            raise ParameterError("body", params.n_masses, f"a {s.n_segments}-segment board drives {n} masses")
        alpha = list(params.alpha)
        if s.tape:
            alpha[1] = alpha[2] = 0.0
        self.body = SimulatedChain(params.with_alpha(tuple(alpha)))
        self.angle = np.zeros(s.n_segments)
        self.omega = np.zeros(s.n_segments)
        self.target = np.zeros(s.n_segments)
        self.rng = np.random.default_rng(s.seed)
        self.decoder = p.Decoder()
        self.seq = 0
        self.last_command = None  # monotonic time
        self.last_command_seq = 0
        self.flags = p.MOTORS_ENABLED
        self.bad_frames_reported = 0  # the bad-frame count in the last STATUS
        self.commands = 0
        self.t0 = time.monotonic()
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.pty = os.ttyname(self.slave)
        self.link = link
        if link is not None:  # atomically, so a bridge never sees the path missing between two boards
            tmp = f"{link}.{os.getpid()}.tmp"
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            os.symlink(self.pty, tmp)
            os.replace(tmp, link)
        self.port = link or self.pty  # what a bridge opens
        os.set_blocking(self.master, False)
        self._stop = threading.Event()
        self.thread: threading.Thread | None = None
        self.body.start(self.lengths())

    # ------------------------------------------------------------------ device model
    def lengths(self) -> np.ndarray:
        """The RTS resting lengths the pulley angles give, L = L_bar - radius * angle (cm), one per
        segment."""
        return self.spec.L_bar - self.spec.radius * self.angle

    def _motors(self, dt: float) -> None:
        s = self.spec
        timed_out = self.last_command is None or time.monotonic() - self.last_command > s.command_timeout_ms / 1e3
        if self.last_command is not None and timed_out:
            self.flags |= p.COMMAND_TIMEOUT
        if timed_out and s.relax_on_timeout:
            acc = -s.kd * self.omega
        else:
            acc = s.kp * (self.target - self.angle) - s.kd * self.omega
        tension = self.body.params.k * np.maximum(s.L_bar - chain.lengths(self.body.state.x)[0], 0.0)
        acc = acc - s.backdrive * s.radius * tension
        acc = np.clip(acc, -s.accel_max, s.accel_max)
        self.omega += dt * acc
        self.angle += dt * self.omega
        hit = (self.angle < s.angle_min) | (self.angle > s.angle_max)
        self.angle = np.clip(self.angle, s.angle_min, s.angle_max)
        self.omega[hit] = 0.0

    def _send(self, msg_type: int, payload: bytes) -> None:
        frame = bytearray(p.encode(msg_type, self.seq, payload))
        if self.spec.corrupt_every and self.seq % self.spec.corrupt_every == 0:
            frame[len(frame) // 2] ^= 0x5A
        try:
            os.write(self.master, bytes(frame))
        except (BlockingIOError, OSError):
            return  # nobody reading: the bytes are dropped, as on a real line
        self.seq = (self.seq + 1) & 0xFFFF

    def _receive(self) -> None:
        # only what is waiting: Linux's read of an empty pty waits for the kernel's tty buffer work,
        # which a loaded machine can leave unscheduled for seconds (a board's UART never blocks)
        try:
            waiting = struct.unpack("i", fcntl.ioctl(self.master, termios.FIONREAD, b"\0\0\0\0"))[0]
            data = os.read(self.master, min(waiting, 4096)) if waiting else b""
        except (BlockingIOError, OSError):
            return
        for f in self.decoder.feed(data):
            if f.type == p.HELLO:
                self._send(p.HELLO_ACK, p.pack_hello_ack(p.HelloAck(
                    p.VERSION, self.spec.firmware_version, self.spec.n_segments, self.spec.sensor_rate_hz,
                    self.spec.command_timeout_ms)))
            elif f.type == p.COMMAND:
                try:
                    angles = np.array(p.unpack_command(f.payload))
                except p.ProtocolError:
                    self.decoder.bad_frames += 1
                    continue
                if len(angles) != self.spec.n_segments or not np.all(np.isfinite(angles)):
                    self.decoder.bad_frames += 1
                    continue
                clamped = np.clip(angles, self.spec.angle_min, self.spec.angle_max)
                if np.any(clamped != angles):
                    self.flags |= p.AT_LIMIT
                else:
                    self.flags &= ~p.AT_LIMIT
                self.target = clamped
                self.last_command = time.monotonic()
                self.last_command_seq = f.seq
                self.flags &= ~p.COMMAND_TIMEOUT
                self.commands += 1

    def sensor_payload(self, r: BodyReading) -> bytes:
        """The SENSOR payload for reading `r`: board time, pulley angles, one photoreflector reading per
        segment (offset + gain * shear of mass k, with noise, clipped to 12 bits) and the status flags."""
        s = self.spec
        shear = r.friction_force[: s.n_segments]  # segment k's proleg: mass k
        raw = s.reading_offset + s.reading_gain * shear + self.rng.normal(0, s.noise, s.n_segments)
        readings = tuple(int(v) for v in np.clip(np.round(raw), 0, 4095))
        t_us = int((time.monotonic() - self.t0) * 1e6)
        return p.pack_sensor(p.Sensor(t_us, tuple(float(a) for a in self.angle), readings, self.status_flags()))

    def status_flags(self) -> int:
        """The flags, with BAD_FRAME_SEEN while a bad frame has come in since the last STATUS."""
        return self.flags | (p.BAD_FRAME_SEEN if self.decoder.bad_frames > self.bad_frames_reported else 0)

    # ------------------------------------------------------------------ loop
    def run(self, duration: float | None = None) -> None:
        """The board's loop, one physics step at a time on the wall clock: take frames, drive the motors and
        the body, send SENSOR and BODY at the sensor rate and STATUS on a flag change and once a second; until
        `stop`, or for `duration` seconds."""
        dt = self.body.params.dt
        every = max(1, round(1.0 / (self.spec.sensor_rate_hz * dt)))
        next_t = time.monotonic()
        step = 0
        last_flags = None
        start = next_t
        while not self._stop.is_set() and (duration is None or time.monotonic() - start < duration):
            self._receive()
            self._motors(dt)
            self.body.write(self.lengths())
            self.body.update(dt)
            step += 1
            if step % every == 0:
                reading = self.body.read()  # once per report: SENSOR and BODY come from the same instant
                self._send(p.SENSOR, self.sensor_payload(reading))
                self._send(p.BODY, p.pack_body(reading.position))
            # STATUS when a flag changes (BAD_FRAME_SEEN aside: it is cleared by the STATUS), and at 1 Hz
            if self.flags != last_flags or step % (every * self.spec.sensor_rate_hz) == 0:
                self._send(p.STATUS, p.pack_status(self.status_flags(), self.decoder.bad_frames,
                                                   self.last_command_seq))
                self.bad_frames_reported = self.decoder.bad_frames
                last_flags = self.flags
            next_t += dt
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.1:  # far behind: do not try to catch up
                next_t = time.monotonic()

    def start(self) -> "RobotEmulator":
        """Run the board in a daemon thread; returns the emulator."""
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()
        return self

    def stop(self) -> None:
        """End the loop, remove the `link` symlink if it still points at this board, and close the
        pseudo-terminal."""
        self._stop.set()
        if self.thread is not None:
            self.thread.join(timeout=2.0)
        if self.link is not None and os.path.islink(self.link) and os.readlink(self.link) == self.pty:
            os.unlink(self.link)  # the board is gone: so is its path (a later board may have taken it)
        os.close(self.master)
        os.close(self.slave)
