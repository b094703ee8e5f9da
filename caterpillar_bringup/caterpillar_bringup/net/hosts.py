"""Hosts simulated on this machine: network namespaces joined by veth links on a
private bridge, each with its own address, and faults injected on their links.

    switch namespace  cat<pid>_<n>sw  a bridge (multicast snooping off) with one port per host
    host namespaces   cat<pid>_<n>h<i>  eth0 = 10.77.0.<i+1>/24, lo up, a route for multicast

Loss is an iptables rule in a host's namespace (statistic match, random, on what enters
eth0); a cut is the host's switch port set down (its own address and routes stay, as a
pulled cable leaves them). Everything lives in the namespaces: deleting them removes the
links and rules. `SimulatedHosts` deletes them on every exit path, and a leftover of a
launcher that died (its pid is gone) is removed by the next one.
"""

from __future__ import annotations

import itertools
import json
import os
import re
import secrets
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from ..launch import RunFailed, _die_with_parent, failure, pick_domain
from ..runfile import Part, RunSpec, split_segments
from .errors import NetError
from .sysdeps import require

SUBNET = "10.77.0"
_NAME = re.compile(r"^cat(\d+)_(\d+)(?:sw|h\d+)$")
_seq = itertools.count()


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    out = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30)
    if check and out.returncode != 0:
        raise NetError(f"ip {' '.join(args)}: {out.stderr.strip() or out.returncode}")
    return out


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def namespaces() -> list[str]:
    out = _ip("netns", "list", check=False)
    return [line.split()[0] for line in out.stdout.splitlines() if line.strip()]


def remove_namespace(ns: str) -> None:
    """Kill every process in a namespace, then delete it (its links and rules go with it)."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        pids = [int(p) for p in _ip("netns", "pids", ns, check=False).stdout.split()]
        for pid in pids:
            try:
                os.kill(pid, sig)
            except ProcessLookupError:
                pass
        if not pids:
            break
        time.sleep(0.3)
    _ip("netns", "del", ns, check=False)


def cleanup_stale() -> list[str]:
    """Remove the namespaces of simulated hosts whose launcher is gone; return their names."""
    stale = [ns for ns in namespaces() if (m := _NAME.match(ns)) and not _alive(int(m.group(1)))]
    for ns in stale:
        remove_namespace(ns)
    return stale


class SimulatedHosts:
    """H hosts on a private bridge; a context manager that removes all it made."""

    def __init__(self, n: int, loss: float = 0.0) -> None:
        if not (1 <= n <= 200):
            raise NetError(f"invalid --hosts {n}: 1..200")
        if not (0.0 <= loss < 1.0):
            raise NetError(f"invalid --loss {loss}: 0 <= P < 1 (a fraction of the packets)")
        require(["ip"] + (["iptables"] if loss else []), "caterpillar launch --hosts")
        self.n, self.loss = n, loss
        tag = f"cat{os.getpid()}_{next(_seq)}"
        self.switch = f"{tag}sw"
        self.hosts = [f"{tag}h{i}" for i in range(n)]
        self.addresses = [f"{SUBNET}.{i + 1}" for i in range(n)]
        self.made: list[str] = []

    def __enter__(self) -> "SimulatedHosts":
        cleanup_stale()
        try:
            self.up()
        except BaseException:
            self.down()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.down()

    def up(self) -> None:
        sw = self.switch
        _ip("netns", "add", sw)
        self.made.append(sw)
        _ip("-n", sw, "link", "add", "br0", "type", "bridge", "mcast_snooping", "0")
        _ip("-n", sw, "link", "set", "br0", "up")
        for i, (ns, addr) in enumerate(zip(self.hosts, self.addresses)):
            _ip("netns", "add", ns)
            self.made.append(ns)
            a, b = f"c{secrets.token_hex(4)}a", f"c{secrets.token_hex(4)}b"  # short-lived names in this namespace
            _ip("link", "add", a, "type", "veth", "peer", "name", b)
            _ip("link", "set", a, "netns", ns)
            _ip("link", "set", b, "netns", sw)
            _ip("-n", ns, "link", "set", a, "name", "eth0")
            _ip("-n", sw, "link", "set", b, "name", f"p{i}")
            _ip("-n", sw, "link", "set", f"p{i}", "master", "br0", "up")
            _ip("-n", ns, "addr", "add", f"{addr}/24", "dev", "eth0")
            _ip("-n", ns, "link", "set", "eth0", "up")
            _ip("-n", ns, "link", "set", "lo", "up")
            _ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", "eth0")
            if self.loss:
                self.set_loss(i, self.loss)

    def down(self) -> None:
        for ns in reversed(self.made):
            remove_namespace(ns)
        self.made.clear()

    def exec(self, i: int, cmd: list[str]) -> list[str]:
        """`cmd` run inside host i."""
        return ["ip", "netns", "exec", self.hosts[i], *cmd]

    def set_loss(self, i: int, p: float) -> None:
        """Drop the fraction p of the packets entering host i (0: none)."""
        ipt = ["ip", "netns", "exec", self.hosts[i], "iptables"]
        subprocess.run(ipt + ["-F", "INPUT"], check=True, capture_output=True, timeout=30)
        if p > 0:
            out = subprocess.run(ipt + ["-A", "INPUT", "-i", "eth0", "-m", "statistic", "--mode", "random",
                                        "--probability", f"{p:.6f}", "-j", "DROP"],
                                 capture_output=True, text=True, timeout=30)
            if out.returncode != 0:
                raise NetError(f"iptables in {self.hosts[i]}: {out.stderr.strip()}")

    def cut(self, i: int) -> None:
        """Pull host i's cable: its switch port goes down."""
        _ip("-n", self.switch, "link", "set", f"p{i}", "down")

    def restore(self, i: int) -> None:
        _ip("-n", self.switch, "link", "set", f"p{i}", "up")


