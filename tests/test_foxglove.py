"""The Foxglove bridge, tested as a Foxglove client would use it.

The client (tests/foxglove_client.py) speaks the WebSocket protocol itself (subprotocol
foxglove.sdk.v1, JSON ops, binary frames) and decodes the forwarded CDR with rosbags from
the advertised schema text, independently of rclpy and of the bridge. Graphs and bridges
are real processes on the test's own ROS_DOMAIN_ID.
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import UNTIL_STOPPED
from tests.foxglove_client import Client, free_port, ros2_decoder
from tests.helpers import wait_for_line

EXE = os.path.join(os.path.dirname(sys.executable), "caterpillar")
ROOT = Path(__file__).resolve().parents[1]


def start_launch(*args, domain: int, log_dir: Path) -> subprocess.Popen:
    cmd = [EXE, "launch", "--domain", str(domain), "--log-dir", str(log_dir), "--json", *args]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def start_bridge(port: int, domain: int, *args) -> subprocess.Popen:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    return subprocess.Popen([EXE, "foxglove", "--port", str(port), *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)


def finish(proc: subprocess.Popen, timeout: float) -> tuple[str, str]:
    """communicate(); on a timeout kill it and its children (nothing is left behind), and fail."""
    try:
        return proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        subprocess.run(["pkill", "-KILL", "-P", str(proc.pid)], check=False)
        proc.kill()
        proc.communicate()
        raise


def stop(proc: subprocess.Popen, timeout: float = 30) -> tuple[str, str]:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    return finish(proc, timeout)


def bag_messages(path: Path, topic: str) -> dict[int, tuple[bytes, object]]:
    """tick -> (raw bytes, decoded) of a recorded topic, read with mcap-ros2-support."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out = {}
    with open(path, "rb") as fh:
        for _, _, msg, decoded in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=[topic]):
            out[decoded.tick] = (msg.data, decoded)
    return out


# ---------------------------------------------------------------------------- no ROS: the scene
def test_scene_draws_every_mass_spring_and_leg_at_the_body_state():
    from caterpillar_bringup.live import scene

    x = np.array([0.0, 0.5, 1.0, 1.5])  # cm
    alpha = np.array([10.0, 0.0, 10.0, 0.0])
    grip = np.array([True, False, False, False])
    phase = np.array([0.0, math.pi, 2 * math.pi - 1e-9])
    update = json.loads(json.dumps(scene.scene_update(1_500_000_000, x, alpha, grip, phase)))
    (entity,) = update["entities"]
    assert entity["timestamp"] == {"sec": 1, "nsec": 500_000_000} and entity["frame_id"] == "world"
    assert [s["pose"]["position"]["x"] for s in entity["spheres"]] == pytest.approx(x / 100)  # cm -> m
    legs = [c for c in entity["cubes"] if c["size"]["z"] == pytest.approx(scene.LEG_H)]
    assert [c["pose"]["position"]["x"] for c in legs] == pytest.approx([0.0, 0.01])  # the legged masses only
    assert legs[0]["color"] == scene.GRIP and legs[1]["color"] == scene.SLIDE
    springs = entity["lines"][0]
    assert len(springs["points"]) == 2 * 3 and springs["type"] == 2  # a line list: one segment per spring
    first, last = springs["colors"][0], springs["colors"][-1]
    for key in "rgb":  # the colour of a phase is cyclic: 0 and 2 pi look the same, pi is the opposite hue
        assert first[key] == pytest.approx(last[key], abs=1e-6)
    assert springs["colors"][2] != first
    tf = scene.frame_transforms(0, x)["transforms"]
    assert {t["child_frame_id"]: t["translation"]["x"] for t in tf} == pytest.approx({"body": 0.0, "caterpillar": 0.0075})


