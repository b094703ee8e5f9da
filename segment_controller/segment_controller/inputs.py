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
import time
from dataclasses import dataclass, field

FRAME_ID = "body"
TWO_PI = 2.0 * math.pi
SHEAR_MAX = 1e6  # g cm s^-2; sensed shear is of order 1 (the robot's sensors read at most about 5)
# Ticks ahead a lockstep input may be. Running, neighbours are one or two ahead; but a respawned
# segment resumes at the launcher's last body state, which can lag the plant by hundreds of ticks
# (173 in a CI run), and is then sent the whole backlog at once from the writers' transient-local
# history (1,000 samples): with 64 it refused the far end of it as "future", once, and stalled.
WINDOW = 1024
MAX_RUN_IDS = 16
FLOOD_MIN = 100  # refused inputs on one topic from which a timeout names its publishers and their rate
REASONS = ("foreign", "frame_id", "segment", "non_finite", "out_of_range", "past", "future", "repeat", "conflict",
           "malformed")


def check_common(msg, run_id: str, segment: int) -> str | None:
    """The checks every exchange message gets (run id, frame id, segment index): the first that fails
    (foreign, frame_id, segment), or None."""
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
    """None if a SegmentShear on segment `segment`'s topic may be used, else why not. The shear must be finite
    and at most SHEAR_MAX in magnitude."""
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
    span: dict[str, list[float]] = field(default_factory=dict)  # by topic: monotonic time of the first and last

    def add(self, reason: str, topic: str, run_id: str = "", now: float | None = None) -> None:
        """Count one input on `topic` refused for `reason` (at `now`, monotonic; default: the
        clock's now); a foreign one also under its `run_id` (in `other_runs` once MAX_RUN_IDS run
        ids are counted)."""
        self.by_reason[reason] += 1
        self.by_topic.setdefault(topic, dict.fromkeys(REASONS, 0))[reason] += 1
        now = time.monotonic() if now is None else now
        self.span.setdefault(topic, [now, now])[1] = now
        if reason == "foreign":
            if run_id in self.foreign_runs or len(self.foreign_runs) < MAX_RUN_IDS:
                self.foreign_runs[run_id] = self.foreign_runs.get(run_id, 0) + 1
            else:
                self.other_runs += 1

    @property
    def total(self) -> int:
        """The inputs refused, whatever the reason."""
        return sum(self.by_reason.values())

    def on(self, topic: str, reason: str) -> int:
        """The inputs on `topic` refused for `reason`."""
        return self.by_topic.get(topic, {}).get(reason, 0)

    def flood(self, topic: str, at_least: int = FLOOD_MIN) -> tuple[int, float] | None:
        """(inputs refused on `topic`, their rate per second over the time from the first to the
        last) when at least `at_least` were refused; else None."""
        n = sum(self.by_topic.get(topic, {}).values())
        if n < at_least:
            return None
        first, last = self.span[topic]
        return n, n / max(last - first, 1e-3)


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
        """Hold `value` for input `key` at `tick`: None if taken, else why not (past, future, repeat: the same
        value again, conflict: a different one)."""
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
        """The values held for `tick`, by key ({} if none); they stay held."""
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
    """A topic of one node with more than one publisher: their names, sorted, and since when it has had more
    than one (the `now` of `PublisherWatch.update`)."""

    topic: str
    publishers: list[str]
    since: float


class PublisherWatch:
    """Topics that belong to one node (a segment's phase, the plant's shears and body state): more
    than one publisher on one is reported by name. The node feeds it the graph's publisher names
    (`update`) and reads which duplicates are new (to log) and which a conflict makes fatal."""

    RECHECK_S = 10.0  # s: with an unchanged node list, the topics are looked at again after this
    SETTLE_S = 3.0  # s: a node's publishers are discovered after the node: rounds go on this long after a change

    def __init__(self, topics: list[str]) -> None:
        self.topics = list(topics)
        self.duplicates: dict[str, Duplicate] = {}
        self._at = self._in_round = 0
        self._cycle_nodes = self._settled_nodes = None  # the node list of this round / of the last whole one
        self._recheck_at = self._changed_at = 0.0
        self._last_nodes = None

    def share(self, parts: int, nodes=None, now: float = 0.0) -> list[str]:
        """The next 1/`parts` of the topics, round robin: a node that checks one share per call
        of a timer spreads its graph lookups (one per topic) over the calls instead of a burst
        (at N = 48 the plant's 101 lookups took 2-3 ms, and delayed a real-time tick).

        With `nodes` (the graph's node names, a cheap lookup) a round of the topics is done
        only when the node list changed since the last whole round, or RECHECK_S after it:
        each publisher count walks every writer of the graph (rmw_dds_common's GraphCache),
        so checking every topic once a second cost the plant's process 38 % of its time at
        N = 96 composed. A new publisher comes with a new node (a second run, a stray node);
        one that an existing node adds later is seen within RECHECK_S. A node's publishers
        are discovered after the node itself: rounds go on for SETTLE_S after the list changed."""
        if not self.topics:
            return []
        if nodes is not None:
            if nodes != self._last_nodes:
                self._last_nodes, self._changed_at = nodes, now
            if self._in_round == 0:
                if nodes == self._settled_nodes and now < self._recheck_at:
                    return []
                self._cycle_nodes = nodes
            elif nodes != self._cycle_nodes:  # it changed during the round: count the round from here
                self._in_round, self._cycle_nodes = 0, nodes
        n = min(len(self.topics), -(-len(self.topics) // parts))
        out = [self.topics[(self._at + i) % len(self.topics)] for i in range(n)]
        self._at = (self._at + n) % len(self.topics)
        if nodes is not None:
            self._in_round += n
            if self._in_round >= len(self.topics):  # every topic looked at with this node list
                self._in_round = 0
                if now - self._changed_at >= self.SETTLE_S:
                    self._settled_nodes, self._recheck_at = self._cycle_nodes, now + self.RECHECK_S
        return out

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
        """`topic` and its publishers by name, for a log line or an error message."""
        d = self.duplicates.get(topic)
        if d is None:
            return f"{topic} (one publisher in the graph)"
        return f"{topic} has {len(d.publishers)} publishers ({', '.join(d.publishers)})"
