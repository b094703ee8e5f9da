"""The Foxglove bridge: the live graph over Foxglove's WebSocket protocol (`caterpillar foxglove`).

What it owns: one rclpy node (`foxglove_bridge`) and one Foxglove SDK WebSocket server in
the same process.

- Topics: every topic of the graph (or those matching --topics) is advertised as a `cdr`
  channel with its ROS 2 type as schema name and the `ros2msg` schema text that the
  recorder writes (bag/schema.py), as foxglove_bridge does; topics that appear later
  are advertised when they appear. The node subscribes to a topic (raw, with a QoS that
  matches its publishers) only while some client is subscribed to its channel, and
  forwards the bytes as they came. A client refused a channel that was being advertised
  (the SDK's race: the advertisement goes out before the channel accepts subscriptions)
  gets it advertised again under a new id. The SDK sends a client only the channels it
  subscribed to, each client through a bounded outbox (`--backlog` messages, the oldest
  dropped when it is full), so a slow client never slows the graph; the bridge counts
  those drop events per client (the SDK reports them in its log) and publishes them, with
  what it forwarded, on /diagnostics.
- The body as a 3-D scene: /caterpillar/scene (foxglove.SceneUpdate), /caterpillar/scene/tf
  (foxglove.FrameTransforms) and /caterpillar/scene/metrics (centre of mass, distance,
  phase lag), JSON, drawn from body/state by live/scene.py at most `--scene-rate` times a
  second of wall time.
- Time: with /clock on the graph (a lockstep run, a replay) log times are the run's time
  and the server broadcasts it (Foxglove's `time` capability), so plots and the timeline
  follow simulated time; without it, wall time (`--time` forces either). In sim time a
  body state, and the scene drawn from it, is logged at its own header stamp (the run's
  time of its tick), other topics at the latest /clock heard.
- Parameters: `omega`, `epsilon`, `sigma` of every /caterpillar/segment_<k> and `alpha`
  of /caterpillar/plant, named `/caterpillar/segment_3.omega` as foxglove_bridge names
  them; a set goes through the node's SetParameters service, and a refusal comes back
  as a status message with the node's reason and the unchanged value.
- Services: every service of the graph but the rcl_interfaces ones (set_grip), called
  with the client's CDR request and answered with the node's CDR response.
- Client publishing: only on topics matching `--client-publish` (default: the 3-D
  panel's tools, /clicked_point, /goal_pose, /initialpose), never on a topic of the
  control loop or the tools (/caterpillar/..., /clock, /diagnostics, /parameter_events,
  /rosout, /tf); the rest is refused with a status message and a log line.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import queue
import re
import sys
import threading
import time
from collections import Counter
from typing import Any

import numpy as np
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from segment_controller import runtime
from segment_controller.wire import header_stamp_ns

from ..bag import schema as ros2msg
from ..bag.errors import BagError
from ..inspect_graph import InspectError, message_class
from . import scene
from .calls import NODE_NAME, Calls, CallsMixin
from .errors import BridgeError
from .process import DEFAULT_CLIENT_PUBLISH, READY, add_options

SUBPROTOCOL = "foxglove.sdk.v1"
NEVER_FROM_CLIENTS = re.compile(r"^/(caterpillar(/.*)?|clock|diagnostics|parameter_events|rosout|tf|tf_static)$")
STATE_TOPIC = "/caterpillar/body/state"
JSON_SCHEMA = json.dumps({"type": "object"}).encode()  # Foxglove reads foxglove.* JSON by schema name
METRICS_SCHEMA = json.dumps({"type": "object", "properties": {
    "com_cm": {"type": "number"}, "distance_cm": {"type": "number"}, "phase_lag_rad": {"type": "number"}}}).encode()

log = logging.getLogger("caterpillar.foxglove")


class DropCounter(logging.Handler):
    """The SDK's log events the bridge acts on: 'outbox for client ... full' (a message dropped
    for a slow client) is counted; 'attempted to subscribe to unknown channel: N' for a channel
    the bridge has is the SDK's advertise race (it sends a channel's advertisement before it
    accepts subscriptions to it, so a client that subscribes at once can be refused), and asks
    the bridge, through `requests`, to advertise the channel again."""

    UNKNOWN = re.compile(r"subscribe to unknown channel: (\d+)")

    def __init__(self, requests: queue.SimpleQueue | None = None) -> None:
        super().__init__(level=logging.INFO)
        self.events: Counter = Counter()
        self.disconnected = 0
        self.requests = requests

    def emit(self, record: logging.LogRecord) -> None:
        """Act on one of the SDK's log records: count a full outbox for its client or a slow client disconnected (a full
        control queue), or ask for an unknown channel to be advertised again."""
        text = record.getMessage()
        m = re.search(r"outbox for client (\S+) full", text)
        if m:
            self.events[m.group(1)] += 1
        elif "control queue full" in text:  # the SDK drops a client whose control messages back up
            self.disconnected += 1
        elif self.requests is not None and (m := self.UNKNOWN.search(text)):
            self.requests.put(("readvertise", int(m.group(1))))


class Listener:
    """The server's callbacks (called on the SDK's threads): subscriptions and client channels go
    to the bridge's queue (handled on the main thread); parameters and services are calls."""

    def __init__(self, bridge: "Bridge") -> None:
        self.b = bridge

    def on_subscribe(self, client, channel) -> None:
        """A client subscribed to a channel: queued for the main thread, which subscribes its topic on ROS if no client
        had."""
        self.b.requests.put(("subscribe", channel.id, client.id))

    def on_unsubscribe(self, client, channel) -> None:
        """A client unsubscribed from a channel: queued for the main thread, which drops the topic's ROS subscription
        once no client wants it."""
        self.b.requests.put(("unsubscribe", channel.id, client.id))

    def on_client_advertise(self, client, channel) -> None:
        """A client advertised a channel to publish on: queued for the main thread, which makes a ROS publisher for it
        or refuses it."""
        self.b.requests.put(("advertise", client.id, channel.id, channel.topic, channel.encoding, channel.schema_name))

    def on_client_unadvertise(self, client, client_channel_id: int) -> None:
        """A client withdrew a channel of its own: queued for the main thread, which destroys its ROS publisher."""
        self.b.requests.put(("unadvertise", client.id, client_channel_id))

    def on_message_data(self, client, client_channel_id: int, data: bytes) -> None:
        """A message a client published on its channel: a copy of its bytes queued for the main thread, which publishes
        them on ROS (or counts them refused)."""
        self.b.requests.put(("publish", client.id, client_channel_id, bytes(data)))

    def on_get_parameters(self, client, param_names: list[str], request_id=None) -> list:
        """A client asked for parameters (every exposed one when `param_names` is empty): read through the bridge; a
        failure is sent as a status and answered with none."""
        try:
            return self.b.get_parameters(param_names)
        except Exception as exc:  # a failure reaches the client as a status, never kills the server's thread
            self.b.status(f"get parameters failed: {exc}")
            return []

    def on_set_parameters(self, client, parameters: list, request_id=None) -> list:
        """A client set parameters: set through the bridge, answered with the values read back; a failure is sent as a
        status and answered with none."""
        try:
            return self.b.set_parameters(parameters)
        except Exception as exc:
            self.b.status(f"set parameters failed: {exc}")
            return []

    def on_parameters_subscribe(self, param_names: list[str]) -> None:
        """The first client subscription to these parameters: their changes heard on /parameter_events are published to
        the clients from now on."""
        self.b.param_subscribed.update(param_names)

    def on_parameters_unsubscribe(self, param_names: list[str]) -> None:
        """The last client subscription to these parameters ended: their changes are no longer published."""
        self.b.param_subscribed.difference_update(param_names)