def test_scene_lifts_each_mass_and_its_leg_by_the_body_states_height():
    # the body with weight: BodyState.height (cm, each module's lowest point above the ground) raises the
    # mass, its leg and its springs by that much (in m); on the line (no heights) nothing moves
    from caterpillar_bringup.live import scene

    x, alpha, grip, phase = np.array([0.0, 0.5, 1.0]), np.array([10.0, 10.0, 10.0]), np.zeros(3, bool), np.zeros(2)
    flat = scene.scene_update(0, x, alpha, grip, phase)["entities"][0]
    lifted = scene.scene_update(0, x, alpha, grip, phase, [0.0, 0.3, 0.0])["entities"][0]
    dz = [b["pose"]["position"]["z"] - a["pose"]["position"]["z"] for a, b in zip(flat["spheres"], lifted["spheres"])]
    assert dz == pytest.approx([0.0, 0.003, 0.0])
    legs = [c for c in lifted["cubes"] if c["size"]["z"] == pytest.approx(scene.LEG_H)]
    assert [c["pose"]["position"]["z"] for c in legs] == pytest.approx([scene.LEG_H / 2, 0.003 + scene.LEG_H / 2,
                                                                         scene.LEG_H / 2])
    springs = lifted["lines"][0]["points"]
    zs = [s["pose"]["position"]["z"] for s in lifted["spheres"]]
    assert [p["z"] for p in springs] == pytest.approx([zs[i] for i in (0, 1, 1, 2)])  # spring k: mass k to k + 1
    assert scene.scene_update(0, x, alpha, grip, phase, [])["entities"][0]["spheres"] == flat["spheres"]


def test_bad_bridge_options_are_one_line_errors(tmp_path, ros_domain):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        for args, needle in ((["--port", "70000"], "--port 70000"), (["--topics", "(", "--port", "0"], "regular expression"),
                             (["--port", str(port)], f"127.0.0.1:{port}")):
            out = subprocess.run([EXE, "foxglove", *args], capture_output=True, text=True, timeout=60,
                                 env=dict(os.environ, ROS_DOMAIN_ID=str(ros_domain)))
            assert out.returncode == 2, (args, out.stderr)
            lines = out.stderr.strip().splitlines()
            assert len(lines) == 1 and needle in lines[0] and "caterpillar foxglove: error:" in lines[0], out.stderr


