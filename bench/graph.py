"""Benchmark: the node graph's tick rate against the DDS round-trip floor, in one run.

Measures, side by side on this machine:
  * the round-trip rate of a two-process ping-pong (SegmentPhase, reliable,
    EventsExecutor): the floor, since one lockstep tick is at least one round trip;
  * lockstep control ticks per second of `caterpillar launch` for N = 4, 12, 24,
    48 masses (N - 1 segment processes + the plant), and for N = 12 with both
    executors (rclpy.experimental.EventsExecutor and SingleThreadedExecutor);
  * real-time tick jitter (p50, p99, max) and missed ticks at 100 Hz and 500 Hz, N = 12;
  * the time from launch to the first tick.
Prints a table, then one JSON object as the last line.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

from caterpillar_bringup import config, launch

PINGPONG = r"""
import sys, time, rclpy
from rclpy.experimental import EventsExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from caterpillar_msgs.msg import SegmentPhase
role, seconds = sys.argv[1], float(sys.argv[2])
rclpy.init()
node = rclpy.create_node(role)
qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
out = node.create_publisher(SegmentPhase, role + "_out", qos)
peer = "pong" if role == "ping" else "ping"
count = [0]
def on_msg(msg):
    count[0] += 1
    out.publish(SegmentPhase(tick=msg.tick + 1))
node.create_subscription(SegmentPhase, peer + "_out", on_msg, qos)
ex = EventsExecutor(); ex.add_node(node)
while out.get_subscription_count() < 1 or node.count_publishers(peer + "_out") < 1:
    ex.spin_once(timeout_sec=0.05)
time.sleep(0.5)
if role == "ping":
    t0 = time.perf_counter(); out.publish(SegmentPhase(tick=0))
    while time.perf_counter() - t0 < seconds:
        ex.spin_once(timeout_sec=0.1)
    print(count[0] / (time.perf_counter() - t0), flush=True)
else:
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds + 3:
        ex.spin_once(timeout_sec=0.1)
"""


def pingpong(domain: int, seconds: float = 4.0) -> float:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    pong = subprocess.Popen([sys.executable, "-c", PINGPONG, "pong", str(seconds)], env=env)
    ping = subprocess.run([sys.executable, "-c", PINGPONG, "ping", str(seconds)], env=env,
                          capture_output=True, text=True, timeout=60)
    pong.kill()
    pong.wait()
    return float(ping.stdout.strip().splitlines()[-1])


def graph(segments: int, duration: float, domain: int, **kw) -> dict:
    cfg = config.load("model_ii", {"segments": segments, "duration": duration})
    return launch.run(cfg, domain=domain, **kw)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="4,12,24,48", help="N values (masses) for the lockstep rate")
    ap.add_argument("--duration", type=float, default=5.0, help="simulated seconds per lockstep run")
    ap.add_argument("--realtime-duration", type=float, default=10.0)
    ap.add_argument("--domain", type=int, default=200)
    ap.add_argument("--realtime-only", action="store_true", help="only the real-time jitter part")
    args = ap.parse_args()
    d = args.domain
    res: dict = {"benchmark": "node_graph"}

    if args.realtime_only:
        args.sizes, skip = "", True
    else:
        skip = False
    res["pingpong_rt_per_s"] = pingpong(d)
    print(f"ping-pong (2 processes)          {res['pingpong_rt_per_s']:8.0f} round trips/s")
    res["lockstep"] = {}
    for n in [int(v) for v in args.sizes.split(",") if v]:
        s = graph(n, args.duration, d + 1)
        t = s["timing"]
        per = -(-(n - 1) // launch.LOCALHOST_MAX_SEGMENT_PROCESSES)  # the launcher groups beyond the limit
        procs = -(-(n - 1) // per)
        res["lockstep"][n] = {"ticks_per_s": t["ticks_per_s"], "startup_s": t["startup_s"],
                              "segment_nodes": n - 1, "segment_processes": procs}
        print(f"lockstep N={n:3d} ({n - 1:2d} segments, {procs:2d} procs)  {t['ticks_per_s']:6.0f} ticks/s  "
              f"({t['ticks_per_s'] / res['pingpong_rt_per_s']:.0%} of ping-pong), start-up {t['startup_s']:.1f} s")
    res["executors_n12"] = {}
    for ex in () if skip else ("events", "single"):
        t = graph(12, args.duration, d + 2, executor=ex)["timing"]
        res["executors_n12"][ex] = t["ticks_per_s"]
        print(f"lockstep N=12, {ex:6s} executor    {t['ticks_per_s']:8.0f} ticks/s")
    res["realtime_n12"] = {}
    for hz in (100, 500):
        cfg = config.load("model_ii", {"segments": 12, "duration": args.realtime_duration, "control_dt": 1.0 / hz})
        s = launch.run(cfg, domain=d + 3, realtime=True)
        rt = s["realtime"] or {}
        res["realtime_n12"][hz] = rt
        print(f"realtime N=12 at {hz:3d} Hz          jitter p50 {rt.get('jitter_p50_ms', float('nan')):.2f} ms, "
              f"p99 {rt.get('jitter_p99_ms', float('nan')):.2f} ms, max {rt.get('jitter_max_ms', float('nan')):.2f} ms, "
              f"{rt.get('ticks', float('nan')):.0f} of {round(args.realtime_duration * hz)} ticks ran, "
              f"{rt.get('missed', float('nan')):.0f} missed")
    n12 = res["lockstep"].get(12, {}).get("ticks_per_s")
    if n12:
        res["n12_over_pingpong"] = n12 / res["pingpong_rt_per_s"]
        res["n12_real_time_factor_at_100hz"] = n12 / 100.0
    print(json.dumps(res))


if __name__ == "__main__":
    main()
