"""A run across hosts simulated on this machine (net/hosts.py): where each part runs, one
launcher per host in its namespace, and the first cause when a host fails."""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from segment_controller.runtime import EXIT_INTERRUPTED

from ..net.hosts import SimulatedHosts
from .errors import RunFailed
from .launch import SECURE_STOP_GRACE_S, clean_shared_memory, die_with_parent, failure, pick_domain
from .runfile import Part, RunSpec, split_segments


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
    return the monitor's summary. `on_started(procs)` lets a caller inject faults; `stop` (a
    threading.Event) ends the run early, with the summary of its ticks so far ("stopped": true);
    `secure`: the certificate folder, host i taking certificate hostI."""
    procs: dict[int, subprocess.Popen] = {}
    logs: dict[int, Path] = {}
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    clean_shared_memory()  # once for every simulated host: they share this machine's /dev/shm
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
                                            stdin=subprocess.DEVNULL, env=host_env, preexec_fn=die_with_parent)
        if on_started is not None:
            on_started(procs)
        failed: list[tuple[float, int]] = []
        first_done = None
        while any(p.poll() is None for p in procs.values()):
            if stop is not None and stop.is_set():
                return _with_hosts(_stopped(procs, logs, layout, net, spec), layout, net, run_dir)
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
                late = [i for i, p in procs.items() if p.poll() is None]
                print(f"caterpillar launch: warning: {', '.join(f'host {i}' for i in late)} still running 30 s "
                      f"after the run ended; stopping them (their stacks: in their logs)", file=sys.stderr)
                for i in late:  # where it waits, for its log (the launcher's handler of SIGUSR1)
                    with contextlib.suppress(OSError):
                        procs[i].send_signal(signal.SIGUSR1)
                time.sleep(1.0)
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
        return _with_hosts(json.loads(out[-1]), layout, net, run_dir)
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


def _with_hosts(summary: dict[str, Any], layout: list[list[Part]], net: SimulatedHosts,
                run_dir: Path) -> dict[str, Any]:
    """The monitor's summary with where the run ran: each host's address and parts, the loss."""
    summary["hosts"] = [{"host": i, "address": net.addresses[i], "parts": [str(p) for p in parts]}
                        for i, parts in enumerate(layout)]
    summary["loss"] = net.loss
    summary["log_dir"] = str(run_dir)
    return summary


def _stopped(procs: dict[int, subprocess.Popen], logs: dict[int, Path], layout: list[list[Part]],
             net: SimulatedHosts, spec: RunSpec) -> dict[str, Any]:
    """Stop a run early: the monitor's host first (SIGINT, as Ctrl-C: its launcher prints the
    summary of the ticks so far), so that no other host's end reaches it as a failure; the
    other hosts are stopped after it. A run without a monitor has no summary to give."""
    monitor = [i for i, parts in enumerate(layout) if any(p.kind == "monitor" for p in parts)]
    if not monitor:
        return {"run_id": spec.run_id, "state": "stopped", "stopped": True}
    i = monitor[0]
    m, wait = procs[i], SECURE_STOP_GRACE_S + 10.0
    host, who = f"host {i} ({net.addresses[i]})", f"host {i} ({net.addresses[i]}; monitor)"
    m.send_signal(signal.SIGINT)
    try:
        out, _ = m.communicate(timeout=wait)
    except subprocess.TimeoutExpired:
        raise RunFailed(f"{who} still ran {wait:g} s after it was stopped", host=host) from None
    lines = out.decode(errors="replace").strip().splitlines()
    if m.returncode != EXIT_INTERRUPTED or not lines or not lines[-1].startswith("{"):
        raise RunFailed(f"{who} stopped without its summary (status {m.returncode}): "
                        f"{_error_line(logs[i])}", host=host)
    return json.loads(lines[-1])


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

