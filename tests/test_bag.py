"""Recordings: real MCAP files from a real run, read back by readers nobody here wrote."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from caterpillar_bringup.bag import reader, schema
from caterpillar_bringup.bag.writer import BagWriter
from tests.helpers import published_counts

EXE = os.path.join(os.path.dirname(sys.executable), "caterpillar")


def test_schema_text_has_every_dependency_once_depth_first():
    text = schema.schema_text("caterpillar_msgs/msg/BodyState")
    blocks = text.split("\n" + "=" * 80 + "\n")
    names = [b.splitlines()[0] for b in blocks[1:]]
    assert names == ["MSG: std_msgs/Header", "MSG: builtin_interfaces/Time"]
    marker = schema.schema_text("visualization_msgs/msg/MarkerArray")
    deps = [line for line in marker.splitlines() if line.startswith("MSG: ")]
    assert len(deps) == len(set(deps)) and "MSG: visualization_msgs/Marker" == deps[0]
    assert "MSG: geometry_msgs/Point" in deps and "MSG: builtin_interfaces/Duration" in deps


@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory, domains):
    d = tmp_path_factory.mktemp("rec")
    bag = d / "run.mcap"
    domain = domains()
    out = subprocess.run([EXE, "launch", "--config", "model_ii", "--masses", "5", "--duration", "3",
                          "--record", str(bag), "--domain", str(domain), "--log-dir", str(d), "--json"],
                         capture_output=True, text=True, timeout=180)
    assert out.returncode == 0, out.stderr
    return bag, json.loads(out.stdout), d


def test_lockstep_recording_holds_every_message(recorded_run):
    bag, summary, log_dir = recorded_run
    bi = reader.info(bag)
    n = 300  # ticks: 3 s at 10 ms
    counts = {name: t.count for name, t in bi.topics.items()}
    # by the schedule: states, shears and clocks for ticks 0..n; phases for 0..n+1; markers every 10 ticks
    expected = {"/caterpillar/body/state": n + 1, "/clock": n + 1, "/caterpillar/body/markers": n // 10 + 1}
    for k in range(4):
        expected[f"/caterpillar/segment_{k}/shear"] = n + 1
        expected[f"/caterpillar/segment_{k}/phase"] = n + 2
    assert counts == expected
    assert counts == published_counts(log_dir)  # ... and what every node reports having published
    assert bi.profile == "ros2"


@pytest.mark.ros
def test_a_recorder_frozen_for_a_second_still_holds_every_message(ros_domain, tmp_path):
    """The lockstep graph does not wait for the recorder: the writers' history (1,000 samples)
    must cover a recorder that falls behind (SIGSTOP here, a starved process in real life). The
    recorder is frozen for 1.1 s, and the graph (every node lives in the plant's process here) is
    frozen with it for all but 0.1 s of that, so the backlog is the ticks of 0.1 s of running
    whatever this machine's speed: about 200 at the 2,000 ticks/s that N = 5 runs at here, within
    the history up to 10,000 ticks/s (a recorder frozen while the graph ran 0.4 s lost 30 to 70
    messages a topic once the graph ran at 2,000 ticks/s)."""
    from tests.helpers import wait_for_line

    bag = tmp_path / "run.mcap"
    proc = subprocess.Popen([EXE, "launch", "--config", "model_ii", "--masses", "5", "--duration", "60",
                             "--record", str(bag), "--domain", str(ros_domain), "--log-dir", str(tmp_path), "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def pid_of(pattern: str) -> int:
        pids = subprocess.run(["pgrep", "-f", pattern], capture_output=True, text=True).stdout.split()
        assert len(pids) == 1, (pattern, pids)
        return int(pids[0])

    try:
        wait_for_line(tmp_path / "plant.log", "graph complete", 90)
        recorder = pid_of(f"caterpillar_bringup.bag.recorder {bag}")
        graph = pid_of(f"caterpillar_bringup.run.container --plant .*{tmp_path}/params.yaml")
        time.sleep(0.3)
        os.kill(recorder, signal.SIGSTOP)
        os.kill(graph, signal.SIGSTOP)
        try:
            assert "run complete" not in (tmp_path / "plant.log").read_text()  # frozen mid-run
            time.sleep(1.0)
        finally:
            os.kill(graph, signal.SIGCONT)
        time.sleep(0.1)  # the graph runs on while the recorder stays frozen
        os.kill(recorder, signal.SIGCONT)
        out, err = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    counts = {name: t.count for name, t in reader.info(bag).topics.items()}
    assert counts == published_counts(tmp_path), err  # every message every node published


def test_rosbags_reads_every_message_with_the_published_values(recorded_run):
    from rosbags.highlevel import AnyReader

    bag, summary, _ = recorded_run
    seen: dict[str, int] = {}
    last_state = None
    with AnyReader([bag]) as r:
        for conn, _, raw in r.messages():
            msg = r.deserialize(raw, conn.msgtype)
            seen[conn.topic] = seen.get(conn.topic, 0) + 1
            if conn.topic == "/caterpillar/body/state":
                last_state = msg
    assert sum(seen.values()) == reader.info(bag).message_count
    assert last_state.tick == 300
    np.testing.assert_allclose(last_state.position, summary["final_positions"], rtol=0, atol=0)
    np.testing.assert_allclose(last_state.phase, summary["final_phases"], rtol=0, atol=0)


def test_mcap_ros2_support_decodes_every_message(recorded_run):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    bag, _, _ = recorded_run
    n, ticks = 0, []
    with open(bag, "rb") as fh:
        for _, ch, _, decoded in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            n += 1
            if ch.topic == "/caterpillar/segment_2/phase":
                ticks.append(decoded.tick)
                assert 0 <= decoded.theta < 2 * np.pi and decoded.segment == 2
    assert n == reader.info(bag).message_count
    assert ticks == list(range(302))


def test_channel_metadata_is_what_rosbag2_writes(recorded_run):
    import yaml
    from mcap.reader import make_reader

    bag, _, _ = recorded_run
    with open(bag, "rb") as fh:
        summary = make_reader(fh).get_summary()
    for ch in summary.channels.values():
        assert ch.message_encoding == "cdr"
        qos = yaml.safe_load(ch.metadata["offered_qos_profiles"])
        # the graph does not carry a publisher's history, so rosbag2 (and we) write "unknown", depth 0
        assert isinstance(qos, list) and qos and qos[0]["history"] in ("keep_last", "keep_all", "unknown")
        assert set(qos[0]) >= {"depth", "deadline", "lifespan", "liveliness", "liveliness_lease_duration",
                               "avoid_ros_namespace_conventions"}
        assert ch.metadata["topic_type_hash"].startswith("RIHS01_") or ch.metadata["topic_type_hash"] == ""
        if ch.topic.endswith("/phase"):
            assert qos[0]["reliability"] == "reliable" and qos[0]["durability"] == "transient_local"
    for s in summary.schemas.values():
        assert s.encoding == "ros2msg" and s.name.count("/") == 2


def test_a_killed_recorder_leaves_a_file_whose_chunks_all_recover(tmp_path, ros_domain):
    """SIGKILL mid-run: every chunk written before is recovered (chunks close every 0.5 s)."""
    domain = ros_domain
    bag = tmp_path / "killed.mcap"
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    rec = subprocess.Popen([EXE, "record", str(bag), "--domain", str(domain), "--topics", "/chatter_state"],
                           env=env, stderr=subprocess.PIPE)
    pub = subprocess.Popen([sys.executable, "-c", PUBLISHER, "400"], env=env, stdout=subprocess.PIPE, text=True)
    try:
        # killed once 300 messages have gone to the matched recorder (3 s at 100 Hz), however
        # long its discovery took
        for line in pub.stdout:
            if line.strip() == "published 300":
                break
        else:
            pytest.fail(f"the publisher ended before it had published 300 (exit {pub.wait()})")
        rec.send_signal(signal.SIGKILL)
        rec.wait()
        assert pub.wait(timeout=30) == 0
    finally:
        pub.kill()
        rec.kill()
    with pytest.raises(reader.BagError):
        reader.info(bag)
    counts = reader.recover(bag, tmp_path / "recovered.mcap")
    got = reader.info(tmp_path / "recovered.mcap")
    assert got.topics["/chatter_state"].count == counts["/chatter_state"]
    # 300 published at 100 Hz before the kill, chunks closed every 0.5 s: at least 150 survive
    assert counts["/chatter_state"] >= 150
    ticks = []
    from rosbags.highlevel import AnyReader

    with AnyReader([tmp_path / "recovered.mcap"]) as r:
        for conn, _, raw in r.messages():
            ticks.append(r.deserialize(raw, conn.msgtype).tick)
    assert ticks == list(range(ticks[0], ticks[0] + len(ticks)))  # nothing lost inside what survived


PUBLISHER = r"""
import sys, time, rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from caterpillar_msgs.msg import BodyState
rclpy.init()
node = rclpy.create_node("pub")
pub = node.create_publisher(BodyState, "/chatter_state", QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
while pub.get_subscription_count() < 1:
    time.sleep(0.05)
for i in range(int(sys.argv[1])):
    pub.publish(BodyState(tick=i, position=[0.1 * i] * 12))
    if (i + 1) % 100 == 0:
        print(f"published {i + 1}", flush=True)
    time.sleep(0.01)
"""


@pytest.mark.parametrize("content,needle", [
    (None, "no such file"), (b"", "empty file"), (b"not an mcap at all", "not an MCAP file"),
])
def test_bad_files_are_one_clear_line(tmp_path, content, needle):
    path = tmp_path / "bad.mcap"
    if content is not None:
        path.write_bytes(content)
    out = subprocess.run([EXE, "info", str(path)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert needle in out.stderr and len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr


def test_a_truncated_file_is_refused_and_recovered(recorded_run, tmp_path):
    bag, _, _ = recorded_run
    data = bag.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    out = subprocess.run([EXE, "info", str(cut)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "--recover" in out.stderr
    counts = reader.recover(cut, tmp_path / "fixed.mcap")
    assert 0 < sum(counts.values()) < reader.info(bag).message_count


def test_writer_refuses_a_path_that_is_not_mcap(tmp_path):
    with pytest.raises(Exception, match="must end in .mcap"):
        BagWriter(tmp_path / "x.bag")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_or_sigterm_finish_a_complete_file(tmp_path, sig, ros_domain):
    domain = ros_domain
    bag = tmp_path / "stopped.mcap"
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    rec = subprocess.Popen([EXE, "record", str(bag), "--domain", str(domain), "--topics", "/chatter_state"],
                           env=env, stderr=subprocess.PIPE, text=True)
    pub = subprocess.run([sys.executable, "-c", PUBLISHER, "150"], env=env, timeout=60)  # 1.5 s at 100 Hz
    assert pub.returncode == 0
    time.sleep(0.5)
    rec.send_signal(sig)
    _, err = rec.communicate(timeout=30)
    bi = reader.info(bag)  # has a summary: the writer finished
    assert bi.topics["/chatter_state"].count >= 100
    assert f'"/chatter_state": {bi.topics["/chatter_state"].count}' in err  # what the recorder says it wrote


def test_the_writer_holds_its_memory_flat_however_many_chunks_it_writes(tmp_path):
    """The chunk indexes wait on disk for the summary: 2,000 chunks of 30 topics add no memory
    (in the mcap package's list they would hold about 6 MB), and the summary still indexes every
    chunk, so both independent readers read every message."""
    import struct
    import tracemalloc

    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    path = tmp_path / "long.mcap"
    w = BagWriter(path)
    topics = [f"/caterpillar/t{k}" for k in range(30)]
    for topic in topics:
        w.add_topic(topic, "std_msgs/msg/Float64")
    payload = b"\x00\x01\x00\x00" + struct.pack("<d", 0.5)  # CDR little-endian: a Float64 of 0.5
    t = [0]

    def chunks(n: int) -> None:
        for _ in range(n):
            for topic in topics:
                t[0] += 1000
                w.write(topic, payload, t[0])
            w.flush()

    chunks(100)
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    chunks(2000)
    grown = tracemalloc.get_traced_memory()[0] - before
    tracemalloc.stop()
    w.close()
    assert grown < 300_000, f"{grown} bytes more after 2,000 chunks"
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
        assert len(summary.chunk_indexes) == 2100 and summary.statistics.message_count == 2100 * 30
        f.seek(0)
        assert sum(1 for _ in make_reader(f).iter_messages()) == 2100 * 30
    with AnyReader([path]) as r:
        values = [r.deserialize(raw, conn.msgtype).data for conn, _, raw in r.messages()]
    assert len(values) == 2100 * 30 and set(values) == {0.5}
