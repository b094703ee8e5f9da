"""A recording summarised: its body states, the `simulate` summary and the figure of
`caterpillar analyze`, from the MCAP file alone."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from segment_controller import wire

from ..bag import reader
from ..bag.errors import BagError
from . import analysis, figures

STATE_TOPIC = "/caterpillar/body/state"


def body_states(path: str | Path) -> list[Any]:
    """Every /caterpillar/body/state message of a recording, deserialized; BagError if the topic
    is missing or a message does not decode. A recording made before BodyState had `height` and
    `pitch` reads with both empty, as a body on the line publishes them."""
    from rclpy.serialization import deserialize_message

    from caterpillar_msgs.msg import BodyState

    path = Path(path)
    bi = reader.info(path)
    if STATE_TOPIC not in bi.topics:
        raise BagError(f"{path}: no {STATE_TOPIC} in this recording: nothing to analyse "
                       f"(topics: {', '.join(sorted(bi.topics)) or 'none'})")
    out = []
    for schema, _, m in reader.messages(path, [STATE_TOPIC]):
        data = m.data
        if schema is not None and not wire.schema_has_body_tail(schema.data):
            data = wire.upgrade_body_state(data)  # recorded before BodyState had height and pitch
        try:
            out.append(deserialize_message(data, BodyState))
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
