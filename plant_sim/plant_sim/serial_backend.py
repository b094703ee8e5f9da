"""The hardware backend: the robot's motor-driver board over a serial port (pyserial).

Same interface as SimulatedChain (plant_sim.backend), real time only. Resting
lengths are turned into pulley angles and readings into shear by a calibration
(per segment: L = L_bar - radius * angle; per sensor: shear = (reading - offset) / gain),
commands are clamped to the actuator range, bad frames are counted and dropped,
and a board that stops reporting is an error that names the port.

Reconnect (`reconnect_timeout` > 0): a broken link (a read or write error, or no
SENSOR for `sensor_timeout`) closes the port and raises LinkLost; each later call
to write() or update() tries, at most every `retry_period`, to open the same path
again and repeat the handshake (a board that was unplugged and plugged in, or
rebooted). When that succeeds the run goes on; when the link stays down longer
than `reconnect_timeout`, the call raises HardwareError. A stable path
(/dev/serial/by-id/..., or the emulator's --link) is what makes "the same port"
findable again.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass

import numpy as np

from . import protocol as p
from .backend import BodyReading
from .errors import CaterpillarError, ParameterError

RATE_MAX = 60.0  # rad/s
REST_TIMEOUT = 1.0  # s: how long `rest` commands the rest angles at most (the full 6-rad range takes 0.1 s)
REST_TOLERANCE = 0.05  # rad: the sensed angles are at rest within this
UNSENT_LIMIT = 4096  # bytes, 150 four-segment commands (1.5 s at 100 Hz): a board that leaves them is not reading


class HardwareError(CaterpillarError, RuntimeError):
    """The board is absent, incompatible or silent; the message names the port."""


class LinkLost(HardwareError):
    """The link is down and the backend is trying to get it back (reconnect_timeout > 0)."""


class IncompatibleBoard(HardwareError):
    """The board answered the handshake with another protocol version or segment count."""


@dataclass
class Calibration:
    """Per segment, pulley angle to resting length (L = L_bar - radius * angle), the angle range and the rate
    limit; per photoreflector, reading to shear (shear = (reading - offset) / gain)."""

    L_bar: list[float]  # per segment: resting length at angle 0 (cm)
    radius: list[float]  # per segment: cm of tendon per rad
    angle_min: list[float]
    angle_max: list[float]
    offset: list[float]  # per sensor: reading at zero shear (counts)
    gain: list[float]  # per sensor: counts per g cm s^-2
    # per segment: the fastest the motor follows (rad/s); commands change no faster. The default is the
    # emulated PD motor's, kp / kd x its 6 rad range; the gait needs up to about 25 (robot waveform)
    rate_max: list[float] | None = None

    def __post_init__(self) -> None:
        if self.rate_max is None:
            self.rate_max = [RATE_MAX] * len(self.L_bar)

    @classmethod
    def load(cls, path: str, n: int) -> "Calibration":
        """The calibration in the YAML file `path` (rate_max optional), checked for `n` segments;
        ParameterError if it cannot be read or is invalid."""
        import yaml

        try:
            data = yaml.safe_load(open(path).read())
            cal = cls(**{k: [float(v) for v in data[k]] for k in
                         ("L_bar", "radius", "angle_min", "angle_max", "offset", "gain", "rate_max")
                         if k != "rate_max" or k in data})
        except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
            raise ParameterError("calibration", path, f"cannot read the calibration file: {exc}") from None
        cal.check(n)
        return cal

    def save(self, path: str) -> None:
        """Write this calibration to the YAML file `path`, after a comment on the conversions."""
        import dataclasses

        import yaml

        with open(path, "w") as fh:
            fh.write("# caterpillar calibration: per segment L = L_bar - radius * angle (cm, rad);\n"
                     "# per photoreflector shear = (reading - offset) / gain (g cm s^-2)\n")
            yaml.safe_dump(dataclasses.asdict(self), fh, sort_keys=False)

    @classmethod
    def default(cls, n: int) -> "Calibration":
        """The emulator's calibration for `n` segments (RobotSpec's defaults): L_bar 0.5 cm, radius 0.05
        cm/rad, angles 0 to 6 rad, offset 2048, gain 400 counts per g cm s^-2."""
        return cls([0.5] * n, [0.05] * n, [0.0] * n, [6.0] * n, [2048.0] * n, [400.0] * n)

    def check(self, n: int) -> None:
        """ParameterError unless every field has `n` finite values, the gains are non-zero, the radii and
        rate_max positive, and each angle_min is at most its angle_max."""
        for name in ("L_bar", "radius", "angle_min", "angle_max", "offset", "gain", "rate_max"):
            values = getattr(self, name)
            if len(values) != n:
                raise ParameterError(f"calibration.{name}", values, f"needs {n} values (one per segment)")
            if not all(math.isfinite(v) for v in values):
                raise ParameterError(f"calibration.{name}", values, "must be finite")
        if any(g == 0 for g in self.gain) or any(r <= 0 for r in self.radius):
            raise ParameterError("calibration", self, "gains must be non-zero and radii > 0")
        if any(lo > hi for lo, hi in zip(self.angle_min, self.angle_max)) or any(r <= 0 for r in self.rate_max):
            raise ParameterError("calibration", self, "each angle_min must be <= its angle_max, and rate_max > 0")


@dataclass
class LinkStats:
    """Counters of the link to the board, and when SENSOR frames arrived (monotonic s)."""

    frames: int = 0
    sensor_frames: int = 0
    commands: int = 0
    board_flags: int = 0
    first_sensor_at: float | None = None
    last_sensor_at: float | None = None
    board_bad_frames: int = 0  # bad frames the board has received (its last STATUS)
    reconnects: int = 0
    down_s: float = 0.0  # total time the link was down
    clamped_range: int = 0  # segment commands outside the actuator range, clamped to it
    clamped_rate: int = 0  # segment commands that changed faster than rate_max, slowed to it


class SerialBackend:
    """The backend of the robot's board on serial port `port` (see the module docstring); it opens the port
    and handshakes at construction, and raises HardwareError (IncompatibleBoard for another protocol version
    or segment count) if that fails."""

    def __init__(self, port: str, n_segments: int, calibration: Calibration | None = None,
                 baudrate: int = 921600, handshake_timeout: float = 2.0, sensor_timeout: float = 0.5,
                 reconnect_timeout: float = 0.0, retry_period: float = 0.25) -> None:
        import serial  # pyserial

        self._serial = serial
        self.port_name = port
        self.baudrate = baudrate
        self.n = n_segments
        self.n_masses = n_segments + 1
        self.cal = calibration or Calibration.default(n_segments)
        self.cal.check(n_segments)
        self.sensor_timeout = sensor_timeout
        self.reconnect_timeout = reconnect_timeout
        self.retry_period = retry_period
        self.decoder = p.Decoder()
        self.seq = 0
        self.stats = LinkStats()
        self.sensor: p.Sensor | None = None
        self.positions = np.full(self.n_masses, np.nan)
        self.alpha = np.full(self.n_masses, np.nan)  # unknown on hardware: the legs are what they are
        self.t = 0.0
        self.port = None
        self._unsent = bytearray()  # bytes of sent frames that the port has not taken yet
        self._last_command: np.ndarray | None = None
        self._last_command_at = time.monotonic()
        self.down_since: float | None = None  # the link is down (reconnecting) since then
        self.down_reason = ""
        self._next_retry = 0.0
        self.ack = self._connect(handshake_timeout)

    @property
    def hardware_id(self) -> str:
        """The serial port's path."""
        return self.port_name

    @property
    def connected(self) -> bool:
        """False while the link is down (and being reconnected)."""
        return self.down_since is None

    def _connect(self, handshake_timeout: float) -> p.HelloAck:
        """Open the port and handshake; a fresh connection (decoder, last sensor report)."""
        try:
            self.port = self._serial.Serial(self.port_name, baudrate=self.baudrate, timeout=0)
            self.port.reset_input_buffer()  # a board that was already talking: start at a frame boundary
        except (self._serial.SerialException, OSError) as exc:
            self.port = None
            raise HardwareError(f"cannot open serial port {self.port_name}: {exc}") from None
        self.decoder.reset()
        self.sensor = None
        self.stats.last_sensor_at = None
        self._last_command = None  # a new connection: the rate limit starts from the sensed angles
        try:
            return self._handshake(handshake_timeout)
        except HardwareError:
            self._close_port()
            raise

    def _lose(self, reason: str) -> None:
        """The link broke: an error, or (reconnect enabled) LinkLost and retries from now on."""
        self._close_port()
        if self.reconnect_timeout <= 0:
            raise HardwareError(reason)
        if self.down_since is None:  # not a failed retry: the outage starts now
            self.down_since = time.monotonic()
            self.down_reason = reason
        self._next_retry = self.down_since + self.retry_period
        raise LinkLost(f"{reason}; reconnecting (for up to {self.reconnect_timeout:g} s)")

    def _ensure_link(self) -> None:
        if self.down_since is None:
            return
        now = time.monotonic()
        down_for = now - self.down_since
        if down_for > self.reconnect_timeout:
            raise HardwareError(f"{self.down_reason}; not back within {self.reconnect_timeout:g} s")
        if now < self._next_retry:
            raise LinkLost(f"{self.port_name}: link down for {down_for:.1f} s")
        try:
            ack = self._connect(handshake_timeout=min(0.5, self.reconnect_timeout))
            self.wait_for_sensor(timeout=0.5)
        except IncompatibleBoard:
            raise
        except HardwareError as exc:
            self._close_port()
            self._next_retry = time.monotonic() + self.retry_period
            raise LinkLost(f"{self.port_name}: link down for {down_for:.1f} s ({exc})") from None
        self.ack = ack
        self.stats.reconnects += 1
        self.stats.down_s += time.monotonic() - self.down_since
        self.down_since = None

    def _close_port(self) -> None:
        if self.port is not None:
            try:
                self.port.close()
            except OSError:
                pass
        self.port = None
        self._unsent.clear()  # a new connection starts at a frame boundary

    # ------------------------------------------------------------------ link
    def send(self, msg_type: int, payload: bytes) -> None:
        """Send one frame of `msg_type` with the next sequence number, without waiting: what the port
        does not take now is kept, in order, for the next send. A write error, or a board that has
        left UNSENT_LIMIT bytes untaken, loses the link (HardwareError, or LinkLost when reconnecting).

        Not pyserial's write: after every write it waits in select() for the port to be writable, and
        Linux's poll of a tty first waits for the kernel's tty buffer work, which a loaded machine can
        leave unscheduled for a second or more."""
        self._unsent += p.encode(msg_type, self.seq, payload)
        self.seq = (self.seq + 1) & 0xFFFF
        try:
            taken = os.write(self.port.fileno(), self._unsent)
        except BlockingIOError:
            taken = 0
        except OSError as exc:
            self._lose(f"serial port {self.port_name}: write failed: {exc}")
        del self._unsent[:taken]
        if len(self._unsent) > UNSENT_LIMIT:
            self._lose(f"board on {self.port_name} takes no bytes ({len(self._unsent)} unsent)")

    def poll(self) -> list[p.Frame]:
        """The frames the board sent since the last poll, without waiting; SENSOR, BODY and STATUS are taken
        in (ones that are not a reading counted as bad frames). LinkLost while the link is down."""
        if self.port is None:
            raise LinkLost(f"{self.port_name}: link down")
        try:
            # only what is waiting (never a read of an empty port: Linux's tty read then waits for the
            # kernel's buffer work, for seconds on a loaded machine)
            waiting = self.port.in_waiting
            data = self.port.read(min(waiting, 65536)) if waiting else b""
        except OSError as exc:
            self._lose(f"serial port {self.port_name}: {exc}")
        frames = self.decoder.feed(data) if data else []
        self.stats.frames += len(frames)
        for f in frames:
            try:
                if f.type == p.SENSOR:
                    s = p.unpack_sensor(f.payload)
                    if len(s.angles) != self.n or not all(math.isfinite(a) for a in s.angles):
                        self.decoder.bad_frames += 1  # a frame intact on the line, but not a reading
                        continue
                    self.sensor = s
                    now = time.monotonic()
                    self.stats.sensor_frames += 1
                    self.stats.last_sensor_at = now
                    self.stats.first_sensor_at = self.stats.first_sensor_at or now
                    self.stats.board_flags = s.status
                elif f.type == p.BODY:
                    pos = np.array(p.unpack_body(f.payload))
                    if len(pos) != self.n_masses:
                        self.decoder.bad_frames += 1
                        continue
                    self.positions = pos
                elif f.type == p.STATUS:
                    self.stats.board_flags, self.stats.board_bad_frames, _ = p.unpack_status(f.payload)
            except p.ProtocolError:
                self.decoder.bad_frames += 1
        return frames

    def _handshake(self, timeout: float, resend: float = 0.2) -> p.HelloAck:
        """HELLO, repeated every `resend` s (a frame can be lost on the line) until HELLO_ACK or `timeout`."""
        deadline = time.monotonic() + timeout
        next_hello = 0.0
        while time.monotonic() < deadline:
            if time.monotonic() >= next_hello:
                self.send(p.HELLO, p.pack_hello())
                next_hello = time.monotonic() + resend
            for f in self.poll():
                if f.type == p.HELLO_ACK:
                    try:
                        ack = p.unpack_hello_ack(f.payload)
                    except p.ProtocolError:
                        self.decoder.bad_frames += 1
                        continue
                    if ack.protocol_version != p.VERSION:
                        raise IncompatibleBoard(f"board on {self.port_name} speaks protocol {ack.protocol_version}, "
                                            f"this bridge {p.VERSION}")
                    if ack.n_segments != self.n:
                        raise IncompatibleBoard(f"board on {self.port_name} reports {ack.n_segments} segments, "
                                            f"the configuration has {self.n}: refusing it")
                    return ack
            time.sleep(0.005)
        raise HardwareError(f"no answer to HELLO from {self.port_name} within {timeout:g} s")

    # ------------------------------------------------------------------ backend interface
    def angles_for(self, L) -> np.ndarray:
        """The pulley angles (rad) for resting lengths L (cm), clamped to the calibration's range."""
        c = self.cal
        angles = (np.asarray(c.L_bar) - np.asarray(L, dtype=float)) / np.asarray(c.radius)
        return np.clip(angles, c.angle_min, c.angle_max)

    def start(self, resting_lengths) -> None:
        """Command the first lengths and wait for a sensor report taken after them."""
        self.write(resting_lengths)
        self.wait_for_sensor()

    def write(self, resting_lengths) -> None:
        """Command resting lengths (n_segments finite values, cm) as pulley angles limited by `limit`,
        reconnecting first if the link is down; ParameterError for bad lengths."""
        L = np.asarray(resting_lengths, dtype=float).reshape(-1)
        if L.shape != (self.n,) or not np.all(np.isfinite(L)):
            raise ParameterError("resting_lengths", list(L), f"need {self.n} finite values")
        self._ensure_link()
        self.send(p.COMMAND, p.pack_command(self.limit(L)))
        self.stats.commands += 1

    def limit(self, resting_lengths) -> np.ndarray:
        """The pulley angles for these lengths, clamped to the actuator range and changed from the last
        command (or, first, from the sensed angles) no faster than rate_max; both clamps are counted."""
        c = self.cal
        raw = (np.asarray(c.L_bar) - np.asarray(resting_lengths, dtype=float)) / np.asarray(c.radius)
        angles = self.angles_for(resting_lengths)
        self.stats.clamped_range += int(np.count_nonzero(angles != raw))
        now = time.monotonic()
        ref = self._last_command
        if ref is None and self.sensor is not None:
            ref = np.array(self.sensor.angles)
        if ref is not None:
            step = np.asarray(c.rate_max) * min(max(now - self._last_command_at, 0.001), 0.1)
            limited = np.clip(angles, ref - step, ref + step)
            self.stats.clamped_rate += int(np.count_nonzero(limited != angles))
            angles = limited
        self._last_command, self._last_command_at = angles, now
        return angles

    def update(self, dt: float) -> None:
        """Real time: take what the board has sent; a silent board is an error (or LinkLost)."""
        self.t += dt
        self._ensure_link()
        self.poll()
        last = self.stats.last_sensor_at
        if last is not None and time.monotonic() - last > self.sensor_timeout:
            self._lose(f"board on {self.port_name} silent for {time.monotonic() - last:.2f} s "
                       f"(timeout {self.sensor_timeout:g} s)")

    def wait_for_sensor(self, timeout: float = 1.0) -> p.Sensor:
        """Poll until a new SENSOR frame arrives and return it; HardwareError if none within `timeout` s."""
        deadline = time.monotonic() + timeout
        n0 = self.stats.sensor_frames
        while self.stats.sensor_frames == n0:
            if time.monotonic() > deadline:
                raise HardwareError(f"no SENSOR frame from {self.port_name} within {timeout:g} s")
            self.poll()
            time.sleep(0.001)
        return self.sensor

    def read(self) -> BodyReading:
        """The last sensor report as a BodyReading: shear and lengths by the calibration, positions from BODY
        frames (NaN without them), velocity, alpha and mu NaN. LinkLost while the link is down, HardwareError
        before the first report."""
        if not self.connected:
            raise LinkLost(f"{self.port_name}: link down")
        if self.sensor is None:
            raise HardwareError(f"no sensor report from {self.port_name} yet")
        c = self.cal
        angles = np.array(self.sensor.angles)
        readings = np.array(self.sensor.readings, dtype=float)
        shear = (readings - np.asarray(c.offset)) / np.asarray(c.gain)
        L = np.asarray(c.L_bar) - np.asarray(c.radius) * angles
        nan_m = np.full(self.n_masses, np.nan)
        return BodyReading(t=self.t, segment_shear=shear, position=self.positions.copy(), velocity=nan_m.copy(),
                           alpha=self.alpha.copy(), friction_coefficient=nan_m.copy(),
                           friction_force=np.concatenate([shear, [np.nan]]), length=L, resting_length=L)

    def resume(self, position, velocity, resting_lengths, t: float) -> bool:
        """False: the robot's body is where it is; the bridge starts again (the board was re-checked by the
        handshake when this backend was made)."""
        return False

    def rest(self, timeout: float = REST_TIMEOUT, tolerance: float = REST_TOLERANCE) -> str:
        """Command the rest angles (0 rad, or the nearest the calibration allows: every segment at
        full length, no tension in its tendon), rate-limited as every command, until the sensed
        angles are within `tolerance` rad of them or `timeout` s have passed; say which. A link
        that is down cannot be commanded: the board's own command timeout then holds or relaxes."""
        if self.port is None:
            return (f"motors not commanded to rest (the link to {self.port_name} is down): the board's command "
                    "timeout holds or relaxes them")
        c = self.cal
        target = np.clip(0.0, c.angle_min, c.angle_max)
        L = np.asarray(c.L_bar) - np.asarray(c.radius) * target
        deadline = time.monotonic() + timeout
        try:
            while True:
                self.write(L)
                self.poll()
                error = np.abs(np.array(self.sensor.angles) - target).max() if self.sensor else np.inf
                if error <= tolerance:
                    return f"motors at rest on {self.port_name} (within {error:.3f} rad)"
                if time.monotonic() > deadline:
                    return (f"motors commanded to rest on {self.port_name}, {error:.3f} rad from it after "
                            f"{timeout:g} s")
                time.sleep(0.01)
        except HardwareError as exc:
            return f"motors not commanded to rest ({exc}): the board's command timeout holds or relaxes them"

    def set_alpha(self, mass: int, alpha: float) -> float:
        """Refused with ParameterError: the robot's grip is mechanical (tape on the prolegs)."""
        raise ParameterError("alpha", alpha, "the robot's grip is mechanical (tape on the prolegs), not settable")

    def link_stats(self) -> dict[str, int]:
        """Frames the bridge dropped (bad) or never saw (sequence gaps), and reconnects."""
        return {"bad_frames": self.decoder.bad_frames, "lost_frames": self.decoder.lost_frames,
                "reconnects": self.stats.reconnects, "clamped_range": self.stats.clamped_range,
                "clamped_rate": self.stats.clamped_rate}

    def close(self) -> None:
        """Close the serial port."""
        self._close_port()