# ---------------------------------------------------------------------------- a lockstep run
@pytest.mark.ros
def test_a_client_gets_every_topic_raw_with_the_recorders_schema_and_the_runs_time(ros_domain, tmp_path):
    port = free_port()
    bag = tmp_path / "run.mcap"
    # until stopped: a fixed duration ran out (2,000 ticks in 0.7 s) before the client had its messages
    proc = start_launch("--config", "model_ii", "--masses", "4", "--duration", str(UNTIL_STOPPED), "--record", str(bag),
                        "--foxglove", str(port), domain=ros_domain, log_dir=tmp_path)
    try:
        client, idle = Client(port), Client(port)
        state_ch = client.channel("/caterpillar/body/state")
        phase_ch = client.channel("/caterpillar/segment_1/phase")
        scene_ch = client.channel("/caterpillar/scene")
        assert {"time", "parameters", "services"} <= set(client.server_info["capabilities"])
        subs = {client.subscribe(state_ch["id"]): "state", client.subscribe(phase_ch["id"]): "phase",
                client.subscribe(scene_ch["id"]): "scene"}
        client.pump(60, until=lambda: len(client.messages) > 300 and len(client.of(3)) > 5)
        idle.pump(1.0)
        graph_topics = {f"/caterpillar/segment_{k}/{t}" for k in range(3) for t in ("phase", "shear")} | {
            "/caterpillar/body/state", "/caterpillar/body/markers", "/clock"}
        for topic in graph_topics:  # each within a second or so of appearing (discovery runs every second)
            client.channel(topic, wait=30)
        advertised = {c["topic"]: c for c in client.channels.values()}
    finally:
        out, err = stop(proc, 60)
    assert proc.returncode == 130, err  # Ctrl-C
    final_tick = json.loads(out.strip().splitlines()[-1])["final_tick"]
    for c in (client, idle):
        c.close()
    assert graph_topics <= set(advertised), sorted(advertised)
    # the same schema text the recorder wrote, with the ROS 2 type as schema name, cdr, raw
    from mcap.reader import make_reader

    with open(bag, "rb") as fh:
        summary = make_reader(fh).get_summary()
    recorded = {ch.topic: summary.schemas[ch.schema_id] for ch in summary.channels.values()}
    for topic in graph_topics:
        ch = advertised[topic]
        assert ch["encoding"] == "cdr" and ch["schemaEncoding"] == "ros2msg"
        assert ch["schemaName"] == recorded[topic].name and ch["schema"] == recorded[topic].data.decode(), topic
    # only what it subscribed to: a client that subscribed to nothing got no message
    assert {s for s, _, _ in client.messages} <= set(subs) and not idle.messages
    # the bytes the plant published (the recorder's copy), decoded by rosbags to the same values
    decode = ros2_decoder(state_ch)
    states = bag_messages(bag, "/caterpillar/body/state")
    got = client.of(1)
    assert len(got) > 50
    for log_time, payload in got:
        msg = decode(payload)
        raw, ref = states[msg.tick]
        assert payload == raw
        assert list(msg.position) == list(ref.position) and list(msg.phase) == list(ref.phase)
        # log time is the run's simulated time, not the wall clock: the state's own stamp, its tick's
        # time (not the latest /clock the bridge heard, which may be ahead of a state that came late)
        assert log_time == msg.tick * 10_000_000 == msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec, (
            log_time, msg.tick)
    phases = bag_messages(bag, "/caterpillar/segment_1/phase")
    decode_phase = ros2_decoder(phase_ch)
    for _, payload in client.of(2):
        m = decode_phase(payload)
        assert m.segment == 1 and m.theta == phases[m.tick][1].theta
    # the server broadcast the run's time: multiples of the control tick, never backwards, within the run
    assert len(client.times) > 50 and client.times == sorted(client.times)
    assert all(t % 10_000_000 == 0 and t <= final_tick * 10_000_000 for t in client.times)
    # the scene: a sphere per mass where the recorded body was at the scene's time
    by_stamp = {ref.header.stamp.sec * 10**9 + ref.header.stamp.nanosec: ref for _, ref in states.values()}
    for _, payload in client.of(3):
        (entity,) = json.loads(payload)["entities"]
        ts = entity["timestamp"]["sec"] * 10**9 + entity["timestamp"]["nsec"]
        ref = by_stamp[ts]
        assert [s["pose"]["position"]["x"] for s in entity["spheres"]] == pytest.approx(
            [x / 100 for x in ref.position], abs=1e-12)
    # the shipped layout shows only topics the bridge serves
    layout = json.loads((ROOT / "docs" / "foxglove_layout.json").read_text())
    from caterpillar_bringup.live import layout as layout_mod

    assert layout_mod.topics_in(layout) <= set(advertised), layout_mod.topics_in(layout) - set(advertised)


