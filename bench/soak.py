"""Benchmark: a real-time run for hours, and what grows in it.

The run: Model ii (rescaled feedback), N = 12, 100 Hz real time, a process per segment, on
`--hosts` simulated hosts (network namespaces, the default layout of `launch --hosts`: the
plant on host 0, the segments split over the others, the monitor and the recorder on the last),
with `--respawn`, a recorder, and the Foxglove bridge beside the monitor with one client (in
that host, subscribed to every channel, as Foxglove is). Needs root.

Every `--interval` seconds it samples each process of the run (the hosts' launchers and every
node process under them, the bridge, the client): resident memory (RSS), open descriptors,
threads, CPU time; and /dev/shm (Fast DDS's segments and everything else). The client follows
the plant's control-loop status on /diagnostics, which gives the missed ticks per minute.

The report (one JSON object, the last line): per process, RSS at the end of the warm-up and at
the end, its growth rate after the warm-up in MB per hour: the Theil-Sen slope (the median of
the slopes between every two samples), and the least-squares slope with its standard error
beside it; descriptors and threads (first and last after the warm-up, and their
range), CPU share; missed ticks per minute and their trend (ticks per minute per hour, with
its standard error); /dev/shm before and after; the recording checked against what the nodes
say they published, and read through by two independent readers (the mcap package and
rosbags); and the goals, each true or false:

    rss       every run process grows under --max-rss-growth MB per hour (default 1)
    missed    the missed ticks per minute have no upward trend (slope under 2 standard errors)
    fds       no process holds more descriptors at the end than after the warm-up
    threads   no process runs more threads at the end than after the warm-up
    recording every message a node published is in the recording, both readers read all
    shm       no Fast DDS segment is left in /dev/shm once the run is gone

Why the median of slopes: a leak is a ramp, growth that never stops; bounded growth comes in
steps (a reader's queue reaching a new high-water mark when the loop runs behind, the
allocator taking another arena). One step of 0.2 MB in the middle of a 3.5-minute window is a
least-squares slope of 5 MB per hour (1.5 times the step over the window's length); the median
of slopes reads a single step as 0, or, in the middle tenth of the window, as about the step
over the window's length (two thirds of least squares); a ramp, as its rate.

`--control-leak R` also runs a process that leaks R MB per hour and samples it as the others
(not part of the goals): a positive control showing that a growth of that size is seen in a
run of this length under this load.

    scripts/env.sh python bench/soak.py --hours 2 [--json report.json]
    scripts/env.sh python bench/soak.py --minutes 3 --control-leak 1
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import psutil

ROOT = Path(__file__).resolve().parents[1]
PORT = 8765  # the bridge's port inside the monitor's host (a namespace of its own)


# ----------------------------------------------------------------------------- sampling
@dataclass
class Series:
    """The samples of one process."""

    name: str
    pid: int
    observer: bool = False  # the Foxglove client and the control leak: not part of the run's goals
    t: list[float] = field(default_factory=list)
    rss_mb: list[float] = field(default_factory=list)
    fds: list[int] = field(default_factory=list)
    threads: list[int] = field(default_factory=list)
    cpu_s: list[float] = field(default_factory=list)


def label(p: psutil.Process) -> str:
    """A process of the run by what it is: plant, segment_k, recorder, foxglove bridge, hostI
    launcher (its parts)."""
    cmd = p.cmdline()
    text = " ".join(cmd)
    if "plant_sim.node" in text:
        return "plant"
    if "segment_controller.node" in text:
        return "segment_" + "+".join(cmd[i + 1] for i, a in enumerate(cmd[:-1]) if a == "--index")
    if "caterpillar_bringup.bag.recorder" in text:
        return "recorder"
    if "caterpillar_bringup.live.foxglove" in text:
        return "foxglove bridge"
    if "caterpillar_bringup.cli" in text and (m := re.search(r"/host(\d+)(\s|$)", text)):
        parts = [cmd[i + 1].split("=")[0] for i, a in enumerate(cmd[:-1]) if a == "--part"]
        return f"host{m.group(1)} launcher ({', '.join(parts)})"
    return Path(cmd[0]).name if cmd else p.name()


class Sampler:
    """Samples the processes under `roots` (and the observers) and /dev/shm."""

    def __init__(self) -> None:
        self.series: dict[int, Series] = {}
        self.shm: list[tuple[float, int, int, int]] = []  # (t, fastdds files, all files, all bytes)
        self.running: list[tuple[float, int]] = []  # (t, live processes of the run)
        self.t0 = time.monotonic()
        self.wall0 = time.time()  # the same instant on the wall clock (the client's statuses)

    def sample(self, roots: list[int], observers: dict[int, str]) -> None:
        """One sample of every live process under the roots, and of the observers (pid: name)."""
        t = time.monotonic() - self.t0
        procs: list[tuple[psutil.Process, bool]] = []
        for pid in roots:
            try:
                root = psutil.Process(pid)
                procs += [(root, False)] + [(c, False) for c in root.children(recursive=True)]
            except psutil.NoSuchProcess:
                continue
        for pid in observers:
            try:
                procs.append((psutil.Process(pid), True))
            except psutil.NoSuchProcess:
                continue
        self.running.append((t, sum(1 for _, observer in procs if not observer)))
        for p, observer in procs:
            try:
                with p.oneshot():
                    name = observers.get(p.pid) or label(p)  # again each time: a child sampled between
                    s = self.series.get(p.pid)              # its fork and its exec has its parent's
                    if s is None:
                        s = self.series[p.pid] = Series(name, p.pid, observer)
                    s.name = name
                    rss, fds, threads = p.memory_info().rss / 2**20, p.num_fds(), p.num_threads()
                    cpu = p.cpu_times()
            except (psutil.NoSuchProcess, psutil.ZombieProcess):
                continue
            s.t.append(t)
            s.rss_mb.append(rss)
            s.fds.append(fds)
            s.threads.append(threads)
            s.cpu_s.append(cpu.user + cpu.system)
        self.shm.append((t, *shm_census()))

    def full_until(self) -> float:
        """The last sample time at which every process of the run was there: the window the growth
        rates look at ends there, before the run's end takes its processes one by one."""
        most = max((n for _, n in self.running), default=0)
        return max((t for t, n in self.running if n == most), default=0.0)


