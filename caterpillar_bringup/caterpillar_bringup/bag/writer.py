"""A rosbag2-layout MCAP writer (pure Python, no ROS).

Profile `ros2`; one `ros2msg` schema per type with its full definition text;
one `cdr` channel per topic with the metadata rosbag2 (Jazzy) writes:
`offered_qos_profiles` (YAML list) and `topic_type_hash`. Chunks are short
(flush() closes the current one), so a killed writer loses at most the chunk
in progress.

Memory does not grow with the recording: the mcap package's writer keeps one chunk index per
chunk in a list until it writes the summary (about 3 kB each in Python objects at 30 topics;
16 MB an hour for a recorder closing a chunk every 0.5 s). Here each index is serialized as it
comes and kept in an anonymous temporary file, and read back into the summary at the end.
"""

from __future__ import annotations

import struct
import tempfile
from pathlib import Path
from typing import Any, BinaryIO, Iterator

import yaml
from mcap.data_stream import RecordBuilder
from mcap.writer import CompressionType, Writer

from . import schema
from .errors import BagError

LIBRARY = "caterpillar_bringup recorder"
INFINITE = {"sec": 9223372036, "nsec": 854775807}


def qos_yaml(profiles: list[dict[str, Any]]) -> str:
    """rosbag2's `offered_qos_profiles` metadata: a YAML list of QoS mappings."""
    return yaml.safe_dump(profiles, sort_keys=False, default_flow_style=False)


def default_qos(reliability: str = "reliable", durability: str = "volatile", depth: int = 10) -> dict[str, Any]:
    """One publisher's QoS in rosbag2's `offered_qos_profiles` form: keep-last `depth`, the given
    reliability and durability, infinite deadline, lifespan and lease."""
    return {"history": "keep_last", "depth": depth, "reliability": reliability, "durability": durability,
            "deadline": dict(INFINITE), "lifespan": dict(INFINITE), "liveliness": "automatic",
            "liveliness_lease_duration": dict(INFINITE), "avoid_ros_namespace_conventions": False}


class SpilledRecords:
    """A list of MCAP records (anything with `write(RecordBuilder)`, as the writer's chunk indexes)
    kept serialized in an anonymous temporary file: `append` writes one, iterating reads them back
    in order as records that write their own bytes."""

    def __init__(self) -> None:
        self._file = tempfile.TemporaryFile(prefix="caterpillar-mcap-index-")
        self._n = 0

    def append(self, record) -> None:
        """Serialize one record to the file."""
        builder = RecordBuilder()
        record.write(builder)
        self._file.write(builder.end())
        self._n += 1

    def __len__(self) -> int:
        return self._n

    def __iter__(self) -> Iterator["RawRecord"]:
        self._file.flush()
        self._file.seek(0)
        for _ in range(self._n):
            head = self._file.read(9)  # opcode (1 byte) and length (8)
            (length,) = struct.unpack_from("<Q", head, 1)
            yield RawRecord(head + self._file.read(length))
        self._file.seek(0, 2)

    def close(self) -> None:
        """Remove the file."""
        self._file.close()


class RawRecord:
    """One serialized MCAP record that writes itself as it is."""

    def __init__(self, data: bytes) -> None:
        self.data = data

    def write(self, builder: RecordBuilder) -> None:
        """Its bytes into `builder`."""
        builder.write(self.data)


# the mcap package's writer keeps its chunk indexes in this list (mcap 1.6, pinned in requirements.txt)
_CHUNK_INDEXES = "_Writer__chunk_indices"


class BagWriter:
    """An MCAP file being written in the rosbag2 layout; BagError if `path` is not a writable .mcap file."""
    def __init__(self, path: str | Path, chunk_size: int = 256 * 1024, compression: str = "zstd") -> None:
        self.path = Path(path)
        if self.path.suffix != ".mcap":
            raise BagError(f"recording path {self.path} must end in .mcap")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fh: BinaryIO = open(self.path, "wb")
        except OSError as exc:
            raise BagError(f"cannot write recording {self.path}: {exc.strerror}") from None
        comp = {"zstd": CompressionType.ZSTD, "none": CompressionType.NONE}[compression]
        self._w = Writer(self._fh, chunk_size=chunk_size, compression=comp)
        self._spilled = None
        if isinstance(getattr(self._w, _CHUNK_INDEXES, None), list):  # another mcap version: kept in memory
            self._spilled = SpilledRecords()
            setattr(self._w, _CHUNK_INDEXES, self._spilled)
        self._w.start(profile="ros2", library=LIBRARY)
        self._schemas: dict[str, int] = {}
        self.channels: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        self._closed = False

    def add_topic(self, topic: str, type_name: str, qos_profiles: list[dict[str, Any]] | None = None,
                  type_hash: str = "") -> int:
        """Register a topic (its type's schema once, a `cdr` channel with rosbag2's metadata); return
        its channel id. A topic already added keeps its channel."""
        if topic in self.channels:
            return self.channels[topic]
        type_name = schema.normalize(type_name)
        if type_name not in self._schemas:
            self._schemas[type_name] = self._w.register_schema(
                name=type_name, encoding="ros2msg", data=schema.schema_text(type_name).encode())
        metadata = {"offered_qos_profiles": qos_yaml(qos_profiles or [default_qos()]),
                    "topic_type_hash": type_hash}
        cid = self._w.register_channel(topic=topic, message_encoding="cdr",
                                       schema_id=self._schemas[type_name], metadata=metadata)
        self.channels[topic] = cid
        self.counts[topic] = 0
        return cid

    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        """A schema copied verbatim (recovery)."""
        return self._w.register_schema(name=name, encoding=encoding, data=data)

    def add_channel(self, topic: str, message_encoding: str, schema_id: int, metadata: dict[str, str]) -> int:
        """A channel copied verbatim (recovery)."""
        self.channels[topic] = self._w.register_channel(topic=topic, message_encoding=message_encoding,
                                                        schema_id=schema_id, metadata=metadata)
        self.counts[topic] = 0
        return self.channels[topic]

    def write(self, topic: str, data: bytes, log_time: int, publish_time: int | None = None) -> None:
        """Add one serialized (CDR) message of `topic`; times in ns, the publish time defaults to the log time."""
        self._w.add_message(channel_id=self.channels[topic], log_time=int(log_time), data=data,
                            publish_time=int(log_time if publish_time is None else publish_time), sequence=0)
        self.counts[topic] += 1

    def flush(self) -> None:
        """Close the current chunk and push it to disk."""
        if not self._closed:
            self._w.flush()
            self._fh.flush()

    def close(self) -> None:
        """Finish the file (summary and index) and close it; later calls do nothing."""
        if not self._closed:
            self._closed = True
            try:
                self._w.finish()
            finally:
                self._fh.close()
                if self._spilled is not None:
                    self._spilled.close()
