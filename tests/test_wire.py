"""segment_controller.wire against rclpy's own serialization, on random values.

The nodes read and write the exchange messages as bytes with wire.py; these tests
hold it to `rclpy.serialization` both ways (what rclpy writes, wire reads; what wire
writes, rclpy reads as the same message), and hold that anything that is not such a
sample decodes to None instead of raising.
"""

from __future__ import annotations

import math
import random

import pytest
from rclpy.serialization import deserialize_message, serialize_message

from caterpillar_msgs.msg import SegmentPhase, SegmentShear
from segment_controller import wire

RNG = random.Random(20261215)


def text(rng: random.Random) -> str:
    return "".join(rng.choice("ab\u00e9\u4e2dz0_ ") for _ in range(rng.randrange(0, 14)))  # every pad length


def values(rng: random.Random):
    return dict(frame_id=text(rng), run_id=text(rng), segment=rng.randrange(2**32), tick=rng.randrange(2**64),
                sec=rng.randrange(-2**31, 2**31), nanosec=rng.randrange(2**32))


def real(rng: random.Random) -> float:
    return rng.choice([rng.uniform(-1e3, 1e3), rng.random(), math.inf, -math.inf, -0.0, 5e-324, 1e300])


def make(cls, v, **fields):
    msg = cls(segment=v["segment"], tick=v["tick"], run_id=v["run_id"], **fields)
    msg.header.frame_id = v["frame_id"]
    msg.header.stamp.sec, msg.header.stamp.nanosec = v["sec"], v["nanosec"]
    return msg


@pytest.mark.parametrize("seed", range(4))
def test_phase_bytes_are_rclpys_both_ways(seed):
    rng = random.Random(seed)
    for _ in range(500):
        v = values(rng)
        theta, length = real(rng), real(rng)
        msg = make(SegmentPhase, v, theta=theta, resting_length=length)
        got = wire.decode_phase(serialize_message(msg))
        assert got == (wire.Header(v["frame_id"], v["sec"], v["nanosec"]), v["segment"], v["tick"], theta, length,
                       v["run_id"])
        ours = wire.Encoder(2, v["frame_id"], v["segment"], v["run_id"]).encode(v["sec"], v["nanosec"], v["tick"],
                                                                                 theta, length)
        assert deserialize_message(ours, SegmentPhase) == msg
        assert len(ours) == len(serialize_message(msg))


@pytest.mark.parametrize("seed", range(4))
def test_shear_bytes_are_rclpys_both_ways(seed):
    rng = random.Random(100 + seed)
    for _ in range(500):
        v = values(rng)
        shear = real(rng)
        msg = make(SegmentShear, v, shear=shear)
        got = wire.decode_shear(serialize_message(msg))
        assert got == (wire.Header(v["frame_id"], v["sec"], v["nanosec"]), v["segment"], v["tick"], shear, v["run_id"])
        ours = wire.Encoder(1, v["frame_id"], v["segment"], v["run_id"]).encode(v["sec"], v["nanosec"], v["tick"], shear)
        assert deserialize_message(ours, SegmentShear) == msg


def test_a_nan_survives_the_trip_so_the_checks_can_refuse_it():
    raw = wire.shear_encoder(2, "run").encode(0, 0, 7, math.nan)
    assert math.isnan(wire.decode_shear(raw).shear)
    assert math.isnan(deserialize_message(raw, SegmentShear).shear)


def test_big_endian_cdr_is_read_too():
    """Another DDS may write big-endian CDR: the same fields come out."""
    import struct

    fid, rid = b"body\0", b"r1\0"
    body = struct.pack(">iII", 3, 500, len(fid)) + fid + b"\0" * 3 + struct.pack(">IQddI", 4, 99, 1.25, 0.5, len(rid)) + rid
    got = wire.decode_phase(b"\x00\x00\x00\x00" + body)
    assert got == (wire.Header("body", 3, 500), 4, 99, 1.25, 0.5, "r1")


