"""Benchmark: faults in the node graph, and what they cost.

1. Re-entrainment. A converged real-time run (Model ii, N = 12, printed and rescaled
   feedback) on this host; one segment is SIGKILLed (and respawned by the launcher),
   or its phase is knocked to a random value (a "bump", the `bump_phase` parameter).
   The run starts on the converged phase pattern (the reference integrator after 300 s).
   Recovery time (run time): from the event until every pair lag (averaged over two periods,
   4 s) is back within 0.2 rad of its value over the 10 s before the event, and stays
   there for 10 s. Middle (5) and end (10) segments, several events each.
2. Loss. Real-time speed and rear-to-front lag, and lockstep ticks/s, against packet
   loss on every host (3 simulated hosts; needs root and iptables).
3. Discovery across 3 hosts: launch to the first tick for N = 12 and N = 48, simple
   discovery against the Fast DDS Discovery Server, side by side.

Prints tables, then one JSON object as the last line (reentrainment_n, _never, _p50_s,
_p95_s, _max_s, the same for bump_recovery and bump_recovery_lockstep, loss_table,
discovery, ...). A recovery that never came within the record is inf; such events sort
last, so a percentile is inf only when its rank reaches them.

    scripts/env.sh python bench/faults.py [--quick] [--skip-hosts]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from caterpillar_bringup.net import sysdeps
from caterpillar_bringup.run import hosts as runhosts, launch
from caterpillar_bringup.science import analysis, config

EXE = os.path.join(os.path.dirname(sys.executable), "caterpillar")
PERIOD = 2.0  # s, 2 pi / omega
WINDOW = 2 * PERIOD  # lags are averaged over two periods (the lags swing within a cycle)
TOL, HOLD = 0.2, 10.0


def smoothed_lags(t: np.ndarray, theta: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Pair lags (wrapped) averaged over the period before each time in `at` (circular mean)."""
    lags = analysis.pair_lags(theta)  # (T, K-1)
    z = np.exp(1j * lags)
    c = np.vstack([np.zeros((1, z.shape[1])), np.cumsum(z, axis=0)])
    lo = np.searchsorted(t, at - WINDOW)
    hi = np.searchsorted(t, at)
    n = np.maximum(hi - lo, 1)[:, None]
    return np.angle((c[hi] - c[lo]) / n)


def recovery_time(t, theta, t_event: float) -> float:
    """Seconds from the event until the smoothed lags are within TOL of their value over the
    10 s before the event and stay there for HOLD s (inf if never in the record)."""
    before = (t > t_event - 10.0) & (t < t_event - 0.05)
    ref = np.angle(np.mean(np.exp(1j * analysis.pair_lags(theta[before])), axis=0))
    grid = np.arange(t_event + 0.1, t[-1], 0.1)
    if len(grid) == 0:
        return math.inf
    lag = smoothed_lags(t, theta, grid)
    ok = np.all(np.abs(np.angle(np.exp(1j * (lag - ref)))) < TOL, axis=1)
    hold = int(round(HOLD / 0.1))
    for i in range(len(ok) - hold):
        if ok[i:i + hold].all():
            return float(grid[i] - t_event)
    return math.inf


def noise(t, theta, t_event: float) -> float:
    """How far the smoothed lags strayed from their mean in the 10 s before the event (max
    over pairs of the 95th percentile): the floor under which the 0.2 rad criterion cannot see."""
    before = (t > t_event - 10.0) & (t < t_event - 0.05)
    if before.sum() < 10:
        return math.nan
    ref = np.angle(np.mean(np.exp(1j * analysis.pair_lags(theta[before])), axis=0))
    grid = np.arange(t_event - 6.0, t_event, 0.1)
    dev = np.abs(np.angle(np.exp(1j * (smoothed_lags(t, theta, grid) - ref))))
    return float(np.percentile(dev, 95, axis=0).max())


def kill_segment(k: int, log_dir: Path) -> None:
    pattern = f"--index {k} --ros-args -r __ns:=/caterpillar --params-file {log_dir}/params.yaml"
    subprocess.run(["pkill", "-KILL", "-f", "--", pattern], check=True)


