"""The exchange messages (SegmentPhase, SegmentShear) to and from their CDR bytes, pure Python.

A lockstep tick moves about four messages per segment, and rclpy's generated
classes are the dearest part of each delivery here: turning a received sample
into a message object costs 21-26 us (its field setters run in Python), building
and converting one to publish about 15 us. The nodes therefore take these two
types as raw bytes (`raw=True` subscriptions) and publish bytes, read and written
by this module with `struct` at 1-2 us. Nothing else changes: the bytes on the
wire are the ones rclpy would write (the tests hold the two to each other on
random values), so recorders, tools and other nodes see the same messages.

The layout is plain CDR (XCDR1, which rmw_fastrtps writes), offsets counted
after the 4-byte encapsulation header, each primitive aligned to its size:

    int32 stamp.sec, uint32 stamp.nanosec, string frame_id (uint32 length with
    the NUL, the bytes, NUL), uint32 segment, uint64 tick, float64 value(s),
    string run_id

SegmentPhase has two float64 (theta, resting_length), SegmentShear one (shear).
Both byte orders are read (the encapsulation says which); a sample that is not
plain CDR of this shape (truncated, a length past the end, a string that is not
UTF-8) decodes to None, which the nodes count as a malformed input and drop.
"""

from __future__ import annotations

import functools
import struct
from typing import NamedTuple

import numpy as np

CDR_BE, CDR_LE = b"\x00\x00", b"\x00\x01"
_HEAD = {CDR_LE: struct.Struct("<iII"), CDR_BE: struct.Struct(">iII")}  # sec, nanosec, len(frame_id)
_U32 = {CDR_LE: struct.Struct("<I"), CDR_BE: struct.Struct(">I")}
_BODY = {  # segment, (pad to 8), tick, value(s), len(run_id); the pad is computed per message
    (CDR_LE, 1): struct.Struct("<IQdI"), (CDR_BE, 1): struct.Struct(">IQdI"),
    (CDR_LE, 2): struct.Struct("<IQddI"), (CDR_BE, 2): struct.Struct(">IQddI"),
}


class Header(NamedTuple):
    """The std_msgs/Header of a decoded message: frame id and stamp."""

    frame_id: str
    sec: int
    nanosec: int


class Phase(NamedTuple):
    """A decoded SegmentPhase (read by attribute, as inputs.check_phase reads a message)."""

    header: Header
    segment: int
    tick: int
    theta: float
    resting_length: float
    run_id: str


class Shear(NamedTuple):
    """A decoded SegmentShear (read by attribute, as inputs.check_shear reads a message)."""

    header: Header
    segment: int
    tick: int
    shear: float
    run_id: str


def _decode(data: bytes, n_values: int):
    """(header, segment, tick, values, run_id), or None if `data` is not this message in plain CDR."""
    try:
        enc = bytes(data[:2])
        head = _HEAD.get(enc)
        if head is None:
            return None
        sec, nanosec, n = head.unpack_from(data, 4)
        if n < 1 or 16 + n > len(data) or data[16 + n - 1] != 0:
            return None
        frame_id = bytes(data[16:16 + n - 1]).decode()
        o = 12 + n  # offset after the frame id, counted from the end of the encapsulation header
        o += -o % 4  # segment: uint32
        pad = -(o + 4) % 8  # tick: uint64, aligned to 8
        if pad:  # the layouts with the pad inside are rare (frame ids of some lengths): read field by field
            u32 = _U32[enc]
            (segment,) = u32.unpack_from(data, 4 + o)
            rest = struct.unpack_from(("<" if enc == CDR_LE else ">") + "Q" + "d" * n_values + "I", data,
                                      4 + o + 4 + pad)
            tick, values, m = rest[0], rest[1:-1], rest[-1]
            end = 4 + o + 4 + pad + 8 + 8 * n_values + 4
        else:
            fields = _BODY[(enc, n_values)].unpack_from(data, 4 + o)
            segment, tick, values, m = fields[0], fields[1], fields[2:-1], fields[-1]
            end = 4 + o + _BODY[(enc, n_values)].size
        if m < 1 or end + m > len(data) or data[end + m - 1] != 0:
            return None
        run_id = bytes(data[end:end + m - 1]).decode()
    except (struct.error, UnicodeDecodeError):
        return None
    return Header(frame_id, sec, nanosec), segment, tick, values, run_id