# ---------------------------------------------------------------------------- parameters and services
@pytest.mark.ros
def test_parameters_and_set_grip_from_a_client(ros_domain, tmp_path):
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    port = free_port()
    proc = start_launch("--config", "model_ii", "--masses", "4", "--duration", str(UNTIL_STOPPED), "--foxglove", str(port),
                        domain=ros_domain, log_dir=tmp_path)
    try:
        wait_for_line(tmp_path / "plant.log", "graph complete")
        client = Client(port)
        # asked until the bridge has discovered every node (the plant's graph can be complete
        # before the bridge's is, on a busy machine)
        nodes = ["/caterpillar/plant"] + [f"/caterpillar/segment_{i}" for i in range(3)]
        deadline = time.monotonic() + 60
        while True:
            asked = len(client.ops("parameterValues"))
            client.send({"op": "getParameters", "parameterNames": [], "id": "all"})
            client.pump(20, until=lambda: len(client.ops("parameterValues")) > asked)
            values = {p["name"]: p["value"] for p in client.ops("parameterValues")[-1]["parameters"]}
            if all(any(name.startswith(n + ".") for name in values) for n in nodes):
                break
            assert time.monotonic() < deadline, f"after 60 s the bridge knew only {sorted(values)}"
            client.pump(0.5)
        # table 1's values, and Model (ii)'s legs resampled to 4 masses as the README says (mass i takes
        # the leg of mass round(11 i / 3) of 1 0 0 1 1 1 1 0 0 1 1 0; the head none): legs on masses 0, 1
        twelve = [1, 0, 0, 1, 1, 1, 1, 0, 0, 1, 1, 0]
        layout = [10.0 * twelve[round(11 * i / 3)] for i in range(3)] + [0.0]
        assert layout == [10.0, 10.0, 0.0, 0.0]
        assert values["/caterpillar/segment_1.omega"] == pytest.approx(3.14)
        assert values["/caterpillar/segment_2.epsilon"] == pytest.approx(0.2)
        assert values["/caterpillar/plant.alpha"] == layout
        assert not any(name.endswith(".L_bar") for name in values)  # only the settable ones are shown
        client.send({"op": "subscribeParameterUpdates", "parameterNames": ["/caterpillar/segment_1.omega"]})
        client.send({"op": "setParameters", "id": "set", "parameters": [
            {"name": "/caterpillar/segment_1.omega", "value": 2.5},
            {"name": "/caterpillar/segment_2.epsilon", "value": -1.0},
            {"name": "/caterpillar/plant.alpha", "value": [10.0, 0.0]}]})
        client.pump(20, until=lambda: any(o.get("id") == "set" for o in client.ops("parameterValues")))
        reply = {p["name"]: p["value"] for o in client.ops("parameterValues") if o.get("id") == "set"
                 for p in o["parameters"]}
        assert reply["/caterpillar/segment_1.omega"] == pytest.approx(2.5)
        assert reply["/caterpillar/segment_2.epsilon"] == pytest.approx(0.2)  # refused: unchanged
        assert reply["/caterpillar/plant.alpha"] == layout
        client.pump(2.0, until=lambda: len(client.ops("status")) >= 2)
        status = " | ".join(o["message"] for o in client.ops("status"))
        assert "segment_2.epsilon" in status and "must be >= 0" in status, status
        assert "plant.alpha" in status and "needs 4 entries" in status, status
        # the node itself changed: asked over ROS by a probe that is not the bridge
        from rclpy.parameter_client import AsyncParameterClient

        from tests.helpers import Probe

        probe = Probe(ros_domain)
        try:
            pc = AsyncParameterClient(probe.node, "/caterpillar/segment_1")
            assert pc.wait_for_services(10.0)
            got = probe.wait_future(pc.get_parameters(["omega"]))
            assert got.values[0].double_value == pytest.approx(2.5)
        finally:
            probe.close()
        # set_grip from the service panel: a CDR request written by rosbags, not by rclpy
        client.pump(30, until=lambda: "/caterpillar/set_grip" in client.services)  # advertised once discovered
        service = client.services["/caterpillar/set_grip"]
        store = get_typestore(Stores.EMPTY)
        for part, key in (("request", "SetGrip_Request"), ("response", "SetGrip_Response")):
            store.register(get_types_from_msg(service[part]["schema"], f"caterpillar_msgs/msg/{key}"))  # rosbags names
        Req = store.types["caterpillar_msgs/msg/SetGrip_Request"]
        client.call_service(service["id"], 7, store.serialize_cdr(Req(mass=1, alpha=0.0), Req.__msgtype__))
        client.pump(20, until=lambda: client.service_responses)
        (sid, call, enc, payload), = client.service_responses
        res = store.deserialize_cdr(payload, "caterpillar_msgs/msg/SetGrip_Response")
        assert (sid, call, enc) == (service["id"], 7, "cdr") and res.success, res
        assert res.previous_alpha == 10.0
        # and the body state forwarded afterwards carries it
        state_ch = client.channel("/caterpillar/body/state")
        client.messages.clear()
        sub = client.subscribe(state_ch["id"])
        decode = ros2_decoder(state_ch)
        client.pump(20, until=lambda: any(decode(p).alpha[1] == 0.0 for _, p in client.of(sub)))
        assert any(list(decode(p).alpha) == [10.0, 0.0, 0.0, 0.0] for _, p in client.of(sub))
        client.close()
    finally:
        proc.send_signal(signal.SIGINT)
        finish(proc, 60)
    log = (tmp_path / "foxglove.log").read_text()
    assert "FATAL" not in log and "Traceback" not in log, log[-2000:]


