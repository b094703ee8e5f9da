"""What the nodes of a run say they published: each node prints `published {"topic": n, ...}`
on its log as it ends (segment_controller/node.py, plant_sim/node.py). The benches compare it
with a recording: a message a live node published and the recording lacks is lost."""

from __future__ import annotations

import json
from pathlib import Path


def published_counts(log_dir: str | Path) -> dict[str, int]:
    """Messages per topic that the nodes logged under `log_dir` (searched recursively) say they
    published; the processes of a respawned node add up."""
    out: dict[str, int] = {}
    for log in sorted(Path(log_dir).rglob("*.log")):
        for line in log.read_text(errors="replace").splitlines():
            if line.startswith("published "):
                for topic, n in json.loads(line[len("published "):]).items():
                    out[topic] = out.get(topic, 0) + int(n)
    return out


def recorded_counts(bag: str | Path) -> dict[str, int]:
    """Messages per topic in an MCAP recording, from its summary's statistics as the mcap package
    reads them (a reader independent of this project's)."""
    from mcap.reader import make_reader

    with open(bag, "rb") as f:
        summary = make_reader(f).get_summary()
    counts: dict[str, int] = {}
    for channel_id, n in summary.statistics.channel_message_counts.items():
        topic = summary.channels[channel_id].topic
        counts[topic] = counts.get(topic, 0) + n
    return counts


def missing(published: dict[str, int], recorded: dict[str, int]) -> dict[str, tuple[int, int]]:
    """The topics a recording holds fewer messages of than were published: topic -> (published,
    recorded)."""
    return {topic: (n, recorded.get(topic, 0)) for topic, n in published.items() if recorded.get(topic, 0) < n}