def decode_phase(data: bytes) -> Phase | None:
    """The SegmentPhase in the CDR bytes `data`, or None if they are not one."""
    got = _decode(data, 2)
    if got is None:
        return None
    header, segment, tick, (theta, length), run_id = got
    return Phase(header, segment, tick, theta, length, run_id)


def decode_shear(data: bytes) -> Shear | None:
    """The SegmentShear in the CDR bytes `data`, or None if they are not one."""
    got = _decode(data, 1)
    if got is None:
        return None
    header, segment, tick, (shear,), run_id = got
    return Shear(header, segment, tick, shear, run_id)


class Encoder:
    """The CDR bytes of one node's messages of one type: what does not change (frame id, segment,
    run id) is laid out once, and each call packs the stamp, the tick and the value(s)."""

    def __init__(self, n_values: int, frame_id: str, segment: int, run_id: str) -> None:
        fid, rid = frame_id.encode() + b"\0", run_id.encode() + b"\0"
        o = 12 + len(fid)
        pre = -o % 4
        o += pre + 4
        pad = -o % 8
        self._values = struct.Struct("<Q" + "d" * n_values)
        self._head = struct.pack("<I", len(fid)) + fid + b"\0" * pre + struct.pack("<I", segment) + b"\0" * pad
        self._tail = struct.pack("<I", len(rid)) + rid
        self._stamp = struct.Struct("<iI")

    def encode(self, sec: int, nanosec: int, tick: int, *values: float) -> bytes:
        """The little-endian CDR bytes of one message stamped (`sec`, `nanosec`) for `tick`, with `values` in
        the message's field order."""
        return b"".join((CDR_LE, b"\0\0", self._stamp.pack(sec, nanosec), self._head,
                         self._values.pack(tick, *values), self._tail))


def phase_encoder(segment: int, run_id: str, frame_id: str = "body") -> Encoder:
    """The encoder of segment `segment`'s SegmentPhase (values: theta, resting_length)."""
    return Encoder(2, frame_id, segment, run_id)


def shear_encoder(segment: int, run_id: str, frame_id: str = "body") -> Encoder:
    """The encoder of the SegmentShear for segment `segment` (value: shear)."""
    return Encoder(1, frame_id, segment, run_id)


def stamp_of(t: float) -> tuple[int, int]:
    """(sec, nanosec) of simulated time t >= 0, rounded to the nanosecond: how a lockstep tick is stamped."""
    ns = int(round(t * 1e9))
    return ns // 1_000_000_000, ns % 1_000_000_000


def header_stamp_ns(data: bytes) -> int | None:
    """The header stamp, in nanoseconds, of the CDR bytes of any message that begins with a
    std_msgs/Header (BodyState, SegmentPhase, SegmentShear, ...); None if the bytes are too
    short or not CDR, or the stamp is negative or its nanoseconds are out of range."""
    enc = bytes(data[:2])
    if enc not in _HEAD or len(data) < 12:
        return None
    sec, nanosec, _ = _HEAD[enc].unpack_from(data, 4)
    if sec < 0 or nanosec >= 1_000_000_000:
        return None
    return sec * 1_000_000_000 + nanosec


class BodyStateHead(NamedTuple):
    """What a monitor needs of a caterpillar_msgs/BodyState to decide whether to read it all."""

    tick: int
    n_position: int  # len(position): N
    n_phase: int  # len(phase): N - 1
    run_id: str


def decode_body_state_head(data: bytes) -> BodyStateHead | None:
    """The tick, two array lengths and the run id of a BodyState's CDR bytes (header, uint64 tick,
    eight float64[] and string run_id), walking past the arrays without reading them; None if
    the bytes are not such a sample."""
    try:
        enc = bytes(data[:2])
        if enc not in _HEAD:
            return None
        order = "<" if enc == CDR_LE else ">"
        u32, u64 = struct.Struct(order + "I"), struct.Struct(order + "Q")
        (n,) = u32.unpack_from(data, 12)
        o = 12 + n  # after frame_id, counted from the end of the encapsulation header
        o += -o % 8
        (tick,) = u64.unpack_from(data, 4 + o)
        o += 8
        lengths = []
        for _ in range(8):
            o += -o % 4
            (count,) = u32.unpack_from(data, 4 + o)
            o += 4
            if count:
                o += -o % 8 + 8 * count
            lengths.append(count)
        o += -o % 4
        (m,) = u32.unpack_from(data, 4 + o)
        end = 4 + o + 4
        if m < 1 or end + m > len(data) or data[end + m - 1] != 0:
            return None
        run_id = bytes(data[end:end + m - 1]).decode()
    except (struct.error, UnicodeDecodeError):
        return None
    return BodyStateHead(tick, lengths[0], lengths[7], run_id)