def converged_phases(reading: str) -> list[float]:
    """The phases after 300 s of the reference integrator: the run starts on its attractor."""
    from caterpillar_bringup.science import reference

    cfg = config.load("model_ii", {"masses": 12, "duration": 300.0, "feedback": reading})
    return [float(v) for v in reference.simulate(cfg).final_theta[0]]


def reentrainment(reading: str, events: list[tuple[str, int]], warmup: float, domain: int,
                  realtime: bool = True) -> list[dict]:
    """One long real-time run started on the converged phase pattern; the events one after
    the other, each once the last recovered (or after 40 s). Times are run time (ticks)."""
    from caterpillar_bringup.api import Run

    log_dir = Path(tempfile.mkdtemp(prefix=f"faults-{reading}-"))
    theta0 = converged_phases(reading)
    budget = warmup + len(events) * 45.0
    run = Run("model_ii", masses=12, duration=budget, realtime=realtime, respawn=True, domain=domain,
              set={"feedback": reading}, segment_params={k: {"initial_phase": v} for k, v in enumerate(theta0)},
              log_dir=log_dir)
    t: list[float] = []
    theta: list[np.ndarray] = []
    lock = threading.Lock()

    def follow():
        for s in run.follow(every=0.05):
            with lock:
                t.append(s.time)
                theta.append(s.phases)

    def series():
        with lock:
            return np.array(t), np.array(theta)

    rng = random.Random(1)
    out = []
    with run:
        reader = threading.Thread(target=follow, daemon=True)
        reader.start()
        while not t or t[-1] < warmup:  # run time
            time.sleep(0.1)
        for kind, k in events:
            t_event = series()[0][-1]
            if kind == "kill":
                kill_segment(k, log_dir)
            else:
                run.set_parameters(k, bump_phase=rng.uniform(0, 2 * math.pi))
            wall = time.monotonic()
            while time.monotonic() - wall < 40.0:  # recovered and held, or give up at 40 s
                time.sleep(1.0)
                if math.isfinite(recovery_time(*series(), t_event)):
                    break
            r = recovery_time(*series(), t_event)
            tt, th = series()
            out.append({"reading": reading, "clock": "realtime" if realtime else "lockstep", "event": kind,
                        "segment": k, "recovery_s": r, "t": t_event, "noise_rad": noise(tt, th, t_event)})
            print(f"  {reading:9s} {out[-1]['clock']:8s} {kind:5s} segment {k:2d}: recovered in {r:.1f} s "
                  f"(lag noise before it: {out[-1]['noise_rad']:.2f} rad)", flush=True)
        tt, th = series()
        np.savez(log_dir / "series.npz", t=tt, theta=th, events=np.array([e["t"] for e in out]))
        run.stop()
    return out


def hosts_run(model: str, n: int, duration: float, loss: float, domain: int, realtime: bool,
              discovery_server: str = "", nodes_per_process: int = 1) -> dict:
    cfg = config.load(model, {"masses": n, "duration": duration, "feedback": "rescaled"})
    spec = launch.describe(cfg, domain=100 + domain % 130, subnet=True, realtime=realtime,
                           discovery_server=discovery_server, nodes_per_process=nodes_per_process, input_timeout=60.0)
    if realtime and n == 12:  # start on the converged pattern, as the re-entrainment runs do
        for k, theta in enumerate(converged_phases("rescaled")):
            spec.parameters[f"/caterpillar/segment_{k}"]["ros__parameters"]["initial_phase"] = theta
    return runhosts.run_on_simulated_hosts(spec, 3, loss=loss, log_dir=tempfile.mkdtemp(prefix="faults-hosts-"))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer events and losses (a few minutes)")
    ap.add_argument("--skip-hosts", action="store_true", help="only the single-host re-entrainment part")
    ap.add_argument("--skip-reentrainment", action="store_true", help="only the loss and discovery parts")
    args = ap.parse_args()
    domain = 150 + os.getpid() % 50
    result: dict = {}

    if not args.skip_reentrainment:
        reentrainment_part(args, domain, result)
    hosts_part(args, domain, result)
    print(json.dumps(result))
    return 0


