"""What a node accepts of the exchange messages it is sent (SegmentPhase, SegmentShear), pure Python.

Used by the segment node and the plant node alike; no rclpy, messages are read by attribute.

    check_phase / check_shear   why a message is refused, in a fixed order, or None:
                                foreign (another run's id), frame_id (not "body"), segment (the
                                index is not the one of the topic), non_finite, out_of_range
    TickBuffer                  the lockstep inputs by tick: it holds only ticks from the node's
                                current one to `window` ahead, refuses the past, the far future
                                and a second value for a tick it has (repeat; conflict when the
                                value differs: the sign of a second publisher mixing in);
                                malformed: bytes that are not the message (wire.py)
    Drops                       the counts by reason, bounded whatever arrives (at most
                                MAX_RUN_IDS foreign run ids are told apart)
    PublisherWatch              topics that belong to one node, and who publishes on them
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

FRAME_ID = "body"
TWO_PI = 2.0 * math.pi
SHEAR_MAX = 1e6  # g cm s^-2; sensed shear is of order 1 (the robot's sensors read at most about 5)
WINDOW = 64  # ticks ahead a lockstep input may be: neighbours are at most one or two ahead
MAX_RUN_IDS = 16
REASONS = ("foreign", "frame_id", "segment", "non_finite", "out_of_range", "past", "future", "repeat", "conflict",
           "malformed")


def check_common(msg, run_id: str, segment: int) -> str | None:
    if msg.run_id != run_id:
        return "foreign"
    if msg.header.frame_id != FRAME_ID:
        return "frame_id"
    if msg.segment != segment:
        return "segment"
    return None


def check_phase(msg, run_id: str, segment: int, max_length: float | None = None) -> str | None:
    """None if a SegmentPhase on segment `segment`'s topic may be used, else why not. theta must be
    in [0, 2 pi]; with `max_length` (the plant), the resting length must be in (0, max_length]."""
    why = check_common(msg, run_id, segment)
    if why:
        return why
    if not math.isfinite(msg.theta) or (max_length is not None and not math.isfinite(msg.resting_length)):
        return "non_finite"
    if not 0.0 <= msg.theta <= TWO_PI:
        return "out_of_range"
    if max_length is not None and not 0.0 < msg.resting_length <= max_length:
        return "out_of_range"
    return None


def check_shear(msg, run_id: str, segment: int) -> str | None:
    why = check_common(msg, run_id, segment)
    if why:
        return why
    if not math.isfinite(msg.shear):
        return "non_finite"
    if abs(msg.shear) > SHEAR_MAX:
        return "out_of_range"
    return None


@dataclass
class Drops:
    """Inputs refused, by reason and by topic; foreign ones also by run id (bounded)."""

    by_reason: dict[str, int] = field(default_factory=lambda: dict.fromkeys(REASONS, 0))
    by_topic: dict[str, dict[str, int]] = field(default_factory=dict)
    foreign_runs: dict[str, int] = field(default_factory=dict)
    other_runs: int = 0  # foreign messages beyond the first MAX_RUN_IDS run ids

    def add(self, reason: str, topic: str, run_id: str = "") -> None:
        self.by_reason[reason] += 1
        self.by_topic.setdefault(topic, dict.fromkeys(REASONS, 0))[reason] += 1
        if reason == "foreign":
            if run_id in self.foreign_runs or len(self.foreign_runs) < MAX_RUN_IDS:
                self.foreign_runs[run_id] = self.foreign_runs.get(run_id, 0) + 1
            else:
                self.other_runs += 1

    @property
    def total(self) -> int:
        return sum(self.by_reason.values())

    def on(self, topic: str, reason: str) -> int:
        return self.by_topic.get(topic, {}).get(reason, 0)


class TickBuffer:
    """Lockstep inputs by tick and key (which input: "shear", "rear", a segment index, ...).

    `put` takes a value for `tick` only if now <= tick < now + window and the tick has no value
    for that key yet; `take(now)` hands over tick `now`'s values and forgets every older tick.
    It never holds more than window x keys values."""

    def __init__(self, window: int = WINDOW) -> None:
        self.window = window
        self.now = 0
        self._by_tick: dict[int, dict] = {}

    def put(self, tick: int, key, value) -> str | None:
        if tick < self.now:
            return "past"
        if tick >= self.now + self.window:
            return "future"
        slot = self._by_tick.setdefault(tick, {})
        if key in slot:
            return "repeat" if slot[key] == value else "conflict"
        slot[key] = value
        return None

    def get(self, tick: int) -> dict:
        return self._by_tick.get(tick, {})

    def advance(self, now: int) -> None:
        """The node moved on to tick `now`: older ticks are gone (a late value for them is past)."""
        self.now = now
        for t in [t for t in self._by_tick if t < now]:
            del self._by_tick[t]

    def __len__(self) -> int:
        return sum(len(v) for v in self._by_tick.values())


@dataclass
class Duplicate:
    topic: str
    publishers: list[str]
    since: float


class PublisherWatch:
    """Topics that belong to one node (a segment's phase, the plant's shears and body state): more
    than one publisher on one is reported by name. The node feeds it the graph's publisher names
    (`update`) and reads which duplicates are new (to log) and which a conflict makes fatal."""

    def __init__(self, topics: list[str]) -> None:
        self.topics = list(topics)
        self.duplicates: dict[str, Duplicate] = {}

    def update(self, topic: str, publishers: list[str], now: float) -> Duplicate | None:
        """The publishers on `topic` now; returns the duplicate if it is new or has changed."""
        if len(publishers) < 2:
            self.duplicates.pop(topic, None)
            return None
        old = self.duplicates.get(topic)
        if old is not None and sorted(old.publishers) == sorted(publishers):
            return None
        self.duplicates[topic] = Duplicate(topic, sorted(publishers), old.since if old else now)
        return self.duplicates[topic]

    def describe(self, topic: str) -> str:
        d = self.duplicates.get(topic)
        if d is None:
            return f"{topic} (one publisher in the graph)"
        return f"{topic} has {len(d.publishers)} publishers ({', '.join(d.publishers)})"
