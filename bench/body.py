"""Benchmark: the body with weight (MuJoCo) beside the chain, per control tick and in a real-time graph.

1. Cost per control tick (10 physics steps of 1 ms) of the plant's backend, at N = 5, 12 and 48:
   `MujocoBody` (the body in the sagittal plane, and held to the line) beside `SimulatedChain`,
   measured alternately in one run (`--repeats` rounds of `--ticks` ticks each) so the machine's
   drift falls on all; the body is driven with the resting lengths of a travelling wave.
2. The node graph in real time at 100 Hz on each body (Model ii, N = 12, a process per segment,
   `--seconds` of wall clock), alternating chain, mujoco, mujoco, chain, ...: the plant's missed
   ticks, its control-loop jitter (p50, p99) and the ticks per second.

    scripts/env.sh python bench/body.py [--ticks 500] [--repeats 3] [--seconds 15] [--graph-repeats 2]

Prints a table per part, then one JSON object as the last line.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from caterpillar_bringup.science import config
from plant_sim.backend import SimulatedChain
from plant_sim.mujoco_body import MujocoBody

EXE = os.path.join(os.path.dirname(sys.executable), "caterpillar")
SIZES = (5, 12, 48)
BODIES = ("chain", "mujoco held to the line", "mujoco")


def backend(kind: str, n: int):
    """A started backend of `kind` with n masses (Model ii's parameters and layout pattern)."""
    cfg = config.load("model_ii", {"masses": n, "plant": "chain" if kind == "chain" else "mujoco",
                                   "held_to_line": kind == "mujoco held to the line"})
    if kind == "chain":
        b = SimulatedChain(cfg.chain_params(), cfg.shear_source)
    else:
        b = MujocoBody(cfg.body_params(), cfg.shear_source)
    b.start(np.full(n - 1, cfg.L_bar))
    return b, cfg


def per_tick_us(kind: str, n: int, ticks: int) -> float:
    """Mean wall time (us) of one control tick (write, update, read) over `ticks` ticks."""
    b, cfg = backend(kind, n)
    k = np.arange(n - 1)
    t0 = time.perf_counter()
    for j in range(ticks):
        phase = cfg.omega * j * cfg.control_dt - 0.5 * k
        b.write(cfg.L_bar * (1 - cfg.A * (1 - np.cos(phase)) / 2))
        b.update(cfg.control_dt)
        b.read()
    return 1e6 * (time.perf_counter() - t0) / ticks


def graph(plant: str, seconds: float, work: Path, k: int) -> dict:
    """One real-time `caterpillar launch --json` run of Model ii, N = 12, on `plant`."""
    cmd = [EXE, "launch", "--config", "model_ii", "--plant", plant, "--realtime", "--duration", str(seconds),
           "--log-dir", str(work / f"logs{k}"), "--json"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    if out.returncode != 0:
        raise SystemExit(f"bench/body.py: the real-time run on {plant} failed: {out.stderr.strip().splitlines()[-1:]}")
    s = json.loads(out.stdout.strip().splitlines()[-1])
    rt = s["realtime"]
    ticks = float(rt["ticks"])
    return {"ticks": ticks, "missed": float(rt["missed"]), "missed_pct": 100.0 * float(rt["missed"]) / max(ticks, 1.0),
            "jitter_p50_ms": float(rt["jitter_p50_ms"]), "jitter_p99_ms": float(rt["jitter_p99_ms"]),
            "ticks_per_s": float(s["timing"]["ticks_per_s"])}


def main() -> int:
    """Run both parts and print their tables and the JSON line."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=500, help="control ticks per measurement")
    ap.add_argument("--repeats", type=int, default=3, help="rounds of the per-tick measurement")
    ap.add_argument("--seconds", type=float, default=15.0, help="wall-clock seconds of each real-time run")
    ap.add_argument("--graph-repeats", type=int, default=2, help="real-time runs per body (0: skip part 2)")
    args = ap.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.2f}")

    cost = {(kind, n): [] for kind in BODIES for n in SIZES}
    for _ in range(args.repeats):
        for n in SIZES:
            for kind in BODIES:
                cost[(kind, n)].append(per_tick_us(kind, n, args.ticks))
    print("\nper control tick (10 physics steps), median of the rounds")
    print(f"{'N':>4} " + " ".join(f"{kind:>26}" for kind in BODIES) + f" {'mujoco / chain':>15}")
    table = {}
    for n in SIZES:
        med = {kind: statistics.median(cost[(kind, n)]) for kind in BODIES}
        table[n] = {**{kind: med[kind] for kind in BODIES}, "ratio": med["mujoco"] / med["chain"]}
        print(f"{n:>4} " + " ".join(f"{med[kind]:>23.0f} us" for kind in BODIES) + f" {table[n]['ratio']:>15.1f}")

    runs: dict[str, list[dict]] = {"chain": [], "mujoco": []}
    with tempfile.TemporaryDirectory(prefix="bench-mujoco-") as tmp:
        order = [p for r in range(args.graph_repeats) for p in (("chain", "mujoco") if r % 2 == 0 else ("mujoco", "chain"))]
        for k, plant in enumerate(order):
            row = graph(plant, args.seconds, Path(tmp), k)
            runs[plant].append(row)
            print(f"  {plant:>6}: {row['ticks']:.0f} ticks, {row['missed']:.0f} missed ({row['missed_pct']:.2f} %), "
                  f"jitter p99 {row['jitter_p99_ms']:.2f} ms")
    real = {}
    if args.graph_repeats:
        print(f"\nthe graph in real time at 100 Hz (Model ii, N = 12), median of {args.graph_repeats} runs")
        print(f"{'plant':>7} {'ticks/s':>8} {'missed %':>9} {'jitter p50 ms':>14} {'jitter p99 ms':>14}")
        for plant, rows in runs.items():
            real[plant] = {f: statistics.median(r[f] for r in rows) for f in rows[0]}
            m = real[plant]
            print(f"{plant:>7} {m['ticks_per_s']:>8.1f} {m['missed_pct']:>9.2f} {m['jitter_p50_ms']:>14.2f} "
                  f"{m['jitter_p99_ms']:>14.2f}")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    print(json.dumps({"per_tick_us": {str(n): v for n, v in table.items()}, "realtime": real,
                      "ticks": args.ticks, "repeats": args.repeats, "seconds": args.seconds,
                      "finite": all(math.isfinite(v) for row in table.values() for v in row.values())}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