class Bridge(CallsMixin, Node):
    """The bridge: one rclpy node and the Foxglove WebSocket server it feeds (the module docstring). The main thread
    spins it and calls `handle_requests` for what the server's callbacks queued; a bad option or a port it cannot serve
    on raises BridgeError."""
    def __init__(self, *, host: str = "127.0.0.1", port: int = 8765, topics: str | None = None,
                 time_mode: str = "auto", scene_rate: float = 30.0, client_publish: str = DEFAULT_CLIENT_PUBLISH,
                 backlog: int = 1024, **kwargs) -> None:
        super().__init__(NODE_NAME, namespace="/caterpillar", start_parameter_services=False, **kwargs)
        import foxglove
        from foxglove.websocket import Capability

        if time_mode not in ("auto", "wall"):
            raise BridgeError(f"invalid --time {time_mode!r}: choose auto or wall")
        try:
            self.topic_re = re.compile(topics) if topics else None
            self.client_publish_re = re.compile(client_publish)
        except re.error as exc:
            raise BridgeError(f"invalid regular expression: {exc}") from None
        self.time_mode = time_mode
        self.scene_period = 1.0 / scene_rate if scene_rate > 0 else math.inf
        self.requests: queue.SimpleQueue = queue.SimpleQueue()
        self.param_subscribed: set[str] = set()
        self.fox = foxglove.Context()
        self.drops = DropCounter(self.requests)
        logging.getLogger("foxglove").addHandler(self.drops)
        self.calls = Calls(self.context)
        self.listener = Listener(self)
        try:
            self.server = foxglove.start_server(
                name="caterpillar", host=host, port=port, context=self.fox, server_listener=self.listener,
                capabilities=[Capability.Time, Capability.Parameters, Capability.Services, Capability.ClientPublish],
                supported_encodings=["cdr", "json"], message_backlog_size=backlog)
        except Exception as exc:  # port in use, bad host
            self.calls.close()
            reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise BridgeError(f"cannot serve on {host}:{port}: {reason}") from None
        self.host = host
        self.channels: dict[str, Any] = {}  # topic -> foxglove.Channel
        self.topic_of: dict[int, str] = {}  # channel id -> topic
        self.types: dict[str, str] = {}
        self.readvertised = 0
        self.sinks: Counter = Counter()  # topic -> subscribed clients
        self.subs: dict[str, Any] = {}  # topic -> ROS subscription, while a client wants it
        self.bridged_services: dict[str, str] = {}
        self.client_pubs: dict[tuple[int, int], Any] = {}  # (client, client channel) -> ROS publisher or None
        self.forwarded: Counter = Counter()
        self.refused = 0
        self.waiting_for_clock = 0
        self.has_clock = False
        self.clock_ns: int | None = None
        self.last_scene = 0.0
        self.grip = scene.GripCriterion()
        self.start_com: float | None = None
        self.scene_ch = foxglove.Channel(scene.SCENE_TOPIC, message_encoding="json", context=self.fox,
                                         schema=foxglove.Schema(name="foxglove.SceneUpdate", encoding="jsonschema",
                                                                data=JSON_SCHEMA))
        self.tf_ch = foxglove.Channel(scene.TF_TOPIC, message_encoding="json", context=self.fox,
                                      schema=foxglove.Schema(name="foxglove.FrameTransforms", encoding="jsonschema",
                                                             data=JSON_SCHEMA))
        self.metrics_ch = foxglove.Channel(scene.METRICS_TOPIC, message_encoding="json", context=self.fox,
                                           schema=foxglove.Schema(name="caterpillar.SceneMetrics",
                                                                  encoding="jsonschema", data=METRICS_SCHEMA))
        for ch in (self.scene_ch, self.tf_ch, self.metrics_ch):
            self.topic_of[ch.id()] = ch.topic()
        from rcl_interfaces.msg import ParameterEvent
        from rosgraph_msgs.msg import Clock as ClockMsg

        self._clock_type = ClockMsg
        self.clock_sub = None  # /clock for the time, only while some client is subscribed to something
        self.create_subscription(ParameterEvent, "/parameter_events", self._on_parameter_event, 100)
        from diagnostic_msgs.msg import DiagnosticArray

        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0, self._discover, clock=steady)
        self.create_timer(1.0, self._publish_diagnostics, clock=steady)
        self._discover()

    @property
    def port(self) -> int:
        """The port the server listens on (the one picked when 0 was asked for)."""
        return self.server.port

    def url(self) -> str:
        """The server's WebSocket address, ws://HOST:PORT."""
        return f"ws://{self.host}:{self.port}"

    # ------------------------------------------------------------------ time
    def now_ns(self) -> int:
        """The log time for a message, in ns: the latest /clock heard in sim time, else the wall clock's."""
        if self.time_mode == "wall" or self.clock_ns is None:
            return time.time_ns()
        return self.clock_ns

    def _on_clock(self, msg) -> None:
        self.clock_ns = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec
        self.server.broadcast_time(self.clock_ns)

    # ------------------------------------------------------------------ topics
    def _wanted(self, topic: str) -> bool:
        if topic.startswith("/foxglove") or topic in (scene.SCENE_TOPIC, scene.TF_TOPIC, scene.METRICS_TOPIC):
            return False
        return self.topic_re is None or bool(self.topic_re.search(topic))

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic == "/clock" and not self.has_clock and self.count_publishers(topic) > 0:
                self.has_clock = True
                if any(n > 0 for n in self.sinks.values()):
                    self._update_subscriptions()  # the time, for clients already watching
            if topic in self.channels or not self._wanted(topic) or not self.get_publishers_info_by_topic(topic):
                continue
            if all(p.node_name == NODE_NAME for p in self.get_publishers_info_by_topic(topic)):
                continue  # only our own /diagnostics so far
            type_name = types[0]
            try:
                ros2msg.schema_text(type_name)  # the type has a schema text: it can be bridged
                message_class(type_name)
            except (BagError, InspectError, ValueError) as exc:
                self.get_logger().error(f"cannot bridge {topic} ({type_name}): {exc}")
                self.channels[topic] = None
                continue
            self.types[topic] = type_name
            self._advertise(topic)
            if topic == STATE_TOPIC and any(n > 0 for n in self.sinks.values()):
                self._update_subscriptions()  # the scene was asked for before the body appeared
        self._discover_services()

    def _advertise(self, topic: str) -> None:
        import foxglove

        ch = foxglove.Channel(topic, message_encoding="cdr", context=self.fox,
                              schema=foxglove.Schema(name=self.types[topic], encoding="ros2msg",
                                                     data=ros2msg.schema_text(self.types[topic]).encode()))
        self.channels[topic] = ch
        self.topic_of[ch.id()] = topic  # an id is never reused: a replaced one keeps its topic for late unsubscribes
        self.get_logger().info(f"advertised {topic} [{self.types[topic]}] as channel {ch.id()}")

    def _readvertise(self, channel_id: int) -> None:
        """A client was refused a channel the bridge has (the SDK's advertise race): the channel is
        closed and advertised again under a new id, and clients subscribe to it anew, as Foxglove
        does when a topic is advertised again. The subscriptions to the old id end with it."""
        topic = self.topic_of.get(channel_id)
        ch = self.channels.get(topic) if topic is not None else None
        if ch is None or ch.id() != channel_id or topic not in self.types:
            return  # not one of ours, or replaced already
        ch.close()
        self._advertise(topic)
        self.readvertised += 1
        self.get_logger().warning(f"a client was refused channel {channel_id} ({topic}) as it was being "
                                  f"advertised: advertised again as channel {self.channels[topic].id()}")

    def _qos(self, topic: str) -> QoSProfile:
        offered = [p.qos_profile for p in self.get_publishers_info_by_topic(topic)]
        reliable = offered and all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
        latched = offered and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                          reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)

    def _ros_topics_wanted(self) -> set[str]:
        want = {t for t, n in self.sinks.items() if n > 0 and t in self.types}
        if any(self.sinks[t] > 0 for t in (scene.SCENE_TOPIC, scene.TF_TOPIC, scene.METRICS_TOPIC)):
            want.add(STATE_TOPIC)
        return want

    def _sim_time(self) -> bool:
        """Log and broadcast the run's time: /clock is on the graph (a lockstep run, a replay)."""
        return self.time_mode == "auto" and self.has_clock

    def _update_subscriptions(self) -> None:
        watching = any(n > 0 for n in self.sinks.values())
        if watching and self.clock_sub is None and self._sim_time():
            self.clock_sub = self.create_subscription(self._clock_type, "/clock", self._on_clock,
                                                      QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
        elif not watching and self.clock_sub is not None:
            self.destroy_subscription(self.clock_sub)
            self.clock_sub, self.clock_ns = None, None
        want = self._ros_topics_wanted()
        for topic in list(self.subs):
            if topic not in want:
                self.destroy_subscription(self.subs.pop(topic))
                self.get_logger().info(f"unsubscribed {topic}: no client wants it")
        for topic in want - set(self.subs):
            if topic not in self.types:
                continue  # the scene needs body/state, which is not on the graph (yet)
            is_state = topic == STATE_TOPIC
            # the channel is looked up at each message: it may have been advertised again since
            self.subs[topic] = self.create_subscription(
                message_class(self.types[topic]), topic,
                (lambda data, t=topic: self._on_state(self.channels[t], t, data)) if is_state else
                (lambda data, t=topic: self._forward(self.channels[t], t, data)), self._qos(topic), raw=True)
            self.get_logger().info(f"subscribed {topic} for Foxglove")

    def _forward(self, ch, topic: str, data: bytes) -> None:
        if self.clock_ns is None and self._sim_time():
            self.waiting_for_clock += 1  # no message with a wall-clock log time in a sim-time timeline
            return
        ch.log(data, log_time=self.now_ns())
        self.forwarded[topic] += 1

    def _on_state(self, ch, topic: str, data: bytes) -> None:
        # In sim time a body state is logged at its own stamp, the run's time of its tick (the
        # plant stamps it so in lockstep, and a replay keeps the recorded stamp): the latest
        # /clock heard may be seconds ahead of a state that reached this process late.
        t = header_stamp_ns(data) if self._sim_time() else None
        if t is None:
            if self.clock_ns is None and self._sim_time():
                self.waiting_for_clock += 1
                return
            t = self.now_ns()
        if self.sinks[topic] > 0:
            ch.log(data, log_time=t)
            self.forwarded[topic] += 1
        now = time.monotonic()
        if now - self.last_scene < self.scene_period:
            return
        self.last_scene = now
        from rclpy.serialization import deserialize_message

        msg = deserialize_message(data, message_class(self.types[topic]))
        pos = np.asarray(msg.position, dtype=float)
        if not (pos.size and np.all(np.isfinite(pos))):
            return  # the robot without ground truth: nothing to draw
        grip = self.grip(msg.alpha, msg.friction_coefficient, msg.resting_length)
        stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self.scene_ch.log(json.dumps(scene.scene_update(stamp_ns, pos, msg.alpha, grip, msg.phase, msg.height)).encode(),
                          log_time=t)
        self.tf_ch.log(json.dumps(scene.frame_transforms(stamp_ns, pos)).encode(), log_time=t)
        if self.start_com is None:
            self.start_com = float(pos.mean())
        self.metrics_ch.log(json.dumps(scene.metrics(pos, self.start_com, msg.phase)).encode(), log_time=t)
        self.forwarded[scene.SCENE_TOPIC] += 1

    # ------------------------------------------------------------------ requests from the server's threads
    def handle_requests(self) -> None:
        """Handle, on the main thread, what the server's callbacks queued: clients' subscriptions (then the ROS
        subscriptions follow them), re-advertisements, client channels and the messages clients publish."""
        changed = False
        while True:
            try:
                req = self.requests.get_nowait()
            except queue.Empty:
                break
            kind = req[0]
            if kind in ("subscribe", "unsubscribe"):
                topic = self.topic_of.get(req[1])
                if topic is None:
                    continue
                self.sinks[topic] += 1 if kind == "subscribe" else -1
                self.get_logger().info(f"client {req[2]} {kind}d {topic}")
                changed = True
            elif kind == "readvertise":
                self._readvertise(req[1])
            elif kind == "advertise":
                self._client_advertise(*req[1:])
            elif kind == "unadvertise":
                pub = self.client_pubs.pop((req[1], req[2]), None)
                if pub is not None:
                    self.destroy_publisher(pub)
            elif kind == "publish":
                pub = self.client_pubs.get((req[1], req[2]))
                if pub is None:
                    self.refused += 1
                    continue
                pub.publish(req[3])
        if changed:
            self._update_subscriptions()

    def _client_advertise(self, client: int, chan: int, topic: str, encoding: str, schema_name: str) -> None:
        reason = None
        if NEVER_FROM_CLIENTS.match(topic):
            reason = "a topic of the control loop or the tools; clients never publish there"
        elif not self.client_publish_re.search(topic):
            reason = f"clients may publish only on topics matching {self.client_publish_re.pattern}"
        elif encoding != "cdr":
            reason = f"encoding {encoding!r}: only cdr is forwarded to ROS"
        if reason is None:
            try:
                msg_type = message_class(ros2msg.normalize(schema_name))
            except (InspectError, BagError, ValueError) as exc:
                reason = str(exc)
        if reason is not None:
            self.client_pubs[(client, chan)] = None
            text = f"refused client {client}'s channel {topic} [{schema_name}]: {reason}"
            self.get_logger().warning(text)
            self.status(text)
            return
        self.client_pubs[(client, chan)] = self.create_publisher(msg_type, topic, 10)
        self.get_logger().info(f"client {client} publishes on {topic} [{schema_name}]")

    def status(self, message: str) -> None:
        """Send `message` to the Foxglove clients as an error status."""
        from foxglove import StatusLevel

        self.server.publish_status(message, StatusLevel.Error)

    # ------------------------------------------------------------------ diagnostics
    def stats(self) -> dict[str, Any]:
        """The bridge's counts: advertised topics, ROS subscriptions, messages forwarded per topic, outbox-full events
        per client, slow clients disconnected, refused client messages and re-advertised channels."""
        return {"advertised": sorted(t for t, c in self.channels.items() if c is not None),
                "ros_subscriptions": sorted(self.subs), "forwarded": dict(self.forwarded),
                "outbox_full_events": dict(self.drops.events), "slow_clients_disconnected": self.drops.disconnected,
                "refused_client_messages": self.refused, "readvertised_channels": self.readvertised}

    def _publish_diagnostics(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        s = self.stats()
        drops = sum(s["outbox_full_events"].values())
        values = [KeyValue(key="advertised_topics", value=str(len(s["advertised"]))),
                  KeyValue(key="ros_subscriptions", value=str(len(s["ros_subscriptions"]))),
                  KeyValue(key="forwarded", value=str(sum(s["forwarded"].values()))),
                  KeyValue(key="outbox_full_events", value=str(drops)),
                  KeyValue(key="slow_clients_disconnected", value=str(s["slow_clients_disconnected"])),
                  KeyValue(key="refused_client_messages", value=str(self.refused))]
        status = DiagnosticStatus(level=DiagnosticStatus.WARN if drops else DiagnosticStatus.OK,
                                  name=f"{self.get_fully_qualified_name()}: Foxglove bridge",
                                  message=f"{self.url()}; {drops} outbox-full events (slow clients)", values=values)
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(arr)

    def close(self) -> None:
        """Stop the server, remove the SDK log handler, and destroy the calls' node and the bridge's."""
        self.server.stop()
        logging.getLogger("foxglove").removeHandler(self.drops)
        self.calls.close()
        self.destroy_node()


STOP = threading.Event()


def validate(*, port: int, topics: str | None, client_publish: str, backlog: int, scene_rate: float) -> None:
    """Refuse bad options before any node starts."""
    if not 0 <= port <= 65535:
        raise BridgeError(f"invalid --port {port}: 0-65535 (0 picks a free port)")
    if backlog < 1:
        raise BridgeError(f"invalid --backlog {backlog}: at least 1 message")
    if not scene_rate > 0:
        raise BridgeError(f"invalid --scene-rate {scene_rate}: must be > 0")
    for flag, text in (("--topics", topics), ("--client-publish", client_publish)):
        try:
            re.compile(text or "")
        except re.error as exc:
            raise BridgeError(f"invalid {flag} {text!r}: not a regular expression ({exc})") from None


def run(*, host: str = "127.0.0.1", port: int = 8765, domain: int | None = None, topics: str | None = None,
        time_mode: str = "auto", scene_rate: float = 30.0, client_publish: str = DEFAULT_CLIENT_PUBLISH,
        backlog: int = 1024, ros_args: list[str] | None = None, out=sys.stderr) -> dict[str, Any]:
    """Serve until SIGINT/SIGTERM; returns the bridge's counts."""
    import foxglove

    validate(port=port, topics=topics, client_publish=client_publish, backlog=backlog, scene_rate=scene_rate)
    logging.basicConfig(level=logging.WARNING, format="[%(levelname)s] [%(name)s]: %(message)s")
    logging.getLogger("foxglove").setLevel(logging.INFO)
    foxglove.set_log_level("INFO")
    STOP.clear()
    with runtime.ros_context(["foxglove", "--ros-args", *ros_args] if ros_args else ["foxglove"], STOP, domain):
        bridge = Bridge(host=host, port=port, topics=topics, time_mode=time_mode, scene_rate=scene_rate,
                        client_publish=client_publish, backlog=backlog)
        # the project's executor, as every node process's: rclpy 7.1.6's EventsExecutor here sometimes
        # never came back from spin_once once the graph had gone quiet, and Ctrl-C could not stop the bridge
        ex = runtime.make_executor(runtime.DEFAULT_EXECUTOR)
        ex.add_node(bridge)
        print(f"{READY}{bridge.url()}: in Foxglove, Open connection > Foxglove WebSocket > "
              f"{bridge.url()}", file=out, flush=True)
        try:
            while rclpy.ok() and not STOP.is_set():
                ex.spin_once(timeout_sec=0.02)
                bridge.handle_requests()
        finally:
            stats = bridge.stats()
            bridge.close()
        print("foxglove bridge " + json.dumps({k: stats[k] for k in ("forwarded", "outbox_full_events",
                                                                     "slow_clients_disconnected",
                                                                     "refused_client_messages")}), file=out, flush=True)
        return stats


def main(args=None) -> None:
    """The `python -m caterpillar_bringup.live.foxglove` entry (the bridge's process): parse the bridge's options and
    ROS arguments and `run` it until stopped; a BridgeError exits with EXIT_USAGE."""
    from rclpy.utilities import remove_ros_args

    argv = sys.argv if args is None else args
    ap = argparse.ArgumentParser(prog="foxglove_bridge", description=__doc__.splitlines()[0])
    add_options(ap)
    opts = ap.parse_args(remove_ros_args(args=argv)[1:])
    ros_args = argv[argv.index("--ros-args") + 1:] if "--ros-args" in argv else None
    try:
        run(host=opts.host, port=opts.port, topics=opts.topics, time_mode=opts.time, scene_rate=opts.scene_rate,
            client_publish=opts.client_publish, backlog=opts.backlog, ros_args=ros_args)
    except BridgeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(runtime.EXIT_USAGE)


if __name__ == "__main__":
    main()