def place(spec: RunSpec, hosts: int, record: str | None) -> list[list[Part]]:
    """The plant on the first host, the segments split evenly over the rest, the monitor
    (and the recorder) on the last; one host runs everything."""
    K = spec.n_oscillators
    if hosts == 1:
        layout = [[Part("plant"), Part("segments", 0, K - 1)]]
    else:
        layout = [[Part("plant")]] + [[Part("segments", a, b)] for a, b in split_segments(K, hosts - 1)]
        layout += [[] for _ in range(hosts - len(layout))]  # more hosts than segments: idle ones
    if spec.discovery.server:
        layout[0].insert(0, Part("discovery-server"))
    if spec.recorder:
        layout[-1].append(Part("recorder", path=str(Path(record).resolve()) if record else "run.mcap"))
    if spec.monitor:
        layout[-1].append(Part("monitor"))
    return layout


def run_on_simulated_hosts(spec: RunSpec, hosts: int, *, loss: float = 0.0, record: str | None = None,
                           log_dir: str | None = None, progress: bool = False, stop=None,
                           secure: str | Path | None = None) -> dict[str, Any]:
    """The run on `hosts` simulated hosts; the same summary as one host gives. `secure`: a
    folder from `caterpillar certs` with certificates host0, host1, ... (net/tls.py)."""
    import tempfile

    run_dir = Path(log_dir) if log_dir else Path(tempfile.mkdtemp(prefix="caterpillar-hosts-"))
    run_dir.mkdir(parents=True, exist_ok=True)
    with SimulatedHosts(hosts, loss) as net:
        prepare(spec, net)
        layout = place(spec, hosts, record)
        run_file = spec.write(run_dir / "run.yaml")
        return run_parts_on(net, spec, layout, run_file, run_dir, progress=progress, stop=stop, secure=secure)


def prepare(spec: RunSpec, net: SimulatedHosts) -> None:
    """Fit a run description to the simulated hosts: a domain, SUBNET discovery, and the
    Discovery Server ("auto") on the first host."""
    if spec.domain < 0:
        spec.domain = pick_domain()  # the namespaces are private: nobody else is there
    if spec.discovery.server == "auto":
        spec.discovery.server = f"{net.addresses[0]}:11811"
    spec.discovery.range = "SUBNET"