def test_whatever_is_not_a_sample_decodes_to_none():
    raw = wire.phase_encoder(1, "run-a").encode(1, 2, 3, 0.5, 0.4)
    for cut in range(len(raw)):  # every truncation
        assert wire.decode_phase(raw[:cut]) is None, cut
    assert wire.decode_phase(b"\x00\x07" + raw[2:]) is None  # an encapsulation it does not know (XCDR2)
    bad_utf8 = bytearray(raw)
    bad_utf8[-2] = 0xFF  # inside run_id
    assert wire.decode_phase(bytes(bad_utf8)) is None
    no_nul = bytearray(raw)
    no_nul[-1] = ord("x")
    assert wire.decode_phase(bytes(no_nul)) is None
    huge = bytearray(raw)
    huge[12:16] = (2**31).to_bytes(4, "little")  # frame_id length past the end
    assert wire.decode_phase(bytes(huge)) is None
    rng = RNG
    for _ in range(2000):  # random bytes never raise
        blob = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 80)))
        wire.decode_phase(b"\x00\x01\x00\x00" + blob)
        wire.decode_shear(b"\x00\x01\x00\x00" + blob)


def test_stamp_of_rounds_to_the_nanosecond_and_carries_into_seconds():
    assert wire.stamp_of(0.0) == (0, 0)
    assert wire.stamp_of(1.25) == (1, 250_000_000)
    assert wire.stamp_of(2.9999999999) == (3, 0)  # not (2, 0): the rounding carries
    n = 12345
    sec, ns = wire.stamp_of(n * 0.01)
    assert abs(sec + ns * 1e-9 - n * 0.01) < 1e-9


@pytest.mark.parametrize("n", [1, 2, 5, 12, 49])
def test_a_body_states_head_is_read_past_its_arrays(n):
    from caterpillar_msgs.msg import BodyState

    rng = random.Random(n)
    for _ in range(50):
        v = values(rng)
        arrays = {f: [real(rng) for _ in range(rng.choice([0, n, n - 1]))]
                  for f in ("position", "velocity", "alpha", "friction_coefficient", "friction_force", "length",
                            "resting_length", "phase")}
        tail = {f: [real(rng) for _ in range(rng.choice([0, n]))] for f in wire.BODY_STATE_TAIL}
        msg = BodyState(tick=v["tick"], run_id=v["run_id"], **arrays, **tail)
        msg.header.frame_id = v["frame_id"]
        raw = serialize_message(msg)
        head = (v["tick"], len(arrays["position"]), len(arrays["phase"]), v["run_id"])
        assert wire.decode_body_state_head(raw) == head
        # the head ends at the run id: whatever follows it (height, pitch) it needs not. No cut gives a
        # wrong head, and a cut before the run id's length is never one: the fields before it are the
        # bytes of the same message with an empty run id and tail, less those (at most 19 bytes: the run
        # id's length and NUL, the tail's two lengths, their padding)
        before = len(wire.BodyStateEncoder(v["frame_id"], "").encode(
            0, 0, v["tick"], [arrays[f] for f in wire.BODY_STATE_ARRAYS])) - 19
        for cut in range(0, len(raw)):
            got = wire.decode_body_state_head(raw[:cut])
            assert got is None or got == head, cut
            if cut < before:
                assert got is None, cut


