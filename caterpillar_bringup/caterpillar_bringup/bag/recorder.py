"""The recorder node: serialized messages to MCAP in the rosbag2 layout.

It finds topics on the graph (every /caterpillar topic but the plant's lifecycle
transitions, and /clock, by default, or --topics / --regex), subscribes raw with a QoS that matches the publishers
(reliable and transient-local where they are, deep history), and writes the
bytes as they came: log time = receive time on the node's clock, publish time
= the sender's source timestamp. Chunks are closed every `flush_period`
seconds, so a SIGKILL loses at most that much; SIGINT/SIGTERM finish the file
with its summary and index.
"""

from __future__ import annotations

import argparse
import json
import re
import sys

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from segment_controller import signals

from ..inspect_graph import InspectError, message_class
from .errors import BagError
from .writer import INFINITE, BagWriter

# the run's topics; not the plant's lifecycle transitions (rcl publishes them, volatile, from before
# any recorder is there: a recording could not hold them all)
DEFAULT_REGEX = r"^(/caterpillar/(?!plant/transition_event$).*|/clock)$"


def _duration(d) -> dict:
    ns = d.nanoseconds
    if ns >= 2**63 - 1 or ns < 0 or ns == 0x7FFFFFFFFFFFFFFF:
        return dict(INFINITE)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def qos_dict(q) -> dict:
    """An rclpy QoSProfile as rosbag2 writes it in `offered_qos_profiles`."""
    return {"history": q.history.name.lower(), "depth": int(q.depth), "reliability": q.reliability.name.lower(),
            "durability": q.durability.name.lower(), "deadline": _duration(q.deadline),
            "lifespan": _duration(q.lifespan), "liveliness": q.liveliness.name.lower(),
            "liveliness_lease_duration": _duration(q.liveliness_lease_duration),
            "avoid_ros_namespace_conventions": bool(q.avoid_ros_namespace_conventions)}


class RecorderNode(Node):
    """The `recorder` node: subscribes raw to each wanted topic as it appears on the graph and
    writes its messages to the MCAP file at `path`."""
    def __init__(self, path: str, topics: list[str] | None = None, regex: str | None = None,
                 flush_period: float = 0.5, **kwargs) -> None:
        super().__init__("recorder", **kwargs)
        self.writer = BagWriter(path)
        self.topics = set(topics or [])
        self.regex = re.compile(regex or DEFAULT_REGEX) if not topics else None
        self.subs = {}
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(0.2, self._discover, clock=steady)
        self.create_timer(flush_period, self.writer.flush, clock=steady)
        self._discover()

    def _wanted(self, topic: str) -> bool:
        return topic in self.topics if self.regex is None else bool(self.regex.match(topic))

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self.subs or not self._wanted(topic):
                continue
            pubs = self.get_publishers_info_by_topic(topic)
            if not pubs:
                continue
            type_name = types[0]
            offered = [p.qos_profile for p in pubs]
            reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
            latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                             reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
            hashes = {str(p.topic_type_hash) for p in pubs}
            type_hash = hashes.pop() if len(hashes) == 1 else ""
            try:
                self.writer.add_topic(topic, type_name, [qos_dict(q) for q in offered],
                                      type_hash if type_hash.startswith("RIHS01_") else "")
                msg_type = message_class(type_name)
            except (BagError, InspectError, ValueError) as exc:
                self.get_logger().error(f"cannot record {topic} ({type_name}): {exc}")
                self.subs[topic] = None
                continue
            self.subs[topic] = self.create_subscription(
                msg_type, topic, lambda data, t=topic: self._on_message(t, data, None), qos, raw=True)
            self.get_logger().info(f"recording {topic} [{type_name}]")

    def _on_message(self, topic: str, data: bytes, info) -> None:
        now = self.get_clock().now().nanoseconds
        source = info.get("source_timestamp") if isinstance(info, dict) else None
        self.writer.write(topic, data, now, source if source else now)

    def close(self) -> dict:
        """Finish the file (summary and index); return the number of messages written per topic."""
        self.writer.close()
        return dict(self.writer.counts)


def main(args=None) -> None:
    """Record to the .mcap path of the command line (`args`: argv, ROS arguments included) until
    SIGINT or SIGTERM; exit with status 2 if the file cannot be written."""
    from rclpy.utilities import remove_ros_args

    argv = sys.argv if args is None else args
    ap = argparse.ArgumentParser(prog="recorder", description=__doc__.splitlines()[0])
    ap.add_argument("path", help="output .mcap file")
    ap.add_argument("--topics", nargs="+", help="record exactly these topics")
    ap.add_argument("--regex", help=f"record topics matching this regex (default {DEFAULT_REGEX})")
    ap.add_argument("--flush-period", type=float, default=0.5, help="seconds between chunk flushes")
    opts = ap.parse_args(remove_ros_args(args=argv)[1:])
    signals.interruptible()
    rclpy.init(args=argv)
    node = None
    try:
        node = RecorderNode(opts.path, opts.topics, opts.regex, opts.flush_period)
        from rclpy.experimental import EventsExecutor

        ex = EventsExecutor()
        ex.add_node(node)
        while rclpy.ok():
            ex.spin_once(timeout_sec=0.1)
    except BagError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            counts = node.close()
            print("recorded " + json.dumps({"path": opts.path, "counts": counts}), file=sys.stderr, flush=True)
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
