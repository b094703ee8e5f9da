"""`caterpillar replay`: a recording back on the graph.

Replay republishes the recorded bytes on their topics with the original timing
(log times) scaled by --rate, with each topic's recorded QoS (reliability,
durability), and publishes /clock with the recorded time unless the bag holds
/clock itself, so sim-time subscribers follow. A body state recorded before
caterpillar_msgs/BodyState had `height` and `pitch` goes out as today's message with
both empty (segment_controller.wire.upgrade_body_state).
"""

from __future__ import annotations

import time
from pathlib import Path

import yaml
from mcap.reader import make_reader

from segment_controller import wire

from . import reader
from .errors import BagError

BODY_STATE = "caterpillar_msgs/BodyState"


def replay(path: str | Path, domain: int | None, rate: float = 1.0, topics: list[str] | None = None,
           start: float | None = None, end: float | None = None, loop: bool = False,
           on_publish=None) -> dict[str, int]:
    """Publish the recording; returns counts per topic. on_publish(topic, scheduled, actual) for timing."""
    import rclpy
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    from ..inspect_graph import Tool, message_class

    if not rate > 0:
        raise BagError(f"invalid --rate {rate}: must be > 0")
    path = Path(path)
    bi = reader.info(path)
    chosen = topics or sorted(bi.topics)
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    channels = {c.topic: c for c in summary.channels.values()}
    tool = Tool(domain, "replay")
    pubs, upgrade = {}, set()
    counts = {t: 0 for t in chosen}
    try:
        for t in chosen:
            if t not in channels:
                raise BagError(f"{path}: no topic {t} in this recording")
            ch = channels[t]
            offered = yaml.safe_load(ch.metadata.get("offered_qos_profiles") or "[]") or [{}]
            q = offered[0]
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                             reliability=ReliabilityPolicy.BEST_EFFORT if q.get("reliability") == "best_effort"
                             else ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if q.get("durability") == "transient_local"
                             else DurabilityPolicy.VOLATILE)
            schema = summary.schemas[ch.schema_id]
            pubs[t] = tool.node.create_publisher(message_class(schema.name), t, qos)
            if schema.name.replace("/msg/", "/") == BODY_STATE and not wire.schema_has_body_tail(schema.data):
                upgrade.add(t)  # recorded before BodyState had height and pitch: sent as today's, both empty
        clock_pub = None if "/clock" in chosen else tool.node.create_publisher(Clock, "/clock", 10)
        tool.spin(0.5)  # let subscribers match
        t0_bag = bi.start_ns + int((start or 0.0) * 1e9)
        t_end = bi.start_ns + int(end * 1e9) if end is not None else None
        while True:
            wall0 = time.monotonic()
            for _, ch, msg in reader.messages(path, chosen):
                if msg.log_time < t0_bag or (t_end is not None and msg.log_time > t_end):
                    continue
                due = wall0 + (msg.log_time - t0_bag) / 1e9 / rate
                while True:
                    left = due - time.monotonic()
                    if left <= 0:
                        break
                    time.sleep(min(left, 0.005))
                if clock_pub is not None:
                    ns = msg.log_time
                    c = Clock()
                    c.clock.sec, c.clock.nanosec = ns // 1_000_000_000, ns % 1_000_000_000
                    clock_pub.publish(c)
                pubs[ch.topic].publish(wire.upgrade_body_state(msg.data) if ch.topic in upgrade else msg.data)
                counts[ch.topic] += 1
                if on_publish is not None:
                    on_publish(ch.topic, due, time.monotonic())
            if not loop:
                break
        for p in pubs.values():  # let reliable subscribers take the last messages
            p.wait_for_all_acked(rclpy.duration.Duration(seconds=2.0))
        return counts
    finally:
        tool.close()
