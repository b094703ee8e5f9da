"""Benchmark: real time at 100 Hz across simulated hosts, beside the same run on one host.

Both layouts run the same graph the same way: Model ii (rescaled feedback), N = 12, a process
per segment, `--respawn` and a recorder on (a run as it is meant to run on hosts), for
`--seconds` of wall clock; the hosts run are network namespaces on this machine (root), the
default layout of `launch --hosts H` (the plant on host 0, the segments split over the others,
the recorder beside the monitor). Runs alternate (one host, H hosts, H hosts, one host, ...)
so the machine's drift falls on both. `--secure` runs both layouts over TLS.

For each layout: the plant's ticks, missed and late ticks (and missed as a share of the
ticks), its control-loop jitter (p50, p99, max), the ticks it ran on a stale input, and the
messages that a node said it published and its recording lacks (read back with the mcap
package).

    scripts/env.sh python bench/realtime.py [--hosts 3] [--repeats 3] [--seconds 15] [--secure]

Prints a line per run, a table of medians, then one JSON object as the last line.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from caterpillar_bringup.run import published

EXE = os.path.join(os.path.dirname(sys.executable), "caterpillar")
FIELDS = ("ticks", "missed", "late", "jitter_p50_ms", "jitter_p99_ms", "jitter_max_ms", "stale_input_ticks")


def launch(hosts: int, args, certs: Path | None, work: Path, k: int) -> dict:
    """One `caterpillar launch --json` run; its realtime statistics and its recording's check."""
    bag = work / f"run{k}.mcap"
    cmd = [EXE, "launch", "--config", "model_ii", "--masses", str(args.masses), "--realtime",
           "--set", "feedback=rescaled", "--duration", str(args.seconds), "--respawn",
           "--record", str(bag), "--log-dir", str(work / f"logs{k}"), "--json"]
    if hosts > 1:
        cmd += ["--hosts", str(hosts)]
    if certs is not None:
        cmd += ["--secure", str(certs)] + ([] if hosts > 1 else ["--tls-name", "local"])
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    if out.returncode != 0:
        raise SystemExit(f"bench/realtime.py: the run on {hosts} host(s) failed: "
                         f"{out.stderr.strip().splitlines()[-1:]}")
    summary = json.loads(out.stdout.strip().splitlines()[-1])
    row = {f: float(summary["realtime"][f]) for f in FIELDS}
    row["missed_pct"] = 100.0 * row["missed"] / max(row["ticks"], 1.0)
    row["ticks_per_s"] = summary["timing"]["ticks_per_s"]
    recorded = published.recorded_counts(bag)
    short = published.missing(published.published_counts(work / f"logs{k}"), recorded)
    for topic, (n, got) in short.items():
        print(f"  {topic}: {n} published, {got} recorded", file=sys.stderr)
    row["recorded"] = sum(recorded.values())
    row["missing"] = sum(n - got for n, got in short.values())
    bag.unlink(missing_ok=True)
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hosts", type=int, default=3, help="simulated hosts of the second layout (default 3)")
    ap.add_argument("--repeats", type=int, default=3, help="runs of each layout (default 3)")
    ap.add_argument("--seconds", type=float, default=15.0, help="seconds of each run (default 15)")
    ap.add_argument("--masses", type=int, default=12, help="N masses (default 12)")
    ap.add_argument("--secure", action="store_true", help="both layouts over TLS (certificates made here)")
    ap.add_argument("--json", metavar="PATH", help="also write the results here")
    args = ap.parse_args(argv)
    if args.hosts < 2:
        ap.error(f"--hosts must be at least 2 (got {args.hosts})")

    work = Path(tempfile.mkdtemp(prefix="caterpillar-bench-realtime-"))
    certs = None
    if args.secure:
        from caterpillar_bringup.net import tls

        certs = work / "certs"
        tls.make_certs(certs, [f"host{i}" for i in range(args.hosts)] + ["local"])
    name = {1: "one_host", args.hosts: f"{args.hosts}_hosts"}
    rows: dict[int, list[dict]] = {h: [] for h in name}
    load = [os.getloadavg()[0]]
    k = 0
    for r in range(args.repeats):
        for hosts in ((1, args.hosts) if r % 2 == 0 else (args.hosts, 1)):
            t0 = time.monotonic()
            row = launch(hosts, args, certs, work, k)
            k += 1
            rows[hosts].append(row)
            load.append(os.getloadavg()[0])
            print(f"  run {r + 1}: {hosts} host(s): {row['missed']:.0f} missed of {row['ticks']:.0f} ticks, "
                  f"jitter p99 {row['jitter_p99_ms']:.2f} ms, {row['recorded']:.0f} messages recorded, "
                  f"{row['missing']:.0f} missing "
                  f"({time.monotonic() - t0:.0f} s)", file=sys.stderr, flush=True)

    layouts = {name[h]: {f: statistics.median(x[f] for x in rows[h]) for f in rows[h][0]} for h in rows}
    result = {"masses": args.masses, "hosts": args.hosts, "repeats": args.repeats, "seconds": args.seconds,
              "secure": args.secure, "load_average": [min(load), max(load)], "layouts": layouts,
              "missed_pct_worst": {name[h]: max(x["missed_pct"] for x in rows[h]) for h in rows}}
    print(f"\nreal time at 100 Hz, Model ii N = {args.masses}, {'secure' if args.secure else 'plain'}, a process "
          f"per segment, --respawn, recorder on; medians of {args.repeats} runs each, interleaved; load average "
          f"{min(load):.1f}-{max(load):.1f}")
    print(f"{'':22s}" + "".join(f"{n:>12s}" for n in layouts))
    for f in layouts[name[1]]:
        print(f"{f:22s}" + "".join(f"{row[f]:12.2f}" for row in layouts.values()))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1))
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