# ---------------------------------------------------------------------------- misbehaving clients
@pytest.mark.ros
@pytest.mark.slow  # about 50 s: the slow client's socket buffers (several MB) fill first
def test_misbehaving_clients_are_dropped_and_the_graph_runs_on(ros_domain, tmp_path):
    port = free_port()
    bridge = start_bridge(port, ros_domain, "--backlog", "64")
    proc = start_launch("--config", "model_ii", "--masses", "4", "--duration", str(UNTIL_STOPPED), domain=ros_domain,
                        log_dir=tmp_path)
    try:
        wait_for_line(tmp_path / "plant.log", "graph complete")
        rude = Client(port)
        rude.channel("/caterpillar/body/state")
        rude.ws.send(b"\x99not a protocol frame")
        rude.ws.send("{not json")
        rude.send({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": 99999}]})
        rude.send({"op": "unsubscribe", "subscriptionIds": [12345]})
        rude.pump(1.0)
        # a slow client: subscribed to everything, with a tiny receive buffer, and never reads
        slow_sock = socket.create_connection(("127.0.0.1", port))
        slow_sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1024)
        from websockets.sync.client import connect

        slow = connect(f"ws://127.0.0.1:{port}", sock=slow_sock, subprotocols=["foxglove.sdk.v1"],
                       max_size=None).__enter__()
        ids = []
        while not ids:  # serverInfo, then the advertisements: all it will ever read
            frame = slow.recv(timeout=10)
            if '"advertise"' in frame:
                ids = [c["id"] for c in json.loads(frame)["channels"]]
        slow.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": i, "channelId": c}
                                                                    for i, c in enumerate(ids)]}))
        # a client that vanishes mid-stream: subscribed, then its socket is cut without a close frame
        gone = Client(port)
        gone.subscribe(gone.channel("/caterpillar/body/state")["id"])
        gone.pump(1.0)
        gone.ws.socket.shutdown(socket.SHUT_RDWR)
        gone.ws.socket.close()
        # the graph runs on, and a well-behaved client is still served, while the bridge counts the
        # slow client's drops on /diagnostics (its outbox is bounded: the oldest message goes)
        good = Client(port)
        sub = good.subscribe(good.channel("/caterpillar/body/state")["id"])
        diag_ch = good.channel("/diagnostics")
        diag = good.subscribe(diag_ch["id"])
        decode_state, decode_diag = ros2_decoder(good.channel("/caterpillar/body/state")), ros2_decoder(diag_ch)

        def bridge_counts():
            for _, payload in good.of(diag):
                for st in decode_diag(payload).status:
                    if "Foxglove bridge" in st.name:
                        kv = {v.key: int(v.value) for v in st.values}
                        if kv["outbox_full_events"] + kv["slow_clients_disconnected"] > 0:
                            return kv
            return None

        good.pump(90, until=bridge_counts)
        assert bridge_counts(), "the slow client never filled its outbox"
        tick = max(decode_state(p).tick for _, p in good.of(sub))
        good.pump(30, until=lambda: max(decode_state(p).tick for _, p in good.of(sub)) > tick + 50)
        assert max(decode_state(p).tick for _, p in good.of(sub)) > tick + 50  # and the run goes on
        assert proc.poll() is None
        for c in (rude, good):
            c.close()
        slow.close()
    finally:
        _, err = stop(proc, timeout=60)
        b_out, b_err = stop(bridge)
    assert proc.returncode == 130, err  # stopped by us, not failed
    assert bridge.returncode == 0, b_err
    assert "Unknown binary opcode" in b_err or "Invalid message" in b_err, b_err[-3000:]
    assert "FATAL" not in b_err and "Traceback" not in b_err, b_err[-3000:]
    stats = json.loads(b_err.strip().splitlines()[-1].split("foxglove bridge ", 1)[1])
    assert stats["forwarded"]["/caterpillar/body/state"] > 20
    # the slow client's outbox filled (the oldest dropped, counted), or it was disconnected for it
    assert sum(stats["outbox_full_events"].values()) + stats["slow_clients_disconnected"] >= 1, b_err[-3000:]
    print("bridge", stats)


