"""Reading and replaying recordings: analyze, replay, and the live inspection tools."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from caterpillar_bringup.bag import reader
from caterpillar_bringup.bag.writer import BagWriter
from caterpillar_bringup.science import analysis, config, recording, reference

EXE = os.path.join(os.path.dirname(sys.executable), "caterpillar")
REF = Path(__file__).resolve().parents[1] / "bags" / "reference_model_ii.mcap"
pytestmark = pytest.mark.ros


def test_analyze_the_reference_recording_equals_the_reference_integrator():
    # bags/reference_model_ii.mcap: caterpillar launch --config model_ii --masses 12 --duration 10
    # --set feedback=printed --record ... (table 1's sigma as printed)
    summary, _ = recording.analyze(REF)
    ref = analysis.summarize_trajectory(reference.simulate(config.load("model_ii", {"duration": 10.0,
                                                                                      "feedback": "printed"})))
    for key in ("distance_cm", "speed_cm_s", "phase_lag_rad"):
        assert summary[key] == pytest.approx(ref[key], abs=1e-9), key
    assert summary["gait"] == ref["gait"]
    np.testing.assert_allclose(summary["final_positions"], ref["final_positions"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(summary["final_phases"], ref["final_phases"], rtol=0, atol=1e-9)


def test_analyze_cli_json_and_plot(tmp_path):
    png = tmp_path / "run.png"
    out = subprocess.run([EXE, "analyze", str(REF), "--json", "--plot", str(png)], capture_output=True,
                         text=True, timeout=120, check=True)
    s = json.loads(out.stdout)
    assert set(s) >= {"distance_cm", "speed_cm_s", "phase_lag_rad", "gait", "final_positions", "final_phases"}
    assert png.read_bytes().startswith(b"\x89PNG") and png.stat().st_size > 20_000


def test_the_snapshots_of_a_recording_span_one_cycle_and_legless_masses_never_grip():
    from caterpillar_bringup.science import figures

    _, series = recording.analyze(REF)
    ft = series["fine_t"]
    assert np.all(np.diff(ft) > 0) and ft[-1] - ft[0] <= 20.0  # every tick of the last (up to) 20 s
    idx = figures.last_cycle(ft, series["fine_phase"][:, 0])
    th0 = np.unwrap(series["fine_phase"][:, 0])
    assert abs((th0[idx[-1]] - th0[idx[0]]) - 2 * np.pi) < 0.1  # one full turn of oscillator 0
    rl = series["fine_resting_length"]
    grip = figures.gripping(series["fine_alpha"], series["fine_friction_coefficient"], 0.5 * (rl.min() + rl.max()))
    alpha = series["fine_alpha"]
    assert not np.any(grip[alpha == 0])  # Model (ii) has legless masses: they never grip
    assert np.any(grip[alpha > 0]) and not np.all(grip[alpha > 0])  # legs grip and release over a cycle


def test_a_bag_without_caterpillar_topics_and_unknown_topics_are_clear_errors(tmp_path):
    bag = tmp_path / "other.mcap"
    w = BagWriter(bag)
    w.add_topic("/chatter", "std_msgs/msg/String")
    w.write("/chatter", b"\x00\x01\x00\x00\x03\x00\x00\x00hi\x00", 1)
    w.close()
    out = subprocess.run([EXE, "analyze", str(bag)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "no /caterpillar/body/state" in out.stderr
    out = subprocess.run([EXE, "replay", str(REF), "--topics", "/caterpillar/nothing", "--domain", "3"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "/caterpillar/nothing" in out.stderr and "Traceback" not in out.stderr
    out = subprocess.run([EXE, "replay", str(REF), "--rate", "0", "--domain", "3"], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 2 and "--rate" in out.stderr


def test_a_corrupted_recording_is_a_clear_error_and_recovers(tmp_path):
    from mcap.reader import make_reader

    with open(REF, "rb") as fh:
        chunk = make_reader(fh).get_summary().chunk_indexes[1]  # every chunk holds body states
    data = bytearray(REF.read_bytes())
    middle = chunk.chunk_start_offset + chunk.chunk_length // 2
    for i in range(middle, middle + 400):
        data[i] ^= 0xFF
    bad = tmp_path / "corrupt.mcap"
    bad.write_bytes(bytes(data))
    out = subprocess.run([EXE, "analyze", str(bad)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "corrupted data" in out.stderr and "Traceback" not in out.stderr
    counts = reader.recover(bad, tmp_path / "fixed.mcap")
    assert 0 < counts["/caterpillar/body/state"] < 1001
    assert reader.info(tmp_path / "fixed.mcap").topics["/caterpillar/body/state"].count == counts["/caterpillar/body/state"]


def test_replay_is_complete_and_keeps_the_timing(ros_domain):
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from caterpillar_msgs.msg import BodyState
    from tests.helpers import Probe

    probe = Probe(ros_domain)
    arrivals: list[tuple[float, int]] = []
    # the time the middleware received each message (its message info), not when this process got round
    # to it: under load the probe drains a backlog far slower than DDS receives it
    probe.node.create_subscription(
        BodyState, "/caterpillar/body/state",
        lambda m, info: arrivals.append((info["received_timestamp"] / 1e9, m.tick)),
        QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    rate = 2.0
    proc = subprocess.Popen([EXE, "replay", str(REF), "--rate", str(rate), "--domain", str(ros_domain),
                             "--topics", "/caterpillar/body/state", "/clock"], stderr=subprocess.PIPE, text=True)
    try:
        probe.spin_until(lambda: proc.poll() is not None, 60)
        probe.spin_until(lambda: len(arrivals) >= 1001, 10)
    finally:
        if proc.poll() is None:
            proc.kill()
        probe.close()
    assert proc.returncode == 0, proc.stderr.read()
    ticks = [t for _, t in arrivals]
    assert sorted(ticks) == list(range(1001))  # every body state, once
    # A replay paced at `rate` sends tick k at its start + (recorded log time of k) / rate, and the
    # middleware receives it later by the line's delay only: the earliest offset (reception - log
    # time / rate) of a late window equals the earliest of an early one, however busy this machine
    # is, as long as some message of each window is sent promptly. Each window is 150 ticks (0.75 s of
    # replay at rate 2; a busy machine stalls a process for up to about 0.5 s). The early window
    # starts after the burst in which the first ticks arrive (transient-local history, delivered as
    # the subscription matches, up to 3 s after the replay started); the late one holds the last 150
    # ticks. A replay 10 % off its rate drifts between them by at least 0.1 s; a quiet run, by 0.0001 s.
    logged = _log_times(REF, "/caterpillar/body/state")
    offset = {tick: t - logged[tick] / rate for t, tick in arrivals}
    first = min(t for t, _ in arrivals)
    burst_end = max(tick for t, tick in arrivals if t < first + 0.1) + 1
    assert burst_end <= 650, f"the probe matched the replay only at tick {burst_end}: no early window"
    early = min(offset[k] for k in range(burst_end, burst_end + 150))
    late = min(offset[k] for k in range(851, 1001))
    assert logged[1000] - logged[burst_end] == pytest.approx((1000 - burst_end) * 0.01, abs=0.05)  # as recorded
    assert abs(late - early) < 0.06, (early, late)


def _log_times(path: Path, topic: str) -> dict[int, float]:
    """Tick -> log time (s) of `topic`'s messages in `path`, read with the mcap library."""
    from mcap.reader import make_reader
    from rclpy.serialization import deserialize_message

    from caterpillar_msgs.msg import BodyState
    from segment_controller import wire

    def state(sch, data):  # a recording made before BodyState had height and pitch ends at run_id
        return deserialize_message(data if wire.schema_has_body_tail(sch.data) else wire.upgrade_body_state(data),
                                   BodyState)

    with open(path, "rb") as f:
        return {state(sch, m.data).tick: m.log_time / 1e9 for sch, _, m in make_reader(f).iter_messages(topics=[topic])}