@pytest.mark.parametrize("n", [1, 2, 5, 12, 49])
def test_a_body_state_packed_by_the_plant_is_what_rclpy_reads(n):
    """The plant publishes BodyState bytes of wire.BodyStateEncoder: rclpy must read them back as the
    message built field by field (arrays of N, N - 1 and no elements, every frame and run id length)."""
    import numpy as np

    from caterpillar_msgs.msg import BodyState

    rng = random.Random(100 + n)
    for _ in range(50):
        v = values(rng)
        arrays = [np.array([real(rng) for _ in range(rng.choice([0, n, n - 1]))]) for _ in wire.BODY_STATE_ARRAYS]
        tail = [np.array([real(rng) for _ in range(rng.choice([0, n]))]) for _ in wire.BODY_STATE_TAIL]
        sec, nanosec = rng.randrange(2**31), rng.randrange(10**9)
        raw = wire.BodyStateEncoder(v["frame_id"], v["run_id"]).encode(sec, nanosec, v["tick"], arrays, tail)
        msg = BodyState(tick=v["tick"], run_id=v["run_id"],
                        **{f: a.tolist() for f, a in zip(wire.BODY_STATE_ARRAYS, arrays)},
                        **{f: a.tolist() for f, a in zip(wire.BODY_STATE_TAIL, tail)})
        msg.header.frame_id = v["frame_id"]
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
        assert deserialize_message(raw, BodyState) == msg
        assert wire.decode_body_state_head(raw) == (v["tick"], len(arrays[0]), len(arrays[7]), v["run_id"])
    fields = tuple(BodyState.get_fields_and_field_types())  # the order in the .msg
    assert fields[2:10] == wire.BODY_STATE_ARRAYS and fields[10] == "run_id" and fields[11:] == wire.BODY_STATE_TAIL


def test_a_body_state_recorded_before_height_and_pitch_reads_with_both_empty():
    """The bytes of a BodyState as it was before `height` and `pitch` (the fields up to run_id),
    written here field by field from the CDR rules, read as today's message with both empty."""
    import struct

    from caterpillar_msgs.msg import BodyState

    position = [0.25, 0.75, 1.5]
    body = bytearray(struct.pack("<iI", 7, 500))  # header.stamp
    body += struct.pack("<I", 5) + b"body\0"  # header.frame_id
    body += b"\0" * (-len(body) % 8) + struct.pack("<Q", 42)  # tick, aligned to 8
    for f in wire.BODY_STATE_ARRAYS:
        a = position if f == "position" else []
        body += b"\0" * (-len(body) % 4) + struct.pack("<I", len(a))
        if a:
            body += b"\0" * (-len(body) % 8) + struct.pack(f"<{len(a)}d", *a)
    body += b"\0" * (-len(body) % 4) + struct.pack("<I", 4) + b"run\0"  # run_id
    old = wire.CDR_LE + b"\0\0" + bytes(body)
    msg = deserialize_message(wire.upgrade_body_state(old), BodyState)
    assert (msg.tick, list(msg.position), msg.run_id, msg.header.frame_id) == (42, position, "run", "body")
    assert len(msg.height) == len(msg.pitch) == 0
    assert wire.decode_body_state_head(old) == (42, 3, 0, "run")


def test_a_header_stamp_is_read_from_the_bytes_of_any_stamped_message():
    """The Foxglove bridge logs a lockstep body state at its own stamp: the bytes rclpy wrote for
    messages that begin with a std_msgs/Header, big- and little-endian, and what is not such a message."""
    from caterpillar_msgs.msg import BodyState

    rng = random.Random(7)
    for cls in (BodyState, SegmentPhase, SegmentShear):
        for _ in range(50):
            msg = cls()
            msg.header.stamp.sec, msg.header.stamp.nanosec = rng.randrange(2**31), rng.randrange(10**9)
            msg.header.frame_id = "x" * rng.randrange(0, 20)
            raw = serialize_message(msg)
            want = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            assert wire.header_stamp_ns(raw) == want
            big = b"\x00\x00\x00\x00" + msg.header.stamp.sec.to_bytes(4, "big") + \
                msg.header.stamp.nanosec.to_bytes(4, "big") + raw[12:]
            assert wire.header_stamp_ns(big) == want
    for junk in (b"", b"\x00\x01", b"\x00\x01\x00\x00" + b"\x01" * 7, b"\x07\x07" + b"\x00" * 20,
                 b"\x00\x01\x00\x00" + (1).to_bytes(4, "little") + (10**9).to_bytes(4, "little") + b"\x00" * 4,
                 b"\x00\x01\x00\x00" + (-1).to_bytes(4, "little", signed=True) + b"\x00" * 8):
        assert wire.header_stamp_ns(junk) is None, junk