def reentrainment_part(args, domain: int, result: dict) -> None:
    print("re-entrainment (real time, Model ii, N = 12, one host):", flush=True)
    events = [("kill", 5), ("kill", 10), ("bump", 5), ("bump", 10)]
    if not args.quick:
        events = events + events
    rows = []
    for i, reading in enumerate(("printed", "rescaled")):
        rows += reentrainment(reading, events, warmup=20.0, domain=domain + i)
        # the same bumps in lockstep: the model's own re-entrainment, whatever the machine's load
        rows += reentrainment(reading, [e for e in events if e[0] == "bump"], warmup=20.0, domain=domain + 5 + i,
                              realtime=False)
    kills = [r["recovery_s"] for r in rows if r["event"] == "kill"]
    bumps = [r["recovery_s"] for r in rows if r["event"] == "bump" and r["clock"] == "realtime"]
    lock_bumps = [r["recovery_s"] for r in rows if r["event"] == "bump" and r["clock"] == "lockstep"]
    # inf: never re-entrained within the record; such events sort last (analysis.order_percentile)
    stats = {name: analysis.recovery_stats(v) for name, v in
             (("reentrainment", kills), ("bump_recovery", bumps), ("bump_recovery_lockstep", lock_bumps))}
    result.update({f"{name}_{k}": v for name, st in stats.items() for k, v in st.items()})
    result.update(realtime_lag_noise_rad=float(np.nanmedian([r["noise_rad"] for r in rows if r["clock"] == "realtime"])),
                  events=rows)

    def line(name):
        st = stats[name]
        never = f", {st['never']} of {st['n']} never" if st["never"] else ""
        return f"p50 {st['p50_s']:.1f} s, p95 {st['p95_s']:.1f} s, max {st['max_s']:.1f} s{never}"

    print(f"real time: kill {line('reentrainment')}; bump {line('bump_recovery')}; "
          f"lockstep bump {line('bump_recovery_lockstep')}", flush=True)



def hosts_part(args, domain: int, result: dict) -> None:
    skip = "--skip-hosts" if args.skip_hosts else (
        "not root" if os.geteuid() != 0 else ", ".join(sysdeps.missing(["ip", "iptables"])))
    if skip:
        print(f"loss and discovery across hosts: skipped ({skip})")
    else:
        losses = (0.0, 0.05, 0.2) if args.quick else (0.0, 0.01, 0.05, 0.2, 0.5)
        print("\nloss on every host (3 simulated hosts, N = 12, Model ii rescaled):")
        print("| loss | real-time speed (cm/s) | real-time lag (rad) | lockstep ticks/s |")
        print("| --- | --- | --- | --- |")
        table = []
        for j, p in enumerate(losses):
            row = {"loss": p}
            try:
                rt = hosts_run("model_ii", 12, 15.0 if args.quick else 30.0, p, domain + 10 + j, True)
                row.update(realtime_speed_cm_s=rt["speed_cm_s"], realtime_lag_rad=rt["phase_lag_rad"],
                           realtime_stale_input_ticks=rt["realtime"]["stale_input_ticks"])
            except Exception as exc:  # a loss the run does not survive is a result too
                row.update(realtime_speed_cm_s=math.nan, realtime_lag_rad=math.nan, realtime_error=str(exc)[:200])
            try:
                ls = hosts_run("model_ii", 12, 3.0, p, domain + 20 + j, False)
                row["lockstep_ticks_per_s"] = ls["timing"]["ticks_per_s"]
            except Exception as exc:
                row.update(lockstep_ticks_per_s=0.0, lockstep_error=str(exc)[:200])
            table.append(row)
            print(f"| {p:.0%} | {row['realtime_speed_cm_s']:.3f} | {row['realtime_lag_rad']:.2f} | "
                  f"{row['lockstep_ticks_per_s']:.1f} |", flush=True)
        result["loss_table"] = table

        print("\ndiscovery across 3 hosts (launch to first tick, lockstep):")
        disc = {}
        for n, npp in ((12, 1), (48, 4)):
            for mode, server in (("simple", ""), ("discovery_server", "auto")):
                s = hosts_run("model_ii", n, 1.0, 0.0, domain + 30 + n % 7 + len(disc), False, server, npp)
                disc[f"N{n}_{mode}"] = s["timing"]["startup_s"]
                print(f"  N = {n:2d} ({-(-(n - 1) // npp)} segment processes), {mode:16s}: "
                      f"{s['timing']['startup_s']:.1f} s", flush=True)
        result["discovery_startup_s"] = disc


if __name__ == "__main__":
    sys.exit(main())