def run_parts_on(net: SimulatedHosts, spec: RunSpec, layout: list[list[Part]], run_file: Path, run_dir: Path,
                 *, progress: bool = False, on_started=None, stop=None,
                 secure: str | Path | None = None) -> dict[str, Any]:
    """Start one `caterpillar launch --part ...` per host that has parts; wait for them;
    return the monitor's summary. `on_started(procs)` lets a caller inject faults;
    `secure`: the certificate folder, host i taking certificate hostI."""
    procs: dict[int, subprocess.Popen] = {}
    logs: dict[int, Path] = {}
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    try:
        for i, parts in enumerate(layout):
            if not parts:
                continue
            logs[i] = run_dir / f"host{i}.log"
            cmd = [sys.executable, "-m", "caterpillar_bringup.cli", "launch", "--run-file", str(run_file),
                   "--log-dir", str(run_dir / f"host{i}"), "--json"]
            for p in parts:
                cmd += ["--part", str(p)]
            if secure is not None:
                cmd += ["--secure", str(secure), "--tls-name", f"host{i}"]
            host_env = dict(env, CATERPILLAR_HOST=f"host {i} ({net.addresses[i]})")
            with open(logs[i], "wb") as err:
                procs[i] = subprocess.Popen(net.exec(i, cmd), stdout=subprocess.PIPE, stderr=err,
                                            stdin=subprocess.DEVNULL, env=host_env, preexec_fn=_die_with_parent)
        if on_started is not None:
            on_started(procs)
        failed: list[tuple[float, int]] = []
        first_done = None
        while any(p.poll() is None for p in procs.values()):
            if stop is not None and stop.is_set():
                raise KeyboardInterrupt  # stopped: every host is stopped below
            for i, p in procs.items():
                if p.poll() not in (None, 0) and all(i != j for _, j in failed):
                    failed.append((time.monotonic(), i))
            # after the first failure, the other hosts see its consequences (a stalled input, a lost plant)
            # within the input timeout, each on its own: their reasons are in the report, then they stop
            if failed and time.monotonic() - failed[0][0] > spec.input_timeout + 2.0:
                break
            if first_done is None and any(p.poll() == 0 for p in procs.values()):
                first_done = time.monotonic()
            if first_done is not None and time.monotonic() - first_done > 30.0:
                late = [f"host {i}" for i, p in procs.items() if p.poll() is None]
                print(f"caterpillar launch: warning: {', '.join(late)} still running 30 s after the run ended; "
                      f"stopping them", file=sys.stderr)
                break
            time.sleep(0.1)
        for i, p in procs.items():
            if p.poll() not in (None, 0) and all(i != j for _, j in failed):
                failed.append((time.monotonic(), i))
        if failed:
            raise _host_failure(failed, logs, layout, net)
        monitor = [i for i, parts in enumerate(layout) if any(p.kind == "monitor" for p in parts)]
        if not monitor:
            return {"run_id": spec.run_id, "state": "complete"}
        m = procs[monitor[0]]
        if m.poll() != 0:
            raise RunFailed(f"host {monitor[0]} ({net.addresses[monitor[0]]}; monitor) did not finish with its "
                              f"summary: {_error_line(logs[monitor[0]])}")
        out = m.stdout.read().decode(errors="replace").strip().splitlines()
        summary = json.loads(out[-1])
        summary["hosts"] = [{"host": i, "address": net.addresses[i], "parts": [str(p) for p in parts]}
                            for i, parts in enumerate(layout)]
        summary["loss"] = net.loss
        summary["log_dir"] = str(run_dir)
        return summary
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        deadline = time.monotonic() + 8.0
        for p in procs.values():
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=5)


def _error_line(log: Path) -> str:
    lines = log.read_text(errors="replace").splitlines() if log.exists() else []
    for line in reversed(lines):
        if "error" in line.lower():
            return line.strip()
    return lines[-1].strip() if lines else "no output"


_CONSEQUENCE = ("lost the plant", "no input on", "never heard the plant")


def _host_failure(failed, logs, layout, net) -> RunFailed:
    """One line: the host whose failure is the cause (a killed node before the
    timeouts it causes elsewhere), naming the host, its address and its parts."""
    lines = [(i, _error_line(logs[i])) for _, i in failed]
    causes = [x for x in lines if not any(c in x[1] for c in _CONSEQUENCE)] or lines
    i, line = causes[0]
    line = re.sub(r"^caterpillar launch: error: ", "", line)
    m = re.match(r"node (\S+) exited with status (-?\d+)", line)
    return failure(f"host {i} ({net.addresses[i]}; {', '.join(str(p) for p in layout[i])}): {line}",
                   node=m.group(1) if m else None, status=int(m.group(2)) if m else None,
                   host=f"host {i} ({net.addresses[i]})")