def shm_census() -> tuple[int, int, int]:
    """(Fast DDS segment files, all files, all bytes) in /dev/shm."""
    fastdds = files = size = 0
    with os.scandir("/dev/shm") as it:
        for e in it:
            files += 1
            fastdds += e.name.startswith(("fastrtps_", "fast_datasharing", "sem.fastrtps_"))
            try:
                size += e.stat(follow_symlinks=False).st_size
            except OSError:
                pass
    return fastdds, files, size


# ----------------------------------------------------------------------------- analysis
def slope(t_h: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Least-squares slope of y against t (per hour) and its standard error (nan with fewer than
    three points)."""
    if len(t_h) < 3 or np.ptp(t_h) == 0:
        return math.nan, math.nan
    A = np.vstack([t_h, np.ones_like(t_h)]).T
    coef, res, *_ = np.linalg.lstsq(A, y, rcond=None)
    resid = y - A @ coef
    se = math.sqrt(float(resid @ resid) / (len(y) - 2) / float(((t_h - t_h.mean()) ** 2).sum()))
    return float(coef[0]), se


def robust_slope(t_h: np.ndarray, y: np.ndarray, most: int = 1000) -> float:
    """Theil-Sen slope of y against t (per hour): the median of the slopes between every two
    points (at most `most` points, evenly taken); nan with fewer than two distinct times."""
    if len(t_h) > most:
        pick = np.linspace(0, len(t_h) - 1, most).round().astype(int)
        t_h, y = t_h[pick], y[pick]
    i, j = np.triu_indices(len(t_h), 1)
    dt = t_h[j] - t_h[i]
    ok = dt > 0
    return float(np.median((y[j] - y[i])[ok] / dt[ok])) if ok.any() else math.nan


def process_report(s: Series, warmup: float, until: float) -> dict:
    """One process's growth after the warm-up, up to `until`."""
    t = np.asarray(s.t)
    keep = (t >= warmup) & (t <= until)
    if keep.sum() < 3:  # a process that came late or went early: its whole record
        keep = np.ones_like(t, dtype=bool)
    th, rss = t[keep] / 3600.0, np.asarray(s.rss_mb)[keep]
    fds, threads = np.asarray(s.fds)[keep], np.asarray(s.threads)[keep]
    ls, se = slope(th, rss)
    wall = max(s.t[-1] - s.t[0], 1e-9)
    return {"name": s.name, "pid": s.pid, "observer": s.observer, "samples": int(keep.sum()),
            "seconds": round(float(np.ptp(t[keep])), 1),
            "rss_mb_start": round(float(rss[0]), 3), "rss_mb_end": round(float(rss[-1]), 3),
            "rss_growth_mb_per_h": robust_slope(th, rss), "rss_growth_ls_mb_per_h": ls, "rss_growth_ls_se": se,
            "fds_start": int(fds[0]), "fds_end": int(fds[-1]), "fds_range": [int(fds.min()), int(fds.max())],
            "threads_start": int(threads[0]), "threads_end": int(threads[-1]),
            "threads_range": [int(threads.min()), int(threads.max())],
            "cpu_pct": round(100.0 * (s.cpu_s[-1] - s.cpu_s[0]) / wall, 2)}


def decimated(s: Series, points: int = 400) -> dict:
    """A process's samples, at most `points` of them (t in s, RSS in MB, descriptors, threads)."""
    step = max(1, -(-len(s.t) // points))
    return {"t": [round(x, 1) for x in s.t[::step]], "rss_mb": [round(x, 3) for x in s.rss_mb[::step]],
            "fds": s.fds[::step], "threads": s.threads[::step]}


def missed_per_minute(status: list[tuple[float, int, int]], warmup: float, until: float) -> dict:
    """Missed ticks per minute from the plant's cumulative counts (t, ticks, missed) after the
    warm-up and up to `until`, and their trend (ticks per minute per hour)."""
    rows = [(t, n, m) for t, n, m in status if warmup <= t <= until]
    if len(rows) < 2:
        return {"per_minute": [], "trend_per_min_per_h": math.nan, "trend_se": math.nan}
    t = np.array([r[0] for r in rows])
    missed = np.array([r[2] for r in rows], dtype=float)
    edges = np.arange(t[0], t[-1] + 1e-9, 60.0)
    at = np.interp(edges, t, missed)
    per_min = np.diff(at)
    mid = (edges[:-1] + edges[1:]) / 2 / 3600.0
    g, se = slope(mid, per_min)
    return {"per_minute": [round(float(x), 2) for x in per_min], "trend_per_min_per_h": g, "trend_se": se,
            "ticks": int(rows[-1][1] - rows[0][1]), "missed": int(rows[-1][2] - rows[0][2])}


# ----------------------------------------------------------------------------- the recording
def read_recording(bag: Path) -> dict:
    """Every message of the recording read by the mcap package and by rosbags (counts per reader)."""
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    n_mcap = 0
    with open(bag, "rb") as f:
        for _ in make_reader(f).iter_messages():
            n_mcap += 1
    n_rosbags = 0
    with AnyReader([bag]) as r:
        for _ in r.messages():
            n_rosbags += 1
    return {"mcap_read": n_mcap, "rosbags_read": n_rosbags}


# ----------------------------------------------------------------------------- the observers
def foxglove_client(port: int, out: Path) -> int:
    """The run's one Foxglove client: subscribes to every channel as it is advertised, counts the
    messages per topic, and writes the plant's control-loop status (wall time, ticks, missed) to
    `out`, a line per status, until the bridge goes or it is told to stop (SIGINT, SIGTERM)."""
    sys.path.insert(0, str(ROOT))
    from tests.foxglove_client import Client, ros2_decoder

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    client = Client(port, timeout=120.0)
    subscribed: dict[int, str] = {}
    counts: dict[str, int] = {}
    diag_sub, decode = None, None
    with open(out, "w") as f:
        while not stop.is_set():
            try:
                client.pump(0.5)
            except Exception as exc:  # the bridge went (the run's end)
                print(f"soak client: the bridge closed: {exc}", file=sys.stderr)
                break
            for cid, ch in list(client.channels.items()):
                if cid not in subscribed.values() and ch["topic"] not in subscribed:
                    sid = client.subscribe(cid)
                    subscribed[ch["topic"]] = sid
                    if ch["topic"] == "/diagnostics":
                        diag_sub, decode = sid, ros2_decoder(ch)
            by_sid = {sid: topic for topic, sid in subscribed.items()}
            for sid, _, payload in client.messages:
                topic = by_sid.get(sid, "?")
                counts[topic] = counts.get(topic, 0) + 1
                if sid == diag_sub:
                    for status in decode(payload).status:
                        if status.name.endswith("plant: control loop"):
                            v = {kv.key: kv.value for kv in status.values}
                            if "missed" in v:
                                f.write(json.dumps([time.time(), int(v["ticks"]), int(v["missed"])]) + "\n")
                                f.flush()
            client.messages.clear()
            client.json_ops.clear()  # the test client keeps every op and time it is sent: not here
            client.times.clear()
    print("received " + json.dumps(counts), file=sys.stderr, flush=True)
    return 0


def control_leak(mb_per_h: float) -> int:
    """Leak `mb_per_h` MB per hour (written bytes, so resident) until killed."""
    held: list[bytes] = []
    step = 10.0  # kB-sized pieces: the objects' own overhead is under 2 % of the rate
    chunk = int(mb_per_h * 2**20 * step / 3600.0)
    while True:
        held.append(b"\x01" * chunk)
        time.sleep(step)


# ----------------------------------------------------------------------------- the run
def run(args) -> dict:
    """The soak run; the report."""
    from caterpillar_bringup.net.hosts import SimulatedHosts
    from caterpillar_bringup.run import hosts as runhosts, launch, published
    from caterpillar_bringup.run.launch import die_with_parent
    from caterpillar_bringup.run.runfile import Part
    from caterpillar_bringup.science import config

    seconds = args.hours * 3600.0 if args.hours is not None else args.minutes * 60.0
    warmup = args.warmup if args.warmup is not None else min(600.0, 0.25 * seconds)
    interval = args.interval or (10.0 if seconds > 1800 else 2.0)
    work = Path(args.work_dir) if args.work_dir else Path(tempfile.mkdtemp(prefix="caterpillar-soak-"))
    work.mkdir(parents=True, exist_ok=True)
    bag = work / "soak.mcap"
    cfg = config.load("model_ii", {"masses": args.masses, "duration": seconds, "feedback": "rescaled"})
    spec = launch.describe(cfg, realtime=True, respawn=True, subnet=True, record=True)
    shm_before = shm_census()
    load = [os.getloadavg()[0]]
    sampler = Sampler()
    procs: dict[int, subprocess.Popen] = {}
    started = threading.Event()
    outcome: dict = {}
    observers: list[subprocess.Popen] = []
    names: dict[int, str] = {}
    status_file = work / "status.jsonl"
    print(f"soak: {seconds / 60:.0f} min of Model ii N = {args.masses} on {args.hosts} simulated hosts, real time, "
          f"--respawn, recorder and Foxglove; samples every {interval:g} s, warm-up {warmup:g} s; in {work}",
          file=sys.stderr, flush=True)
    with SimulatedHosts(args.hosts) as net:
        runhosts.prepare(spec, net)
        layout = runhosts.place(spec, args.hosts, str(bag))
        last = len(layout) - 1
        if not args.no_foxglove:
            layout[last].append(Part("foxglove", first=PORT))
        run_file = spec.write(work / "run.yaml")

        def on_started(p):
            procs.update(p)
            started.set()

        def supervise():
            try:
                outcome["summary"] = runhosts.run_parts_on(net, spec, layout, run_file, work, on_started=on_started)
            except Exception as exc:  # the run's failure is the report's first line
                outcome["error"] = f"{type(exc).__name__}: {exc}"
            started.set()

        runner = threading.Thread(target=supervise, daemon=True)
        runner.start()
        started.wait()
        if not args.no_foxglove:
            observers.append(subprocess.Popen(
                net.exec(last, [sys.executable, __file__, "--foxglove-client", str(PORT), str(status_file)]),
                stdout=subprocess.DEVNULL, stderr=open(work / "client.log", "w"), stdin=subprocess.DEVNULL,
                preexec_fn=die_with_parent))
            names[observers[-1].pid] = "foxglove client"
        if args.control_leak:
            observers.append(subprocess.Popen([sys.executable, __file__, "--leak", str(args.control_leak)],
                                              stdin=subprocess.DEVNULL, preexec_fn=die_with_parent))
            names[observers[-1].pid] = f"control leak ({args.control_leak:g} MB/h)"
        try:
            next_print = 0.0
            while runner.is_alive():
                sampler.sample([p.pid for p in procs.values()], names)
                t = time.monotonic() - sampler.t0
                if t >= next_print:
                    load.append(os.getloadavg()[0])
                    rss = sum(s.rss_mb[-1] for s in sampler.series.values() if s.t and s.t[-1] == sampler.shm[-1][0])
                    print(f"  {t / 60:6.1f} min: {len(sampler.series)} processes, {rss:.0f} MB resident, "
                          f"load {load[-1]:.1f}", file=sys.stderr, flush=True)
                    next_print = t + max(60.0, seconds / 24)
                runner.join(timeout=interval)
        finally:
            for o in observers:
                o.send_signal(signal.SIGKILL if "leak" in names[o.pid] else signal.SIGINT)
            for o in observers:
                try:
                    o.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    o.kill()
                    o.wait()
    time.sleep(1.0)  # the namespaces are gone with every process of the run; then /dev/shm
    shm_after = shm_census()
    load.append(os.getloadavg()[0])

    status = []
    if status_file.exists():
        for line in status_file.read_text().splitlines():
            w, n, m = json.loads(line)
            status.append((w - sampler.wall0, n, m))
    # the window ends before the run's end: when the plant's ticks stop (its last status) or the
    # first process goes, whichever is first, less two samples
    ends = [t for t, n, _ in status if status and n == status[-1][1]]
    until = min([sampler.full_until()] + ends[:1]) - 2 * interval
    reports = [process_report(s, warmup, until) for s in sampler.series.values() if len(s.t) >= 3]
    report: dict = {"seconds": seconds, "masses": args.masses, "hosts": args.hosts, "interval_s": interval,
                    "warmup_s": warmup, "load_average": [min(load), max(load)], "cores": os.cpu_count(),
                    "window_s": [warmup, until], "processes": reports, "missed": missed_per_minute(status, warmup, until),
                    "shm": {"before": dict(zip(("fastdds_files", "files", "bytes"), shm_before)),
                            "after": dict(zip(("fastdds_files", "files", "bytes"), shm_after)),
                            "max_during": max((s[1] for s in sampler.shm), default=0)}}
    if "error" in outcome:
        report["error"] = outcome["error"]
    summary = outcome.get("summary", {})
    report["realtime"] = summary.get("realtime", {})
    if bag.exists():
        recorded = published.recorded_counts(bag)
        short = published.missing(published.published_counts(work), recorded)
        report["recording"] = {"bytes": bag.stat().st_size, "messages": sum(recorded.values()),
                               "missing": {t: {"published": n, "recorded": r} for t, (n, r) in short.items()},
                               **read_recording(bag)}
    client_log = (work / "client.log").read_text(errors="replace") if (work / "client.log").exists() else ""
    received = [json.loads(line[len("received "):]) for line in client_log.splitlines() if line.startswith("received ")]
    report["foxglove_received"] = sum(received[-1].values()) if received else 0
    report["goals"] = goals(report, args.max_rss_growth)
    report["series"] = {f"{s.name} [{s.pid}]": decimated(s) for s in sampler.series.values()}
    if not args.keep:
        bag.unlink(missing_ok=True)
    return report


def goals(report: dict, max_rss_growth: float) -> dict[str, bool]:
    """The soak's goals (the module's docstring), each true or false."""
    run_procs = [p for p in report["processes"] if not p["observer"]]
    rec = report.get("recording", {})
    m = report["missed"]
    trend, se = m["trend_per_min_per_h"], m["trend_se"]
    return {
        "ran": "error" not in report and bool(run_procs),
        "rss": all(p["rss_growth_mb_per_h"] < max_rss_growth for p in run_procs),
        "missed": bool(m["per_minute"]) and not (trend > 2 * se if se > 0 else trend > 0),
        "fds": all(p["fds_end"] <= p["fds_start"] for p in run_procs),
        "threads": all(p["threads_end"] <= p["threads_start"] for p in run_procs),
        "recording": bool(rec) and not rec["missing"] and rec["mcap_read"] == rec["messages"] == rec["rosbags_read"],
        "shm": report["shm"]["after"]["fastdds_files"] == 0,
    }


def print_table(report: dict) -> None:
    """The report as tables."""
    print(f"\nsoak: {report['seconds'] / 3600:.2f} h, Model ii N = {report['masses']}, {report['hosts']} hosts, "
          f"load average {report['load_average'][0]:.1f}-{report['load_average'][1]:.1f} on {report['cores']} cores; "
          f"growth after a {report['warmup_s']:.0f}-s warm-up")
    print(f"{'process':32s} {'RSS MB':>8s} {'MB/h':>8s} {'LS MB/h':>8s} {'± se':>6s} {'fds':>9s} {'threads':>9s} "
          f"{'CPU %':>6s}")
    for p in sorted(report["processes"], key=lambda p: (p["observer"], p["name"])):
        name = p["name"] + (" (observer)" if p["observer"] else "")
        print(f"{name[:32]:32s} {p['rss_mb_end']:8.1f} {p['rss_growth_mb_per_h']:8.2f} "
              f"{p['rss_growth_ls_mb_per_h']:8.2f} "
              f"{p['rss_growth_ls_se']:6.2f} "
              f"{p['fds_start']:>4d}>{p['fds_end']:<4d} {p['threads_start']:>4d}>{p['threads_end']:<4d} "
              f"{p['cpu_pct']:6.1f}")
    m = report["missed"]
    if m["per_minute"]:
        print(f"missed ticks: {m['missed']} of {m['ticks']} after the warm-up; per minute median "
              f"{float(np.median(m['per_minute'])):.1f}, max {max(m['per_minute']):.0f}; trend "
              f"{m['trend_per_min_per_h']:+.2f} ± {m['trend_se']:.2f} per minute per hour")
    rec = report.get("recording")
    if rec:
        print(f"recording: {rec['messages']} messages ({rec['bytes'] / 2**20:.0f} MB), {len(rec['missing'])} topics "
              f"short; read by mcap {rec['mcap_read']}, by rosbags {rec['rosbags_read']}")
    print(f"/dev/shm Fast DDS files: {report['shm']['before']['fastdds_files']} before, "
          f"{report['shm']['max_during']} most during, {report['shm']['after']['fastdds_files']} after")
    print("goals: " + ", ".join(f"{k} {'ok' if v else 'FAILED'}" for k, v in report["goals"].items()))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    length = ap.add_mutually_exclusive_group()
    length.add_argument("--hours", type=float, help="length of the run (default 2)")
    length.add_argument("--minutes", type=float, help="length of the run, in minutes")
    ap.add_argument("--hosts", type=int, default=3, help="simulated hosts (default 3)")
    ap.add_argument("--masses", type=int, default=12, help="N masses (default 12)")
    ap.add_argument("--interval", type=float, help="seconds between samples (default 10, 2 for runs under 30 min)")
    ap.add_argument("--warmup", type=float, help="seconds left out of the growth rates (default a quarter, "
                    "at most 600)")
    ap.add_argument("--max-rss-growth", type=float, default=1.0, help="the rss goal, MB per hour (default 1)")
    ap.add_argument("--control-leak", type=float, metavar="MB_PER_H",
                    help="also sample a process leaking this much (a positive control)")
    ap.add_argument("--no-foxglove", action="store_true", help="without the bridge and its client")
    ap.add_argument("--work-dir", help="folder for the run's logs and recording (default: a temp folder)")
    ap.add_argument("--keep", action="store_true", help="keep the recording")
    ap.add_argument("--json", metavar="PATH", help="also write the report here")
    ap.add_argument("--foxglove-client", nargs=2, metavar=("PORT", "OUT"), help=argparse.SUPPRESS)
    ap.add_argument("--leak", type=float, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.foxglove_client:
        return foxglove_client(int(args.foxglove_client[0]), Path(args.foxglove_client[1]))
    if args.leak is not None:
        return control_leak(args.leak)
    if args.hours is None and args.minutes is None:
        args.hours = 2.0
    if (args.hours or 0) <= 0 and (args.minutes or 0) <= 0:
        ap.error("the run's length must be positive")
    if os.geteuid() != 0:
        ap.error("the simulated hosts need root (network namespaces)")
    if args.work_dir and Path(args.work_dir).is_dir() and any(Path(args.work_dir).iterdir()):
        ap.error(f"--work-dir {args.work_dir} is not empty (another run's logs would count as this one's)")
    report = run(args)
    print_table(report)
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1))
    print(json.dumps(report))
    return 0 if report["goals"]["ran"] else 1


if __name__ == "__main__":
    sys.exit(main())