BODY_STATE_ARRAYS = ("position", "velocity", "alpha", "friction_coefficient", "friction_force", "length",
                     "resting_length", "phase")  # caterpillar_msgs/BodyState's float64[] fields, in order
# its float64[] fields after run_id: the body in its plane (empty for a body on the line), added after the
# first recordings were made, which end at run_id
BODY_STATE_TAIL = ("height", "pitch")


def _float_sequence(parts: list, o: int, a) -> int:
    """Append the CDR of a float64[] at offset `o` (from the end of the encapsulation header) to
    `parts`; return the offset after it."""
    data = np.ascontiguousarray(a, dtype="<f8").tobytes()
    parts.append(b"\0" * (-o % 4))
    o += -o % 4
    parts.append(struct.pack("<I", len(data) // 8))
    o += 4
    if data:  # a sequence's elements are aligned to 8 only when there are any
        parts.append(b"\0" * (-o % 8))
        o += -o % 8
        parts.append(data)
        o += len(data)
    return o


def upgrade_body_state(data: bytes) -> bytes:
    """The CDR bytes of a BodyState recorded before BODY_STATE_TAIL existed (they end at run_id),
    as today's message with those fields empty: what a body on the line publishes. Replay and the
    readers of recordings use it for a recording whose schema lacks them."""
    parts = [bytes(data)]
    o = len(data) - 4
    for _ in BODY_STATE_TAIL:
        o = _float_sequence(parts, o, ())
    return b"".join(parts)


@functools.lru_cache(maxsize=16)  # a reader asks for every message; a recording has one such schema
def schema_has_body_tail(schema_text: bytes | str) -> bool:
    """Whether a recording's BodyState schema (ros2msg text) has the BODY_STATE_TAIL fields."""
    text = schema_text.decode() if isinstance(schema_text, bytes) else schema_text
    first = text.split("\n====", 1)[0]  # the message itself, not the definitions it depends on
    return all(any(line.split("#", 1)[0].split() == ["float64[]", name] for line in first.splitlines())
               for name in BODY_STATE_TAIL)


class BodyStateEncoder:
    """The CDR bytes of the plant's caterpillar_msgs/BodyState (header, uint64 tick, the eight
    float64[] of BODY_STATE_ARRAYS, string run_id, the float64[] of BODY_STATE_TAIL), little-endian:
    building the message object and converting it cost the plant 15 % of its time at N = 12; this
    packs the arrays with numpy."""

    def __init__(self, frame_id: str, run_id: str) -> None:
        fid, rid = frame_id.encode() + b"\0", run_id.encode() + b"\0"
        self._fid = struct.pack("<I", len(fid)) + fid
        self._rid = struct.pack("<I", len(rid)) + rid
        self._stamp, self._u64 = struct.Struct("<iI"), struct.Struct("<Q")

    def encode(self, sec: int, nanosec: int, tick: int, arrays, tail=((), ())) -> bytes:
        """`arrays`: the eight float64 sequences of BODY_STATE_ARRAYS, in that order; `tail`: those of
        BODY_STATE_TAIL (empty for a body on the line)."""
        parts = [CDR_LE, b"\0\0", self._stamp.pack(sec, nanosec), self._fid]
        o = 8 + len(self._fid)  # offset counted from the end of the encapsulation header
        parts.append(b"\0" * (-o % 8))
        o += -o % 8
        parts.append(self._u64.pack(tick))
        o += 8
        for a in arrays:
            o = _float_sequence(parts, o, a)
        parts.append(b"\0" * (-o % 4))
        o += -o % 4
        parts.append(self._rid)
        o += len(self._rid)
        for a in tail:
            o = _float_sequence(parts, o, a)
        return b"".join(parts)
