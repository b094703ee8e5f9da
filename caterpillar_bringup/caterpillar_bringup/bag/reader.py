"""Reading recordings: summary (`caterpillar info`) and recovery of truncated files.

Every failure is a BagError whose message names the file and what is wrong.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader

from .errors import BagError

MAGIC = b"\x89MCAP0\r\n"


@dataclass
class TopicInfo:
    name: str
    type: str
    count: int = 0


@dataclass
class BagInfo:
    path: Path
    profile: str
    start_ns: int
    end_ns: int
    topics: dict[str, TopicInfo] = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9 if self.topics else 0.0

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())

    def as_dict(self) -> dict:
        return {"path": str(self.path), "profile": self.profile, "duration_s": self.duration_s,
                "start_ns": self.start_ns, "end_ns": self.end_ns, "message_count": self.message_count,
                "topics": {t.name: {"type": t.type, "count": t.count} for t in self.topics.values()}}


def _check_file(path: Path) -> None:
    if not path.exists():
        raise BagError(f"{path}: no such file")
    if path.is_dir():
        raise BagError(f"{path}: is a folder, not an .mcap file")
    size = path.stat().st_size
    if size == 0:
        raise BagError(f"{path}: empty file")
    with open(path, "rb") as fh:
        head = fh.read(len(MAGIC))
    if head != MAGIC:
        raise BagError(f"{path}: not an MCAP file (no MCAP magic at the start)")


def info(path: str | Path) -> BagInfo:
    """Summary of a complete recording; a truncated one is refused with a hint to --recover."""
    path = Path(path)
    _check_file(path)
    try:
        with open(path, "rb") as fh:
            reader = make_reader(fh)
            header = reader.get_header()
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                raise BagError(f"{path}: no summary (the writer did not finish); try --recover")
            out = BagInfo(path, header.profile, summary.statistics.message_start_time,
                          summary.statistics.message_end_time)
            for cid, ch in summary.channels.items():
                sch = summary.schemas.get(ch.schema_id)
                out.topics[ch.topic] = TopicInfo(ch.topic, sch.name if sch else "?",
                                                 summary.statistics.channel_message_counts.get(cid, 0))
            return out
    except BagError:
        raise
    except (McapError, ValueError, EOFError, OSError, KeyError) as exc:
        raise BagError(f"{path}: unreadable MCAP ({type(exc).__name__}: {exc}); try --recover") from None


def iter_intact(path: str | Path) -> Iterator[tuple[Schema | None, Channel, Message]]:
    """Every complete message of a (possibly truncated or corrupted) file, in file order,
    stopping at the first broken record."""
    path = Path(path)
    _check_file(path)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    with open(path, "rb") as fh:
        try:
            for record in StreamReader(fh, skip_magic=False, emit_chunks=False).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message) and record.channel_id in channels:
                    ch = channels[record.channel_id]
                    yield schemas.get(ch.schema_id), ch, record
        except Exception:  # the first broken record (truncation, corruption) ends the walk
            return


def recover(path: str | Path, out: str | Path) -> dict[str, int]:
    """Write every intact message of `path` to a new, complete file `out`; counts per topic."""
    from .writer import BagWriter

    writer = BagWriter(out)
    counts: dict[str, int] = {}
    schema_ids: dict[int, int] = {}
    try:
        for sch, ch, msg in iter_intact(path):
            if ch.topic not in writer.channels:
                if sch is not None and sch.id not in schema_ids:
                    schema_ids[sch.id] = writer.add_schema(sch.name, sch.encoding, sch.data)
                writer.add_channel(ch.topic, ch.message_encoding, schema_ids.get(ch.schema_id, 0), ch.metadata)
            writer.write(ch.topic, msg.data, msg.log_time, msg.publish_time)
            counts[ch.topic] = counts.get(ch.topic, 0) + 1
    finally:
        writer.close()
    return counts