# ---------------------------------------------------------------------------- clients publishing
@pytest.mark.ros
def test_clients_publish_only_where_allowed(ros_domain):
    from rosbags.typesys import Stores, get_typestore

    from tests.helpers import Probe

    port = free_port()
    bridge = start_bridge(port, ros_domain)
    probe = Probe(ros_domain)
    try:
        from geometry_msgs.msg import PointStamped

        got = []
        probe.node.create_subscription(PointStamped, "/clicked_point", got.append, 10)
        client = Client(port)
        client.pump(1.0)
        client.send({"op": "advertise", "channels": [
            {"id": 1, "topic": "/clicked_point", "encoding": "cdr", "schemaName": "geometry_msgs/msg/PointStamped"},
            {"id": 2, "topic": "/caterpillar/segment_1/shear", "encoding": "cdr",
             "schemaName": "caterpillar_msgs/msg/SegmentShear"},
            {"id": 3, "topic": "/somewhere", "encoding": "cdr", "schemaName": "std_msgs/msg/String"}]})
        client.pump(30, until=lambda: len(client.ops("status")) >= 2)
        store = get_typestore(Stores.ROS2_JAZZY)
        P = store.types["geometry_msgs/msg/PointStamped"]
        H, T = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
        Pt = store.types["geometry_msgs/msg/Point"]
        data = store.serialize_cdr(P(header=H(stamp=T(sec=1, nanosec=2), frame_id="world"), point=Pt(x=0.25, y=0.5, z=0.0)),
                                   P.__msgtype__)
        probe.spin_until(lambda: probe.node.count_publishers("/clicked_point") > 0, timeout=20)
        deadline = time.monotonic() + 30  # sent until one arrives: the bridge's writer matches our reader in time
        while not got and time.monotonic() < deadline:
            client.ws.send(b"\x01" + (1).to_bytes(4, "little") + data)
            probe.spin_until(lambda: True, timeout=0.1)
            probe.ex.spin_once(timeout_sec=0.1)
        assert got and got[0].point.x == 0.25 and got[0].header.frame_id == "world"
        client.ws.send(b"\x01" + (2).to_bytes(4, "little") + b"\x00\x01\x00\x00junk")
        client.pump(30, until=lambda: len(client.ops("status")) >= 2)
        status = " | ".join(o["message"] for o in client.ops("status"))
        assert "/caterpillar/segment_1/shear" in status and "never publish" in status, status
        assert "/somewhere" in status and "may publish only" in status, status
        assert probe.node.count_publishers("/caterpillar/segment_1/shear") == 0  # nothing was created for it
        client.close()
    finally:
        probe.close()
        _, b_err = stop(bridge)
    stats = json.loads(b_err.strip().splitlines()[-1].split("foxglove bridge ", 1)[1])
    assert stats["refused_client_messages"] >= 1


