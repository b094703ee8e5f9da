"""`caterpillar replay` and `caterpillar analyze`: a recording, back on the graph or summarised.

Replay republishes the recorded bytes on their topics with the original timing
(log times) scaled by --rate, with each topic's recorded QoS (reliability,
durability), and publishes /clock with the recorded time unless the bag holds
/clock itself, so sim-time subscribers follow.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from mcap.reader import make_reader

from . import analysis, figures
from .bag import reader
from .bag.errors import BagError

STATE_TOPIC = "/caterpillar/body/state"


def _messages(path: Path, topics: list[str] | None):
    reader.info(path)  # a clear error for a missing, empty, truncated or foreign file
    with open(path, "rb") as fh:
        mr = make_reader(fh, validate_crcs=True)  # a damaged chunk is an error, not wrong values
        summary = mr.get_summary()
        known = {c.topic for c in summary.channels.values()}
        for t in topics or []:
            if t not in known:
                raise BagError(f"{path}: no topic {t} in this recording (it has {', '.join(sorted(known))})")
        try:
            yield from mr.iter_messages(topics=topics, log_time_order=True)
        except Exception as exc:  # a corrupted chunk: zstd, CRC or record errors from the reader
            raise BagError(f"{path}: corrupted data ({type(exc).__name__}: {exc}); "
                           "`caterpillar recover` keeps what is intact") from None


def body_states(path: str | Path) -> list[Any]:
    from rclpy.serialization import deserialize_message

    from caterpillar_msgs.msg import BodyState

    path = Path(path)
    bi = reader.info(path)
    if STATE_TOPIC not in bi.topics:
        raise BagError(f"{path}: no {STATE_TOPIC} in this recording: nothing to analyse "
                       f"(topics: {', '.join(sorted(bi.topics)) or 'none'})")
    out = []
    for _, _, m in _messages(path, [STATE_TOPIC]):
        try:
            out.append(deserialize_message(m.data, BodyState))
        except Exception as exc:
            raise BagError(f"{path}: a {STATE_TOPIC} message at log time {m.log_time} does not decode: {exc}") from None
    return out


def analyze(path: str | Path, record_dt: float = 0.1) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The `simulate` summary from the recording alone (samples every record_dt, as the launcher takes)."""
    states = body_states(path)
    by_tick = {}
    for s in states:
        by_tick[s.tick] = s
    ticks = sorted(by_tick)
    if len(ticks) < 2:
        raise BagError(f"{path}: fewer than two body states")
    stamps = np.array([by_tick[n].header.stamp.sec + 1e-9 * by_tick[n].header.stamp.nanosec for n in ticks])
    dt = float(np.median(np.diff(stamps) / np.diff(ticks)))
    every = max(1, round(record_dt / dt)) if dt > 0 else 1
    kept = [n for n in ticks if n % every == 0]
    t = np.array(kept) * dt
    x = np.array([by_tick[n].position for n in kept])
    theta = np.array([by_tick[n].phase for n in kept])
    last = by_tick[ticks[-1]]
    summary = analysis.summarize(t, x, theta, np.array(last.position), np.array(last.phase))
    fine = ticks[-min(len(ticks), round(20.0 / dt) if dt > 0 else len(ticks)):]  # the last 20 s, every tick
    series = {"t": t, "x": x, "theta": theta, "fine_t": np.array(fine) * dt,
              **{f"fine_{name}": np.array([getattr(by_tick[n], name) for n in fine])
                 for name in ("position", "phase", "alpha", "friction_coefficient", "resting_length")}}
    return summary, series


def plot(series: dict[str, np.ndarray], path: str | Path, title: str) -> None:
    """Distance, front-rear phase difference and phases (fig. 4 / 5 left), and fig. 5's
    snapshots of the last cycle, all from the recording."""
    plt = figures.pyplot()
    t, x, theta = series["t"], series["x"], series["theta"]
    fig = plt.figure(figsize=(13, 9))
    grid = fig.add_gridspec(3, 2, width_ratios=[1.3, 1], height_ratios=[1, 1, 1.4])
    ax = [fig.add_subplot(grid[i, 0]) for i in range(3)]
    com = x.mean(axis=1)
    ax[0].plot(t, com - com[0])
    ax[0].set_ylabel("distance travelled (cm)")
    ax[1].plot(t, analysis.phase_lag_series(theta), lw=0.8)
    ax[1].set_ylabel("rear-to-front phase difference (rad)")
    figures.phase_raster(fig, ax[2], t, theta, orientation="horizontal", pad=0.15)
    ax[2].set_xlabel("time (s)")
    snap = fig.add_subplot(grid[:, 1])
    ft, fx, rl = series["fine_t"], series["fine_position"], series["fine_resting_length"]
    if np.all(np.isfinite(fx)) and len(ft) > 2:
        grip = figures.gripping(series["fine_alpha"], series["fine_friction_coefficient"],
                                0.5 * (np.nanmin(rl) + np.nanmax(rl)))
        figures.cycle_snapshots(snap, ft, fx, grip, figures.last_cycle(ft, series["fine_phase"][:, 0]))
        snap.set_title("the last cycle of oscillator 0 (red: gripping legs, > head)")
    else:  # the robot without ground truth: no positions to draw
        snap.text(0.5, 0.5, "no positions in this recording", ha="center", va="center", transform=snap.transAxes)
        snap.set_axis_off()
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def replay(path: str | Path, domain: int | None, rate: float = 1.0, topics: list[str] | None = None,
           start: float | None = None, end: float | None = None, loop: bool = False,
           on_publish=None) -> dict[str, int]:
    """Publish the recording; returns counts per topic. on_publish(topic, scheduled, actual) for timing."""
    import rclpy
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    from .inspect_graph import Tool, message_class

    if not rate > 0:
        raise BagError(f"invalid --rate {rate}: must be > 0")
    path = Path(path)
    bi = reader.info(path)
    chosen = topics or sorted(bi.topics)
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    channels = {c.topic: c for c in summary.channels.values()}
    tool = Tool(domain, "replay")
    pubs = {}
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
            pubs[t] = tool.node.create_publisher(message_class(summary.schemas[ch.schema_id].name), t, qos)
        clock_pub = None if "/clock" in chosen else tool.node.create_publisher(Clock, "/clock", 10)
        tool.spin(0.5)  # let subscribers match
        t0_bag = bi.start_ns + int((start or 0.0) * 1e9)
        t_end = bi.start_ns + int(end * 1e9) if end is not None else None
        while True:
            wall0 = time.monotonic()
            for _, ch, msg in _messages(path, chosen):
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
                pubs[ch.topic].publish(msg.data)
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
