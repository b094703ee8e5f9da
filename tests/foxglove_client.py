"""A minimal Foxglove WebSocket client for the tests (the protocol as documented, not the SDK):
JSON text ops, binary message frames (opcode 0x01, u32 subscription id, u64 log time, payload)."""

from __future__ import annotations

import json
import socket
import struct
import time
from typing import Any

from websockets.sync.client import connect

SUBPROTOCOL = "foxglove.sdk.v1"
OP_MESSAGE_DATA, OP_TIME, OP_SERVICE_RESPONSE = 0x01, 0x02, 0x03
OP_CLIENT_MESSAGE, OP_SERVICE_REQUEST = 0x01, 0x02


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Client:
    def __init__(self, port: int, timeout: float = 30.0) -> None:
        deadline = time.monotonic() + timeout
        while True:
            try:
                self.ws = connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], open_timeout=5,
                                  max_size=None).__enter__()  # websockets 17 wants the context-manager form
                break
            except (OSError, TimeoutError):
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        self.server_info: dict | None = None
        self.channels: dict[int, dict] = {}  # id -> advertised channel
        self.services: dict[str, dict] = {}
        self.json_ops: list[dict] = []
        self.messages: list[tuple[int, int, bytes]] = []  # (subscription id, log time, payload)
        self.times: list[int] = []
        self.subscribed: dict[int, tuple[str | None, int | None]] = {}  # id -> (topic, channel; None: unadvertised)
        self.service_responses: list[tuple[int, int, str, bytes]] = []
        self._next = 1

    def pump(self, seconds: float = 0.2, until=None) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                frame = self.ws.recv(timeout=max(0.01, min(0.1, end - time.monotonic())))
            except TimeoutError:
                if until is not None and until():
                    return
                continue
            self._handle(frame)
            if until is not None and until():
                return

    def _handle(self, frame) -> None:
        if isinstance(frame, str):
            op = json.loads(frame)
            self.json_ops.append(op)
            if op["op"] == "serverInfo":
                self.server_info = op
            elif op["op"] == "advertise":
                for ch in op["channels"]:
                    self.channels[ch["id"]] = ch
                    for sid, (topic, cid) in self.subscribed.items():
                        if cid is None and topic == ch["topic"]:  # a topic advertised again: as Foxglove does,
                            self._subscribe(sid, ch["id"])  # subscribe to it anew
            elif op["op"] == "unadvertise":
                for cid in op["channelIds"]:
                    self.channels.pop(cid, None)
                    for sid, (topic, c) in self.subscribed.items():
                        if c == cid:
                            self.subscribed[sid] = (topic, None)
            elif op["op"] == "advertiseServices":
                for s in op["services"]:
                    self.services[s["name"]] = s
            return
        opcode = frame[0]
        if opcode == OP_MESSAGE_DATA:
            sub, t = struct.unpack_from("<IQ", frame, 1)
            self.messages.append((sub, t, bytes(frame[13:])))
        elif opcode == OP_TIME:
            self.times.append(struct.unpack_from("<Q", frame, 1)[0])
        elif opcode == OP_SERVICE_RESPONSE:
            sid, call, n = struct.unpack_from("<III", frame, 1)
            enc = bytes(frame[13:13 + n]).decode()
            self.service_responses.append((sid, call, enc, bytes(frame[13 + n:])))

    def channel(self, topic: str, wait: float = 30.0) -> dict:
        self.pump(wait, until=lambda: any(c["topic"] == topic for c in self.channels.values()))
        for c in self.channels.values():
            if c["topic"] == topic:
                return c
        raise AssertionError(f"{topic} never advertised; have {sorted(c['topic'] for c in self.channels.values())}")

    def send(self, op: dict) -> None:
        self.ws.send(json.dumps(op))

    def subscribe(self, channel_id: int) -> int:
        """Subscribe to a channel, and to its topic's new channel if it is advertised again."""
        sid = self._next
        self._next += 1
        self._subscribe(sid, channel_id)
        return sid

    def _subscribe(self, sid: int, channel_id: int) -> None:
        topic = self.channels[channel_id]["topic"] if channel_id in self.channels else None
        self.subscribed[sid] = (topic, channel_id)
        self.send({"op": "subscribe", "subscriptions": [{"id": sid, "channelId": channel_id}]})

    def of(self, sid: int) -> list[tuple[int, bytes]]:
        return [(t, p) for s, t, p in self.messages if s == sid]

    def ops(self, name: str) -> list[dict]:
        return [o for o in self.json_ops if o["op"] == name]

    def call_service(self, service_id: int, call_id: int, payload: bytes, encoding: str = "cdr") -> None:
        enc = encoding.encode()
        self.ws.send(struct.pack("<BIII", OP_SERVICE_REQUEST, service_id, call_id, len(enc)) + enc + payload)

    def close(self) -> None:
        self.ws.close()


def ros2_decoder(channel: dict):
    """An independent CDR reader for an advertised channel: rosbags' types from the channel's
    ros2msg schema text."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.EMPTY)
    name = channel["schemaName"]
    store.register(_types_from_schema(name, channel["schema"], get_types_from_msg))
    return lambda data: store.deserialize_cdr(data, name)


def _types_from_schema(name: str, text: str, get_types_from_msg) -> dict[str, Any]:
    types: dict[str, Any] = {}
    parts = text.split("=" * 80 + "\n")
    types.update(get_types_from_msg(parts[0], name))
    for part in parts[1:]:
        first, _, body = part.partition("\n")
        assert first.startswith("MSG: "), first
        pkg, typ = first[5:].strip().split("/")
        types.update(get_types_from_msg(body, f"{pkg}/msg/{typ}"))
    return types