def test_live_tools_on_a_looping_replay(ros_domain, tmp_path):
    proc = subprocess.Popen([EXE, "replay", str(REF), "--domain", str(ros_domain), "--loop"],
                            stderr=subprocess.DEVNULL)
    try:
        time.sleep(1.5)
        # echo and hz see the replayed messages
        echo = subprocess.run([EXE, "echo", "/caterpillar/body/state", "--once", "--json", "--domain",
                               str(ros_domain)], capture_output=True, text=True, timeout=60)
        assert echo.returncode == 0, echo.stderr
        assert "tick" in json.loads(echo.stdout.splitlines()[0])
        hz = subprocess.run([EXE, "hz", "/caterpillar/body/state", "--duration", "1.5", "--json", "--domain",
                             str(ros_domain)], capture_output=True, text=True, timeout=60)
        assert hz.returncode == 0, hz.stderr
        assert json.loads(hz.stdout.splitlines()[-1])["rate_hz"] > 50
        out = subprocess.run([EXE, "graph", "--dot", "-", "--png", str(tmp_path / "graph.png"), "--wait", "4",
                              "--domain", str(ros_domain)], capture_output=True, text=True, timeout=60, check=True)
        topics = subprocess.run([EXE, "topics", "--json", "--wait", "4", "--domain", str(ros_domain)],
                                capture_output=True, text=True, timeout=60, check=True)
    finally:
        proc.kill()
        proc.wait()
    assert out.stdout.startswith("digraph caterpillar {")
    assert (tmp_path / "graph.png").read_bytes().startswith(b"\x89PNG")
    assert '"/replay" -> "/caterpillar/segment_3/phase";' in out.stdout
    rows = {r["topic"]: r for r in json.loads(topics.stdout)}
    assert rows["/caterpillar/body/state"]["type"] == "caterpillar_msgs/msg/BodyState"
    assert rows["/caterpillar/body/state"]["publishers"] == 1