# ---------------------------------------------------------------------------- replay
@pytest.mark.ros
def test_replay_foxglove_broadcasts_the_recordings_time(ros_domain, tmp_path):
    from mcap.reader import make_reader

    bag = ROOT / "bags" / "reference_model_ii.mcap"
    port = free_port()
    proc = subprocess.Popen([EXE, "replay", str(bag), "--rate", "2", "--loop", "--domain", str(ros_domain),
                             "--foxglove", str(port)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        client = Client(port, timeout=60)
        sub = client.subscribe(client.channel("/caterpillar/body/state", wait=60)["id"])
        client.pump(60, until=lambda: len(client.of(sub)) > 30 and len(client.times) > 30)
    finally:
        proc.send_signal(signal.SIGINT)  # --loop: it replays until stopped
        out, err = finish(proc, 120)
    assert proc.returncode == 130, err  # interrupted, as asked
    assert f"ws://127.0.0.1:{port}" in err
    from segment_controller import wire

    with open(bag, "rb") as fh:  # made before BodyState had height and pitch: replay sends today's message
        recorded = {bytes(m.data) if wire.schema_has_body_tail(sch.data) else wire.upgrade_body_state(m.data)
                    for sch, ch, m in make_reader(fh).iter_messages() if ch.topic == "/caterpillar/body/state"}
    from mcap_ros2.decoder import DecoderFactory

    with open(bag, "rb") as fh:  # the recording holds /clock: replay republishes it, and that is the time
        clock = {d.clock.sec * 10**9 + d.clock.nanosec for *_, d in
                 make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages(topics=["/clock"])}
    assert clock and len(client.times) > 30 and set(client.times) <= clock
    start = min(clock)
    for a, b in zip(client.times, client.times[1:]):  # forward, except where --loop starts over
        assert b >= a or b <= start + 1_000_000_000, (a, b)
    for log_time, payload in client.of(sub):
        assert log_time in clock  # the recording's time, not the wall clock
        assert payload in recorded
    client.close()


def test_the_committed_layout_is_what_layout_py_builds():
    from caterpillar_bringup.live import layout

    committed = json.loads((ROOT / "docs" / "foxglove_layout.json").read_text())
    assert committed == layout.build(), "regenerate: scripts/env.sh python -m caterpillar_bringup.live.layout"
    assert {"/caterpillar/scene", "/caterpillar/body/state", "/diagnostics"} <= layout.topics_in(committed)


def test_a_channel_refused_as_it_was_advertised_is_advertised_again(ros_domain):
    """The SDK sends a client a channel's advertisement before it accepts subscriptions to it: a
    client that subscribes at once is refused, and the SDK logs it with this line (foxglove-sdk's
    connected_client.rs). The bridge then advertises the channel again under a new id; the client,
    as Foxglove does, subscribes to the topic anew and gets its messages."""
    import logging

    import rclpy
    from std_msgs.msg import String

    from caterpillar_bringup.live import foxglove as bridge_mod
    from segment_controller.executor import WaitSetExecutor

    sdk_log = logging.getLogger("foxglove.websocket.connected_client")
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    bridge = bridge_mod.Bridge(port=0, context=ctx)
    talker = rclpy.create_node("talker", context=ctx)
    ex = WaitSetExecutor(context=ctx)
    try:
        pub = talker.create_publisher(String, "/chatter", 10)
        ex.add_node(bridge)
        ex.add_node(talker)
        client = Client(bridge.port)

        def chatter() -> list[int]:
            return [c["id"] for c in client.channels.values() if c["topic"] == "/chatter"]

        def spin_until(cond, timeout: float = 30.0) -> None:
            end = time.monotonic() + timeout
            while not cond() and time.monotonic() < end:
                ex.spin_once(timeout_sec=0.02)
                bridge.handle_requests()
                pub.publish(String(data="hello"))
                client.pump(0.02)
            assert cond()

        spin_until(lambda: chatter())
        old = chatter()[0]
        sid = client.subscribe(old)
        spin_until(lambda: client.of(sid))
        sdk_log.error("Client 127.0.0.1:1 attempted to subscribe to unknown channel: 99999")  # not ours
        spin_until(lambda: len(client.of(sid)) > 3)
        assert chatter() == [old]
        sdk_log.error(f"Client 127.0.0.1:1 attempted to subscribe to unknown channel: {old}")
        spin_until(lambda: chatter() and chatter() != [old])
        n = len(client.of(sid))
        spin_until(lambda: len(client.of(sid)) > n + 3)  # on the new channel, under the same subscription
        assert len(chatter()) == 1 and chatter()[0] > old
        assert client.subscribed[sid] == ("/chatter", chatter()[0])
        assert bridge.stats()["readvertised_channels"] == 1
        assert bridge.sinks["/chatter"] == 1  # the old channel's subscription ended, the new one counts
        assert "/chatter" in bridge.subs
        client.close()
    finally:
        bridge.close()
        talker.destroy_node()
        ex.shutdown()
        ctx.try_shutdown()
