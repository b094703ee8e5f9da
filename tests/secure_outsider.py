"""A participant outside a secure run (tests/test_secure.py): how it joins is in its
environment (plain UDP, a certificate of another authority, ...). For SECONDS it lists
the graph, counts the run's body states it receives, and publishes shears with the
run's id on a segment's topic; then it prints what it saw as one JSON line."""

import json
import sys
import time

import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy

from caterpillar_msgs.msg import BodyState, SegmentShear


def main() -> None:
    seconds, run_id = float(sys.argv[1]), sys.argv[2]
    rclpy.init()
    node = rclpy.create_node("outsider")
    states = []
    node.create_subscription(BodyState, "/caterpillar/body/state", lambda m: states.append(m.tick),
                             QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
    pub = node.create_publisher(SegmentShear, "/caterpillar/segment_1/shear", 10)
    end, sent, tick = time.monotonic() + seconds, 0, 0
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.02)
        tick = (states[-1] + 2) if states else tick + 1  # the coming ticks, were it let in
        m = SegmentShear(segment=1, tick=tick, shear=123.0, run_id=run_id)
        m.header.frame_id = "body"
        pub.publish(m)
        sent += 1
    topics = sorted(n for n, _ in node.get_topic_names_and_types() if n.startswith("/caterpillar"))
    nodes = sorted(node.get_node_names())
    print(json.dumps({"topics": topics, "nodes": nodes, "states": len(states), "sent": sent,
                      "subscribers": pub.get_subscription_count()}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()
