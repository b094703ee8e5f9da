"""The motor-driver wire protocol (plant_sim/PROTOCOL.md): framing, checks, messages."""

import random

import pytest

from plant_sim import protocol as p


def test_crc_is_ccitt_false():
    assert p.crc16(b"123456789") == 0x29B1  # the standard check value of CRC-16/CCITT-FALSE


def test_frame_layout():
    f = p.encode(p.HEARTBEAT, 258, b"\x01\x02\x03\x04")
    assert f[:2] == b"\xa5\x5a" and f[2] == 1 and f[3] == 0x20
    assert f[4:6] == (258).to_bytes(2, "little") and f[6:8] == (4).to_bytes(2, "little")
    assert int.from_bytes(f[-2:], "little") == p.crc16(f[2:-2])


def test_every_message_round_trips():
    ack = p.HelloAck(1, 0x0102, 4, 200, 250)
    sensor = p.Sensor(123456, (0.5, -1.25, 2.0, 0.0), (100, 2000, 4095, 0), p.MOTORS_ENABLED | p.AT_LIMIT)
    stream = b"".join([
        p.encode(p.HELLO, 0, p.pack_hello()),
        p.encode(p.HELLO_ACK, 1, p.pack_hello_ack(ack)),
        p.encode(p.COMMAND, 2, p.pack_command([0.25, 0.5, 0.75, 1.0])),
        p.encode(p.SENSOR, 3, p.pack_sensor(sensor)),
        p.encode(p.STATUS, 4, p.pack_status(p.COMMAND_TIMEOUT, 3, 2)),
    ])
    frames = p.Decoder().feed(stream)
    assert [f.type for f in frames] == [p.HELLO, p.HELLO_ACK, p.COMMAND, p.SENSOR, p.STATUS]
    assert p.unpack_hello_ack(frames[1].payload) == ack
    assert p.unpack_command(frames[2].payload) == (0.25, 0.5, 0.75, 1.0)
    assert p.unpack_sensor(frames[3].payload) == sensor
    assert p.unpack_status(frames[4].payload) == (p.COMMAND_TIMEOUT, 3, 2)


def test_byte_at_a_time_and_garbage_between_frames():
    d = p.Decoder()
    stream = b"noise\xa5" + p.encode(p.HEARTBEAT, 7, b"\x00" * 4) + b"\x5a\xa5\x00" + p.encode(p.HEARTBEAT, 8, b"")
    frames = [f for i in range(len(stream)) for f in d.feed(stream[i:i + 1])]
    assert [f.seq for f in frames] == [7, 8] and d.lost_frames == 0


def test_a_corrupted_frame_is_counted_and_dropped_and_the_next_one_survives():
    good = [p.encode(p.COMMAND, s, p.pack_command([0.1 * s] * 4)) for s in range(10)]
    bad = bytearray(good[4])
    bad[12] ^= 0x40  # one flipped bit in the payload
    d = p.Decoder()
    frames = d.feed(b"".join(good[:4]) + bytes(bad) + b"".join(good[5:]))
    assert [f.seq for f in frames] == [0, 1, 2, 3, 5, 6, 7, 8, 9]
    assert d.bad_frames >= 1 and d.lost_frames == 1


def test_random_corruption_never_yields_a_wrong_frame():
    rng = random.Random(4)
    sent = {s: p.pack_command([rng.uniform(-3, 3) for _ in range(4)]) for s in range(300)}
    stream = bytearray(b"".join(p.encode(p.COMMAND, s, pl) for s, pl in sent.items()))
    for _ in range(60):
        stream[rng.randrange(len(stream))] = rng.randrange(256)
    d = p.Decoder()
    frames = d.feed(bytes(stream))
    assert all(f.payload == sent[f.seq] for f in frames)  # what got through is exactly what was sent
    assert 200 < len(frames) < 300 and d.bad_frames > 0


def test_bad_payloads_and_oversize_are_refused():
    with pytest.raises(p.ProtocolError, match="SENSOR"):
        p.unpack_sensor(b"\x00\x00\x00\x00\x02")
    with pytest.raises(p.ProtocolError, match="exceeds"):
        p.encode(p.COMMAND, 0, b"\x00" * 600)
    d = p.Decoder()
    header_claiming_huge = b"\xa5\x5a\x01\x10\x00\x00\xff\xff"
    assert d.feed(header_claiming_huge + p.encode(p.HEARTBEAT, 1, b""))[0].seq == 1
    assert d.bad_frames == 1


def test_sequence_wraps():
    d = p.Decoder()
    frames = d.feed(p.encode(p.HEARTBEAT, 65535, b"") + p.encode(p.HEARTBEAT, 0, b""))
    assert [f.seq for f in frames] == [65535, 0] and d.lost_frames == 0


def test_the_example_frames_in_protocol_md_decode_to_what_they_say():
    """Firmware authors check their code against these bytes: they must be what the bridge speaks."""
    import re
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[1] / "plant_sim" / "PROTOCOL.md").read_text()
    block = doc.split("Example frames", 1)[1].split("```")[1]
    frames = {}
    for name, hexline in re.findall(r"^(\w+) .*\n([0-9a-f ]+)$", block, flags=re.M):
        decoded = p.Decoder().feed(bytes.fromhex(hexline))
        assert len(decoded) == 1, name
        frames[name] = decoded[0]
    assert set(frames) == {"HELLO", "HELLO_ACK", "COMMAND", "SENSOR"}
    assert frames["HELLO"].seq == 0 and frames["HELLO"].payload == bytes([1])
    assert p.unpack_hello_ack(frames["HELLO_ACK"].payload) == p.HelloAck(1, 0x0100, 4, 200, 250)
    assert frames["COMMAND"].seq == 7 and p.unpack_command(frames["COMMAND"].payload) == (0.0, 1.5, 3.0, 6.0)
    s = p.unpack_sensor(frames["SENSOR"].payload)
    assert frames["SENSOR"].seq == 42 and s.board_time_us == 1_000_000 and s.status == p.MOTORS_ENABLED
    assert s.angles == (0.0, 1.5, 3.0, 6.0) and s.readings == (2048, 2100, 1990, 2048)
