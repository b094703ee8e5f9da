"""Benchmark: the serial link to the emulated board over a pseudo-terminal.

* command-to-response latency: HELLO -> HELLO_ACK round trips (the board answers
  within its 1 ms loop), p50 / p99;
* command-to-sensor latency: from a COMMAND to the first SENSOR frame after it;
* frames per second the bridge receives (SENSOR + BODY + STATUS) over 3 s;
* reconnect: a board that dies is noticed after (detection), and one that comes
  back on the same path (--link) is driven again after (recovery), 10 times each.
Prints a table, then one JSON object as the last line.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np

from plant_sim import protocol as p
from plant_sim.serial_backend import SerialBackend

EXE = os.path.join(os.path.dirname(sys.executable), "caterpillar")


def main() -> None:
    emu = subprocess.Popen([EXE, "emulate-robot"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    port = emu.stdout.readline().strip()
    try:
        hw = SerialBackend(port, 4)
        hello = []
        for _ in range(200):
            t0 = time.perf_counter()
            hw.send(p.HELLO, p.pack_hello())
            got = False
            while not got:
                got = any(f.type == p.HELLO_ACK for f in hw.poll())
            hello.append(time.perf_counter() - t0)
        to_sensor = []
        for _ in range(200):
            t0 = time.perf_counter()
            hw.write([0.4] * 4)
            hw.wait_for_sensor()
            to_sensor.append(time.perf_counter() - t0)
        n0, t0 = hw.stats.frames, time.perf_counter()
        while time.perf_counter() - t0 < 3.0:
            hw.poll()
            time.sleep(0.002)
        fps = (hw.stats.frames - n0) / (time.perf_counter() - t0)
        hw.close()
    finally:
        emu.send_signal(signal.SIGINT)
        emu.wait(timeout=10)
    detect, recover = reconnects(10)
    h, s = np.array(hello) * 1e3, np.array(to_sensor) * 1e3
    res = {"benchmark": "serial_link", "hello_rtt_ms": {"p50": float(np.median(h)), "p99": float(np.percentile(h, 99))},
           "command_to_sensor_ms": {"p50": float(np.median(s)), "p99": float(np.percentile(s, 99))},
           "frames_per_s": fps,
           "reconnect_ms": {"detect_p50": float(np.median(detect)), "recover_p50": float(np.median(recover)),
                            "recover_max": float(np.max(recover))}}
    print(f"HELLO -> HELLO_ACK round trip   p50 {res['hello_rtt_ms']['p50']:.2f} ms, p99 {res['hello_rtt_ms']['p99']:.2f} ms")
    print(f"COMMAND -> next SENSOR          p50 {res['command_to_sensor_ms']['p50']:.2f} ms, "
          f"p99 {res['command_to_sensor_ms']['p99']:.2f} ms (sensor rate 200 Hz)")
    print(f"frames received                 {fps:.0f} /s (SENSOR + BODY at 200 Hz each, STATUS at 1 Hz)")
    r = res["reconnect_ms"]
    print(f"board killed -> link lost       p50 {r['detect_p50']:.1f} ms")
    print(f"board back -> link up again     p50 {r['recover_p50']:.0f} ms, max {r['recover_max']:.0f} ms "
          f"(retry every 250 ms, then handshake and first SENSOR)")
    print(json.dumps(res))


def reconnects(times: int) -> tuple[np.ndarray, np.ndarray]:
    """Kill and restart an (in-process) emulator on a stable path under a reconnecting bridge."""
    import contextlib
    import tempfile

    from plant_sim.emulator import RobotEmulator, RobotSpec
    from plant_sim.serial_backend import LinkLost

    link = os.path.join(tempfile.mkdtemp(prefix="caterpillar-bench-"), "robot")
    emu = RobotEmulator(RobotSpec(), link=link).start()
    hw = SerialBackend(link, 4, reconnect_timeout=30.0, sensor_timeout=0.2)
    detect, recover = [], []
    try:
        for i in range(times):
            hw.wait_for_sensor()
            emu.stop()
            t0 = time.perf_counter()
            with contextlib.suppress(LinkLost):
                while True:
                    hw.write([0.4] * 4)
                    hw.update(0.005)
                    time.sleep(0.001)
            detect.append(time.perf_counter() - t0)
            time.sleep(0.1 * (i % 4))  # the board's return falls at different points of the retry period
            emu = RobotEmulator(RobotSpec(seed=i), link=link).start()
            t0 = time.perf_counter()
            while not hw.connected:
                with contextlib.suppress(LinkLost):
                    hw.write([0.4] * 4)
                    hw.update(0.005)
                time.sleep(0.001)
            recover.append(time.perf_counter() - t0)
    finally:
        hw.close()
        emu.stop()
    return np.array(detect) * 1e3, np.array(recover) * 1e3


if __name__ == "__main__":
    main()
