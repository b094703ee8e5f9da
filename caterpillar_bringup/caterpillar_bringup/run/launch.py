"""`caterpillar launch`: the plant and N-1 segment nodes, each its own OS process.

The launcher validates the config before any process starts, writes one ROS 2
parameters file for the run, wires the chain by remapping each segment's
relative topics (phase, shear, rear/phase, front/phase), and runs a monitor
node in its own process that follows body/state for progress and the summary.
Children log to files under the run's log folder; when one fails, the
launcher prints the line that says why and names the node.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import os
import random
import re
import secrets
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from segment_controller.errors import ParameterError
from segment_controller.runtime import DEFAULT_EXECUTOR, EXIT_DISCOVERY, EXIT_MIXED, EXIT_TIMEOUT, EXIT_USAGE
from segment_controller.wire import decode_body_state_head  # pure Python, no rclpy

from ..science import analysis, reference
from ..science.config import BODY_PARAMETERS, ModelConfig
from . import registry
from .errors import DiscoveryFailed, InputMissing, LaunchError, NodeFailed, PlantLost, RunFailed
from .lifecycle import PlantLifecycle
from .options import MAX_DOMAIN, RunOptions
from .runfile import NAMESPACE, Discovery, Part, RunSpec, all_parts, segment_name
from .samples import BodySamples

# Measured here: with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, 23 segment processes
# (25 participants with the plant and the launcher) discover each other, 47 do not
# (some pairs never match); SUBNET discovery has no such limit.
LOCALHOST_MAX_SEGMENT_PROCESSES = 23


def failure(message: str, node: str | None = None, status: int | None = None, host: str | None = None) -> RunFailed:
    """The RunFailed subclass for a node's last error line, with where it happened."""
    topic = tick = None
    m = re.search(r"no input on (/[^\s,]+)(?:[^\n]*? for tick (\d+))?", message)
    if m:
        topic, tick = m.group(1), int(m.group(2)) if m.group(2) else None
        return InputMissing(message, node=node, status=status, host=host, topic=topic, tick=tick)
    if "graph incomplete" in message or "never heard the plant" in message:
        return DiscoveryFailed(message, node=node, host=host)
    if "lost the plant" in message:
        m = re.search(r"at tick (\d+)", message)
        return PlantLost(message, node=node, host=host, tick=int(m.group(1)) if m else None)
    return NodeFailed(message, node=node, status=status, host=host)


def validate_domain(domain: int) -> int:
    """`domain` if it is a ROS_DOMAIN_ID this Fast DDS build takes (0..MAX_DOMAIN); LaunchError otherwise."""
    if not (0 <= domain <= MAX_DOMAIN):
        raise LaunchError(f"invalid --domain {domain}: ROS_DOMAIN_ID must be 0..{MAX_DOMAIN} with this Fast DDS build")
    return domain


def environment_domain() -> int:
    """ROS_DOMAIN_ID when it is set (a ROS user's domain), else -1 (a free one is picked at start)."""
    text = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if not text:
        return -1
    try:
        domain = int(text)
    except ValueError:
        raise LaunchError(f"invalid ROS_DOMAIN_ID {text!r} in the environment: a number 0-{MAX_DOMAIN}") from None
    if not 0 <= domain <= MAX_DOMAIN:
        raise LaunchError(f"invalid ROS_DOMAIN_ID {domain} in the environment: 0-{MAX_DOMAIN}")
    return domain


def new_run_id() -> str:
    """A run id: when the run was described, and 24 random bits (two runs never share one)."""
    return f"{time.strftime('%Y%m%d-%H%M%S')}-{secrets.token_hex(3)}"


def node_parameters(cfg: ModelConfig, clock_mode: str, input_timeout: float,
                    expect_state_subscribers: int = 1, startup_timeout: float = 60.0,
                    run_id: str = "", discovery_timeout: float | None = None) -> dict[str, Any]:
    """The run's ROS 2 parameters file, one entry per node (fully qualified names)."""
    op = cfg.oscillator_params()
    law = cfg.law()
    if law is not None and not law.deployable:
        raise ParameterError("feedback_law", cfg.feedback_law,
                             f"a {law.family} law reads every mass's force, and a segment node hears only its own "
                             "shear and its neighbours' phases: the node graph runs local laws only (the reference "
                             "integrator, `caterpillar simulate`, runs this one)")
    discovery = max(60.0, startup_timeout) if discovery_timeout is None else float(discovery_timeout)
    theta0 = reference.initial_phases(cfg)
    out: dict[str, Any] = {
        f"{NAMESPACE}/plant": {"ros__parameters": {
            "masses": cfg.masses, "alpha": [float(a) for a in cfg.alphas()],
            "m": cfg.m, "k": cfg.k, "c": cfg.c, "dt": cfg.dt, "control_dt": cfg.control_dt, "L_bar": cfg.L_bar,
            "integrator": cfg.integrator, "shear_source": cfg.shear_source, "clock_mode": clock_mode,
            "duration": cfg.duration, "input_timeout": input_timeout, "startup_timeout": startup_timeout,
            "discovery_timeout": discovery, "expect_state_subscribers": expect_state_subscribers,
            "expect_monitors": expect_state_subscribers,
            "run_id": run_id, "exit_on_configure_failure": True,
        }}}
    if cfg.plant == "mujoco":
        out[f"{NAMESPACE}/plant"]["ros__parameters"].update(
            backend="mujoco", **{name: getattr(cfg, name) for name in BODY_PARAMETERS})
    for k in range(cfg.n_oscillators):
        out[f"{NAMESPACE}/{segment_name(k)}"] = {"ros__parameters": {
            "segment": k, "n_segments": cfg.n_oscillators,
            "omega": op.omega, "epsilon": op.epsilon, "sigma": op.sigma, "L_bar": op.L_bar, "A": op.A,
            "waveform": op.waveform, "initial_phase": float(theta0[k]), "control_dt": cfg.control_dt,
            "clock_mode": clock_mode, "input_timeout": input_timeout, "startup_timeout": startup_timeout,
            "discovery_timeout": discovery, "run_id": run_id,
            # a learned law's file, absolute: the node may start in another folder (or on another host)
            "feedback_law": str(Path(cfg.feedback_law).expanduser().resolve()) if cfg.feedback_law else "",
            # no sim time: a lockstep segment stamps tick * control_dt itself and never reads the ROS clock,
            # so it needs no /clock subscription (only its neighbours' phases and its shear)
            "use_sim_time": False,
        }}
    return out


def segment_remaps(k: int, n_oscillators: int) -> list[str]:
    """Node-scoped remap rules that wire segment k into the chain."""
    name = segment_name(k)
    rules = [f"{name}:phase:={name}/phase", f"{name}:shear:={name}/shear"]
    if k > 0:
        rules.append(f"{name}:rear/phase:={segment_name(k - 1)}/phase")
    if k < n_oscillators - 1:
        rules.append(f"{name}:front/phase:={segment_name(k + 1)}/phase")
    return rules


def _check_remaps(rules: list[str], n_oscillators: int) -> dict[str, list[str]]:
    """`NODE:FROM:=TO` rules by node; NODE is plant or segment_<k>."""
    names = {"plant"} | {segment_name(k) for k in range(n_oscillators)}
    out: dict[str, list[str]] = {}
    for rule in rules:
        node, sep, rest = rule.partition(":")
        if not sep or ":=" not in rest or node not in names:
            raise LaunchError(f"invalid --remap {rule!r}: use NODE:FROM:=TO with NODE one of plant, "
                              f"segment_0..segment_{n_oscillators - 1}")
        out.setdefault(node, []).append(rule)
    return out


def clean_shared_memory() -> None:
    """Remove what Fast DDS left in /dev/shm for processes that are gone (net/shm.py), before a run
    adds its own; never stops the run."""
    from ..net import shm

    try:
        shm.clean()
    except OSError as exc:
        print(f"caterpillar launch: warning: could not clean /dev/shm: {exc}", file=sys.stderr)


def die_with_parent() -> None:
    """Have the kernel send this process SIGTERM when its parent dies (a child's preexec_fn)."""
    libc = ctypes.CDLL("libc.so.6", use_errno=True)
    libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG: no orphan if the launcher is killed


@dataclass
class Child:
    """One OS process of the run (a node, a group of nodes, the recorder, the bridge, the Discovery Server): its
    command, its log file and the segments it hosts; `restarts` counts its respawns."""
    name: str  # what the user reads: "plant", "segment_3" or "segments 0-3"
    cmd: list[str]
    log: Path
    proc: subprocess.Popen | None = None
    restarts: int = 0
    indices: tuple[int, ...] = ()  # the segments this process hosts
    env: dict[str, str] | None = None  # its own environment instead of the run's (the secure Discovery Server)

    def start(self, env: dict[str, str], extra: list[str] | None = None) -> None:
        """Start the process (`cmd`, then `extra`) with `env` (or its own environment), its output appended to its log;
        it gets SIGTERM if the launcher dies."""
        fh = open(self.log, "ab")
        self.proc = subprocess.Popen(self.cmd + (extra or []), stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     env=self.env if self.env is not None else env, preexec_fn=die_with_parent)
        fh.close()

    def reason(self) -> str:
        """The last error line the child wrote."""
        try:
            lines = self.log.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        for line in reversed(lines):
            if "error" in line.lower():
                return line.strip()
        return lines[-1].strip() if lines else ""


@dataclass
class Monitor:
    """Follows the run in this process (its own rclpy context on the run's domain): the
    plant's status on /diagnostics, and body/state for progress, respawns and the summary."""

    domain: int
    every: int  # keep one sample every `every` ticks
    n_masses: int = 0  # body states of another size are another graph's on the same domain: ignored
    run_id: str = ""  # body states and plant status of another run are ignored
    name: str = "monitor"
    follow_state: bool = True
    announce: bool = False  # say "ready" on /diagnostics: the run's monitor part, which the plant waits for
    announcing: bool = True  # until a body state arrives, and again while a (respawned) plant waits
    samples: BodySamples = field(default_factory=BodySamples)  # bounded: a run of any length holds it flat
    last_tick: int = -1
    _last: Any = None  # the newest body state: its CDR bytes until somebody reads it (`last`)
    diagnostics: dict[str, float] | None = None  # the plant's realtime statistics
    plant_state: str = ""  # waiting | running | complete, from the plant's status
    plant_heard: float | None = None  # monotonic time of its last status
    plant_tick: int = -1
    plant_stats: dict[str, float] = field(default_factory=dict)  # the numbers of the plant's last status
    foreign_plants: set = field(default_factory=set)  # run ids of other runs' plants heard here (at most 16)
    inputs: dict[str, dict[str, int]] = field(default_factory=dict)  # refused inputs by node and reason
    first_wall: float | None = None  # monotonic time of the first and last body state
    last_wall: float | None = None
    foreign: int = 0
    environ: dict[str, str] | None = None  # the run's environment, for this process's participants of it

    def start(self) -> None:
        """Join the run (its participant made with `environ`, the run's environment) and follow it
        in a thread of its own."""
        from caterpillar_msgs.msg import BodyState
        from plant_sim.node import STATE_QOS
        from segment_controller.runtime import make_executor, own_context

        # no rclpy signal handlers: the monitor may start in a thread of a script (api.Run), and
        # rclpy's C handler would take Ctrl-C from Python
        self._ctx, self.node = own_context(self.domain, self.name, namespace=NAMESPACE, environ=self.environ)
        if self.follow_state:
            # as bytes: a full BodyState costs about 50 us to read, and only one in `every` is kept
            self.node.create_subscription(BodyState, "body/state", self._on_state_bytes, STATE_QOS, raw=True)
        from diagnostic_msgs.msg import DiagnosticArray

        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 10)
        self._diag_pub = self.node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.node.create_timer(0.25, self._announce)
        self._ex = make_executor(DEFAULT_EXECUTOR, context=self._ctx)
        self._ex.add_node(self.node)
        self._stopping = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _announce(self) -> None:
        """Until a body state arrives, and while a plant waits (a respawned one): "ready" on /diagnostics once this node's readers have
        matched the plant's writers and it has heard the plant's own status (the way the run's end
        is told to it). The plant waits for it (expect_monitors): its own count of subscribers is
        the writer's side of the match, and the reader's side can follow seconds later (a discovery
        message repaired at the next heartbeat), by when a fast lockstep run is over and its states
        reach the monitor in one late burst. Only the run's monitor part announces: another host's
        launcher saying "ready" let a plant start before the monitor of a 3-host run had heard it."""
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        if not self.announce or not self.announcing or self.plant_heard is None:
            return
        subs = list(self.node.subscriptions)
        if any(sub.get_publisher_count() < 1 for sub in subs):
            return
        status = DiagnosticStatus(level=DiagnosticStatus.OK, name=f"{NAMESPACE}/{self.name}: ready",
                                  message="monitor ready: its readers matched the plant's writers",
                                  values=[KeyValue(key="run_id", value=self.run_id)])
        self._diag_pub.publish(DiagnosticArray(status=[status]))

    def _spin(self) -> None:
        # spin_once in a loop, and stop between two calls (an executor's shutdown() from another thread can hang)
        while not self._stopping.is_set():
            try:
                self._ex.spin_once(timeout_sec=0.1)
            except Exception:
                if self._stopping.is_set():
                    return
                raise

    @property
    def last(self):
        """The newest body state of this run (a BodyState), or None."""
        data = self._last  # read once: the monitor's thread may put a newer state there meanwhile
        if isinstance(data, bytes):
            from rclpy.serialization import deserialize_message

            from caterpillar_msgs.msg import BodyState

            data = deserialize_message(data, BodyState)
        return data

    def _on_state_bytes(self, data: bytes) -> None:
        head = decode_body_state_head(data)
        if head is None or head.run_id != self.run_id or (self.n_masses and (head.n_position != self.n_masses
                                                                             or head.n_phase != self.n_masses - 1)):
            self.foreign += 1
            return
        now = time.monotonic()
        if self.first_wall is None:
            self.first_wall = now
        self.last_wall = now
        self.announcing = False
        if head.tick % self.every == 0:
            from rclpy.serialization import deserialize_message

            from caterpillar_msgs.msg import BodyState

            msg = deserialize_message(data, BodyState)
            self.samples.add(head.tick, self.every, msg.position, msg.phase)
        if head.tick > self.last_tick:
            self.last_tick, self._last = head.tick, data

    def _on_diagnostics(self, msg) -> None:
        """This run's statuses (their run_id value): the plant's loop, and any node's refused inputs."""
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            node, is_plant = status.name.split(":")[0], status.name.startswith(f"{NAMESPACE}/plant")
            if values.get("run_id", "") != self.run_id:
                if is_plant and len(self.foreign_plants) < 16:  # bounded, whatever a publisher sends
                    self.foreign_plants.add(values.get("run_id", ""))
                continue
            values.pop("run_id", None)
            stats = {}
            for k, v in values.items():
                try:
                    stats[k] = float(v)
                except ValueError:
                    pass
            if is_plant:
                self.plant_heard = time.monotonic()
                self.plant_state = values.get("state", "")
                if self.plant_state in ("inactive", "waiting"):  # a plant (respawned, on any host) waits for it
                    self.announcing = True
                self.plant_tick = int(stats["ticks"]) if math.isfinite(stats.get("ticks", math.nan)) else -1
                self.plant_stats = stats
                if "jitter_p99_ms" in stats:
                    self.diagnostics = stats
            dropped = {k[len("dropped_"):]: int(v) for k, v in stats.items()
                       if k.startswith("dropped_") and math.isfinite(v) and v}
            if dropped or node in self.inputs:
                self.inputs[node] = dropped

    def other_nodes(self) -> list[str]:
        """The fully qualified names of the nodes on the graph, but this monitor."""
        return [f"{ns.rstrip('/')}/{n}" for n, ns in self.node.get_node_names_and_namespaces()
                if not (n == self.name and ns == NAMESPACE)]

    def stop(self, timeout: float = 5.0) -> None:
        """Stop spinning and shut the context down; a shutdown that hangs in DDS (seen once
        in a multi-host run) is left behind after `timeout` rather than hanging the launcher."""
        from segment_controller.runtime import close_in_time

        self._stopping.set()
        self._thread.join(timeout=2.0)
        if not close_in_time(self.node, self._ctx, timeout):
            print(f"caterpillar launch: warning: the {self.name} node's ROS context did not shut down "
                  f"within {timeout:g} s; leaving it", file=sys.stderr)

    def summary(self, control_dt: float) -> dict[str, Any]:
        """The run's summary from the states heard so far. A stopped run's graph still runs while this
        is computed, and states keep arriving: the final state is taken once, and the samples copied."""
        last = self.last
        ticks, x, theta = self.samples.arrays(upto=last.tick if last is not None else None)
        if not len(ticks) or last is None:
            raise LaunchError("the monitor received no body state: nothing to summarise")
        t = ticks * control_dt
        # the tick of the final state: a stopped run ends where it was, and the reference can be run to it
        return {**analysis.summarize(t, x, theta, np.array(last.position), np.array(last.phase)),
                "final_tick": int(last.tick)}


def pick_domain(seed: int | None = None) -> int:
    """A random domain id from 100 to MAX_DOMAIN (reproducible with `seed`, else from the system's randomness)."""
    rng = random.Random(seed) if seed is not None else random.SystemRandom()  # two runs started at once differ
    return rng.randint(100, MAX_DOMAIN)


def free_domain(tries: int = 6, discovery_range: str | None = None) -> int:
    """A domain id on which nobody else is heard, tried on `discovery_range` (ROS_AUTOMATIC_DISCOVERY_RANGE:
    the run's; None: this process's)."""
    environ = None if discovery_range is None else {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": discovery_range}
    chosen = pick_domain()
    for _ in range(tries):
        probe = Monitor(chosen, 1, 0, "", name="domain_probe", follow_state=False, environ=environ)
        probe.start()
        time.sleep(0.3)
        busy = probe.other_nodes()
        probe.stop()
        if not busy:
            break
        chosen = pick_domain()
    return chosen


def default_nodes_per_process(n_segments: int, cores: int | None = None, literal: bool = False) -> int:
    """The default layout: every segment node in a process of its own when the run spans hosts
    (`literal`: a board per segment) or respawns segments (a respawn restarts one segment's
    process); else the segment nodes share one process per core but one (that one is the
    plant's), never more processes than segments.

    Measured here (2 cores, Model ii, lockstep, bench/graph.py): at N = 12, one process per
    segment ran 221 ticks/s, 2 processes of 6 nodes 341 and one of 11 412; at N = 48, 47 to
    12 nodes per process all ran 100-105 ticks/s. Every process is one more DDS participant
    (discovery grows with their square) and one more wake-up per message, and two cores
    cannot run more than two at once."""
    if literal:
        return 1
    cores = cores or len(os.sched_getaffinity(0))
    processes = max(1, min(n_segments, cores - 1))
    return -(-n_segments // processes)


COMPOSE_MAX_SEGMENTS = 96  # the default layout composes lockstep runs up to this N (masses); see default_compose


def default_compose(n_segments: int, realtime: bool, literal: bool) -> bool:
    """Whether the default layout hosts the segment nodes in the plant's process: in lockstep
    runs on one host, up to COMPOSE_MAX_SEGMENTS masses (as far as it was measured). A
    lockstep tick waits for two hops (the plant's shears out, the phases back); between
    processes each is a shared-memory push, a semaphore post and two wake-ups, in one
    process Fast DDS hands the sample to the reader directly. Measured here (2 cores,
    Model ii, lockstep, WaitSetExecutor, bench/graph.py and interleaved runs):
    N = 4: 1,896 ticks/s composed against 1,057 in two processes; N = 12: 669-810 against
    432; N = 24: 408 against 249; N = 48: 159-182 against 132; N = 96: 72-80 against 58-68.
    Real time is not composed (the plant's timer would share one thread with every segment's)."""
    return not realtime and not literal and n_segments <= COMPOSE_MAX_SEGMENTS


def describe(cfg: ModelConfig, options: RunOptions | None = None, *, record: bool | None = None,
             monitor: bool = True, record_dt: float = 0.1, heartbeat_ms: float | None = None,
             run_id: str | None = None, **values) -> RunSpec:
    """The run description every host of the run reads (validated before anything starts), from the
    model `cfg` and the run's `options` (RunOptions; `values` change single options, by name).
    `record`: a recorder will take part (default: options.record is given); `monitor`: the
    launcher's monitor will; `heartbeat_ms`: Fast DDS's heartbeat period (default: 20 ms for runs
    beyond this host, else Fast DDS's own)."""
    o = (options or RunOptions()).with_values(**values).check()
    record = o.record is not None if record is None else record
    realtime, domain, respawn, compose, executor, subnet = o.realtime, o.domain, o.respawn, o.compose, o.executor, o.subnet
    nodes_per_process, hardware, calibration = o.nodes_per_process, o.hardware, o.calibration
    input_timeout, startup_timeout, reconnect = float(o.input_timeout), float(o.startup_timeout), float(o.reconnect)
    discovery_timeout = float(o.discovery_timeout) if o.discovery_timeout is not None else None
    discovery_server, secure = o.discovery_server or "", bool(o.secure)
    realtime = realtime or hardware is not None  # the robot runs on the wall clock
    clock_mode = "realtime" if realtime else "lockstep"
    remaps = _check_remaps(list(o.remaps), cfg.n_oscillators)
    literal = bool(respawn or subnet or discovery_server or secure)
    if nodes_per_process is None:  # the default layout (a given --nodes-per-process is not composed unless asked)
        nodes_per_process = default_nodes_per_process(cfg.n_oscillators, literal=literal)
        if compose is None:
            compose = default_compose(cfg.masses, realtime, literal)
    n_procs = -(-cfg.n_oscillators // nodes_per_process)
    if not subnet and not discovery_server and n_procs > LOCALHOST_MAX_SEGMENT_PROCESSES:
        nodes_per_process = -(-cfg.n_oscillators // LOCALHOST_MAX_SEGMENT_PROCESSES)
        print(f"caterpillar launch: {n_procs} segment processes exceed what localhost discovery reaches "
              f"({LOCALHOST_MAX_SEGMENT_PROCESSES}); hosting {nodes_per_process} segment nodes per process "
              f"(use --subnet for one process each)", file=sys.stderr)
    run_id = run_id or new_run_id()
    if secure:  # TLS over TCP: participants find each other through the run's Discovery Server
        discovery_server = discovery_server or "auto"
    params = node_parameters(cfg, clock_mode, input_timeout, startup_timeout=startup_timeout, run_id=run_id,
                             expect_state_subscribers=int(monitor), discovery_timeout=discovery_timeout)
    plant = params[f"{NAMESPACE}/plant"]["ros__parameters"]
    if record:
        plant["expect_observers"] = 1
    if hardware is not None:
        if cfg.plant != "chain":
            raise LaunchError(f"--hardware drives the robot itself, not a simulated body: drop plant = {cfg.plant}")
        if cfg.masses != 5:
            raise LaunchError(f"--hardware drives the 4-segment robot: use a robot config (masses = 5), "
                              f"not masses = {cfg.masses}")
        plant.update({"backend": "serial", "port": str(hardware), "calibration": str(calibration or ""),
                      "reconnect_timeout": float(reconnect), "link_timeout": float(o.link_timeout)})
        for k in range(cfg.n_oscillators):  # the segments hold on while the bridge reconnects
            seg = params[f"{NAMESPACE}/{segment_name(k)}"]["ros__parameters"]
            seg["input_timeout"] = max(input_timeout, float(reconnect) + 2.0)
    spec = RunSpec(run_id=run_id, domain=validate_domain(domain) if domain is not None else environment_domain(),
                   masses=cfg.masses, clock_mode=clock_mode, control_dt=cfg.control_dt,
                   duration=cfg.duration, parameters=params,
                   discovery=Discovery("SUBNET" if (subnet or discovery_server) else "LOCALHOST", discovery_server),
                   config=cfg.name, nodes_per_process=nodes_per_process, executor=executor,
                   input_timeout=input_timeout, startup_timeout=startup_timeout, respawn=respawn,
                   discovery_timeout=params[f"{NAMESPACE}/plant"]["ros__parameters"]["discovery_timeout"],
                   monitor=monitor, recorder=bool(record), record_dt=record_dt, remaps=remaps,
                   # runs that leave this host get the profile for lossy links (net/dds.py)
                   # (not over TCP, the secure mode: it repairs losses itself, and the faster heartbeats
                   # only add to the burst that stalls Fast DDS 2.14's TLS channel, net/tls.py)
                   heartbeat_ms=heartbeat_ms if heartbeat_ms is not None else
                   (20.0 if (subnet or discovery_server) and not secure else 0.0),
                   secure=secure, compose=bool(compose), feedback=cfg.feedback)
    if spec.compose and respawn:
        raise LaunchError("--compose with --respawn: a respawn restarts one segment's process, not the plant's")
    plant["expect_nodes"] = spec.node_names()
    return spec


def run(cfg: ModelConfig, *, domain: int | None = None, progress: bool = False, log_dir: str | None = None,
        record: str | None = None, foxglove: int | None = None, **options) -> dict[str, Any]:
    """Launch the whole graph on this host, wait for the end of the run, and return the summary
    (foxglove: also serve it to Foxglove on that port; `options`: RunOptions by name)."""
    spec = describe(cfg, domain=domain, record=record is not None, **options)
    if spec.domain < 0:  # no --domain: an isolated one, where nobody else is heard
        spec.domain = free_domain(discovery_range=spec.discovery.range)
    parts = all_parts(spec, record) + ([Part("foxglove", first=foxglove)] if foxglove is not None else [])
    return run_parts(spec, parts, log_dir=log_dir, progress=progress)


def _part_children(spec: RunSpec, parts: list[Part], run_dir: Path, params_file: Path,
                   server_env: dict[str, str] | None = None) -> list[Child]:
    ros = ["--ros-args", "-r", f"__ns:={NAMESPACE}", "--params-file", str(params_file)]
    py = sys.executable
    extra = spec.remaps
    children: list[Child] = []
    K = spec.n_oscillators

    def remaps_of(group: list[int]) -> list[str]:
        out = []
        for k in group:
            for rule in extra.get(segment_name(k), []) + segment_remaps(k, K):  # the first match wins
                out += ["-r", rule]
        return out

    # composed: the plant's process also hosts the first group of segments (when both are here)
    first = next((p for p in parts if p.kind == "segments" and p.first == 0), None)
    hosted = list(range(0, min(first.last + 1, spec.nodes_per_process))) if (
        spec.compose and first is not None and any(p.kind == "plant" for p in parts)) else []
    for part in parts:
        if part.kind == "plant":
            plant_remaps = [arg for rule in extra.get("plant", []) for arg in ("-r", rule)]
            if hosted:
                cmd = [py, "-m", "caterpillar_bringup.run.container", "--plant", "--index", ",".join(map(str, hosted)),
                       "--executor", spec.executor] + ros + plant_remaps + remaps_of(hosted)
            else:
                cmd = [py, "-m", "plant_sim.node", "--executor", spec.executor] + ros + plant_remaps
            children.insert(0, Child("plant", cmd, run_dir / "plant.log", indices=tuple(hosted)))
        elif part.kind == "recorder":
            children.append(Child("recorder", [py, "-m", "caterpillar_bringup.bag.recorder", str(part.path),
                                               "--ros-args", "-r", f"__ns:={NAMESPACE}",
                                               "-p", f"use_sim_time:={str(not spec.realtime).lower()}"],
                                  run_dir / "recorder.log"))
        elif part.kind == "foxglove":  # the Foxglove bridge (live/foxglove.py): one more child
            from ..live.process import bridge_command

            children.append(Child("foxglove", bridge_command(part.first) + ["--ros-args", "-r", f"__ns:={NAMESPACE}"],
                                  run_dir / "foxglove.log"))
            print(f"caterpillar launch: Foxglove on ws://127.0.0.1:{part.first} (Open connection > Foxglove "
                  f"WebSocket; log {run_dir / 'foxglove.log'})", file=sys.stderr)
        elif part.kind == "discovery-server":
            host, _, port = spec.discovery.server.rpartition(":")
            if not host:
                raise LaunchError("--part discovery-server needs the run's discovery.server HOST:PORT "
                                  "(caterpillar launch --discovery-server HOST:PORT)")
            if server_env is not None:  # secure: TLS over TCP, from its profile
                cmd = secure_discovery_server_command()
            else:
                cmd = discovery_server_command(host, int(port))
            children.append(Child("discovery-server", cmd, run_dir / "discovery_server.log", env=server_env))
        elif part.kind == "segments":
            for start in range(part.first, part.last + 1, spec.nodes_per_process):
                group = [k for k in range(start, min(part.last + 1, start + spec.nodes_per_process)) if k not in hosted]
                if not group:
                    continue
                remaps = remaps_of(group)
                name = segment_name(group[0]) if len(group) == 1 else f"segments {group[0]}-{group[-1]}"
                children.append(Child(name, [py, "-m", "segment_controller.node", "--executor", spec.executor,
                                             "--index", ",".join(map(str, group))] + ros + remaps,
                                      run_dir / f"{name.replace(' ', '_')}.log", indices=tuple(group)))
    return children


def discovery_server_command(host: str, port: int) -> list[str]:
    """The command line of the Fast DDS Discovery Server (server id 0) listening on `host`:`port`; LaunchError when it
    is not installed next to this Python."""
    exe = Path(sys.executable).with_name("fast-discovery-server")
    if not exe.exists():
        raise LaunchError(f"{exe} not found: the Fast DDS Discovery Server comes with the ROS 2 wheels "
                          f"(make setup)")
    return [str(exe), "-i", "0", "-l", host, "-p", str(port)]


def secure_discovery_server_command() -> list[str]:
    """The run's Discovery Server over TLS: its locator, port and certificate are in the profile
    its environment names (FASTRTPS_DEFAULT_PROFILES_FILE, server_process=True; net/secure_server.py)."""
    return [sys.executable, "-m", "caterpillar_bringup.net.secure_server"]


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on `host` now (the system picks it)."""
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def run_parts(spec: RunSpec, parts: list[Part], *, log_dir: str | None = None, progress: bool = False,
              stop: threading.Event | None = None, on_monitor=None, identity=None) -> dict[str, Any]:
    """Start this host's share of a run, supervise it until the run ends, and return the
    summary (with the monitor part) or what this host did.

    `stop` (an Event) ends the run early: the summary is of the ticks so far, with
    "stopped": true. `on_monitor(monitor)` is called once the monitor follows the run.
    `identity` (net/tls.py): this host's certificate, for a secure run. The run's processes
    get the run's environment (domain, discovery, TLS, DDS profile); this process's own
    environment is left as it is (the monitor makes its participant with the run's)."""
    _check_parts(spec, parts, identity)
    run_dir, params_file = _run_dir(spec, log_dir)
    env, server_env = _run_environment(spec, run_dir, identity)
    if not env.get("CATERPILLAR_HOST"):  # a simulated host's share: its run cleaned once for all its hosts
        clean_shared_memory()
    kinds = {p.kind for p in parts}
    has_plant, has_monitor = "plant" in kinds, "monitor" in kinds
    every = max(1, round(spec.record_dt / spec.control_dt))
    name = "monitor" if has_monitor else "launcher_" + "_".join(p.slug for p in parts)[:60]
    monitor = Monitor(spec.domain, every, spec.masses, spec.run_id, name=name,
                      follow_state=has_monitor or spec.respawn, announce=has_monitor, environ=env)
    children = _part_children(spec, parts, run_dir, params_file, server_env)
    main_thread = threading.current_thread() is threading.main_thread()
    old_handler = signal.getsignal(signal.SIGTERM) if main_thread else None
    if main_thread:
        signal.signal(signal.SIGTERM, sigterm_as_interrupt)
    bar = None
    try:
        monitor.start()
        if on_monitor is not None:
            on_monitor(monitor)
        t_launch = time.monotonic()
        for ch in children:
            ch.start(env)
        if progress and has_monitor:
            from tqdm import tqdm

            bar = tqdm(total=spec.n_ticks, unit="tick", desc="launch", leave=False)
        # listed for this host's tools; not a simulated host's share (its domain is inside a namespace)
        listed = contextlib.nullcontext() if env.get("CATERPILLAR_HOST") else registry.registered(
            spec.run_id, spec.domain, spec.config, [str(p) for p in parts])
        with listed:
            stopped = _supervise(spec, children, monitor, env, run_dir, has_plant, t_launch, stop, bar)
        report: dict[str, Any] = {"run_id": spec.run_id, "domain_id": spec.domain, "log_dir": str(run_dir),
                                  "parts": [str(p) for p in parts]}
        if not has_monitor:
            report["state"] = "stopped" if stopped else "complete"
            return report
        return {**_summarize(spec, parts, children, monitor, t_launch, stopped), **report}
    finally:
        if bar is not None:
            bar.close()
        # the Discovery Server after every participant of this host, the monitor's too: a server
        # stopped under its clients waited for them in its own shutdown, over TLS until killed
        grace = SECURE_STOP_GRACE_S if spec.secure else STOP_GRACE_S
        servers = [c for c in children if c.name == "discovery-server"]
        _stop([c for c in children if c not in servers], grace)
        monitor.stop()
        _stop(servers, grace)
        if main_thread:
            signal.signal(signal.SIGTERM, old_handler)


def _check_parts(spec: RunSpec, parts: list[Part], identity) -> None:
    """Refuse a share of a run that cannot start: no part, or a secure run without a certificate."""
    if not parts:
        raise LaunchError("no part to run")
    if spec.secure and identity is None:
        raise LaunchError(f"run {spec.run_id} is secure: give --secure DIR (the run's authority and this "
                          f"host's certificate, from caterpillar certs)")
    if identity is not None and not spec.secure:
        raise LaunchError(f"run {spec.run_id} is not secure: --secure is for runs described with it")


def _run_dir(spec: RunSpec, log_dir: str | None) -> tuple[Path, Path]:
    """The run's folder (the nodes' logs, params.yaml, run.yaml) and its parameters file."""
    run_dir = Path(log_dir) if log_dir else Path(tempfile.mkdtemp(prefix="caterpillar-run-"))
    run_dir.mkdir(parents=True, exist_ok=True)
    params_file = run_dir / "params.yaml"
    params_file.write_text(yaml.safe_dump(spec.parameters, sort_keys=False))
    if not (run_dir / "run.yaml").exists():
        spec.write(run_dir / "run.yaml")
    return run_dir, params_file


def _run_environment(spec: RunSpec, run_dir: Path, identity) -> tuple[dict[str, str], dict[str, str] | None]:
    """The environment of the run's processes (and of this process's monitor) and, for a secure
    run, of its Discovery Server: this process's environment with the run's domain, discovery,
    DDS profile and TLS settings. Nothing is written to os.environ."""
    env = dict(os.environ)
    env.update(spec.discovery.environment(super_client=True))
    env["ROS_DOMAIN_ID"] = str(spec.domain)
    env.setdefault("ROS_LOG_DIR", str(run_dir))
    env["PYTHONUNBUFFERED"] = "1"
    # a node's own bound on its shutdown, a second under the launcher's wait for it (runtime.bound_shutdown)
    env["CATERPILLAR_SHUTDOWN_S"] = f"{(SECURE_STOP_GRACE_S if spec.secure else STOP_GRACE_S) - 1.0:g}"
    if spec.heartbeat_ms > 0 and not spec.secure and "FASTRTPS_DEFAULT_PROFILES_FILE" not in os.environ:
        # a user's own profile wins; a secure run's profile has these settings too
        from ..net.dds import write_profile

        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(write_profile(run_dir, spec.heartbeat_ms))
    if not spec.secure:
        return env, None
    from ..net import tls  # TLS over TCP only (net/tls.py)

    files = identity.write(run_dir, spec.discovery.server, spec.heartbeat_ms)
    if (warning := tls.socket_buffer_warning()) is not None:
        print(f"caterpillar launch: warning: {warning}", file=sys.stderr)
    return tls.apply(env, files), tls.apply(env, files, server_process=True)


def _supervise(spec: RunSpec, children: list[Child], monitor: "Monitor", env: dict[str, str], run_dir: Path,
               has_plant: bool, t_launch: float, stop: threading.Event | None, bar) -> bool:
    """Watch the run's processes until the run ends (the plant done, or its status "complete" on a
    host without it); respawn a segment process that died (with --respawn), else stop the run
    with the first cause. True if `stop` ended it early."""
    where = f" on {env.get('CATERPILLAR_HOST') or socket.gethostname()}" if not has_plant else ""
    t_wall0 = None
    # the plant is a managed node: configured at once, activated when every node of the run is there
    manager = PlantLifecycle(monitor, f"{NAMESPACE}/plant", spec.node_names(), spec.discovery_timeout,
                             t_launch) if has_plant else None
    while True:
        if stop is not None and stop.is_set():
            return True
        if has_plant:
            if manager.state != "active":
                manager.step()
            plant = children[0]
            code = plant.proc.poll()
            if code is not None:
                if code == 0 or completed_then_held(plant, code, monitor):
                    return False
                if not _respawns_plant(spec, plant, code, monitor):
                    raise _root_cause(children)
                plant.restarts += 1
                last = monitor.last
                print(f"caterpillar launch: the plant exited with status {code}; respawning it from tick {last.tick}",
                      file=sys.stderr)
                plant.start(respawn_env(spec, env, run_dir, plant), extra=_resume_args(plant, last, run_dir, plant=True))
                manager.restart(time.monotonic())
        elif monitor.plant_state == "complete":
            return False
        else:
            _check_plant_alive(monitor, spec, t_launch)
        for ch in children:
            if ch.name == "plant":
                continue
            c = ch.proc.poll()
            if c is None:
                continue
            if spec.respawn and ch.indices and ch.restarts < 5 and c != 2 and monitor.last is not None:
                ch.restarts += 1
                print(f"caterpillar launch: {ch.name}{where} exited with status {c}; respawning", file=sys.stderr)
                ch.start(respawn_env(spec, env, run_dir, ch), extra=_resume_args(ch, monitor.last, run_dir))
                continue
            raise _root_cause(children, where=where)
        if bar is not None and monitor.last_tick >= 0:
            if t_wall0 is None:
                t_wall0 = time.monotonic()
            bar.n = monitor.last_tick
            sim_t = monitor.last_tick * spec.control_dt
            wall = max(1e-9, time.monotonic() - t_wall0)
            bar.set_postfix_str(f"t={sim_t:.1f}s rtf={sim_t / wall:.1f}", refresh=True)
        time.sleep(0.05)


def _summarize(spec: RunSpec, parts: list[Part], children: list[Child], monitor: "Monitor", t_launch: float,
               stopped: bool) -> dict[str, Any]:
    """The run's summary once the plant finished: waits for its last state and status to reach
    the monitor (real time: the plant stops on the wall clock, so the tick count is what it managed)."""
    deadline = time.monotonic() + 5.0
    n_ticks = spec.n_ticks
    stopped_part = {}
    if stopped:
        if monitor.last is None:
            raise RunFailed("stopped before the first body state", tick=monitor.last_tick)
        n_ticks = max(monitor.last_tick, 0)
        stopped_part = {"stopped": True}
    elif spec.realtime:
        while monitor.plant_state != "complete" and time.monotonic() < deadline:
            time.sleep(0.02)
        n_ticks = max(monitor.last_tick, 1)
    while monitor.last_tick < n_ticks and time.monotonic() < deadline:
        time.sleep(0.02)
    if monitor.last_tick < n_ticks or monitor.last is None:
        raise RunFailed(f"the monitor saw tick {monitor.last_tick} of {n_ticks}: the last body state was lost",
                        tick=monitor.last_tick)
    summary = monitor.summary(spec.control_dt)
    if monitor.foreign:
        print(f"caterpillar launch: warning: {monitor.foreign} body states of another run on domain "
              f"{spec.domain} were ignored", file=sys.stderr)
    deadline = time.monotonic() + 2.0  # the plant's last status (lockstep: sent at the end, with every tick)
    while (monitor.plant_tick < n_ticks or (spec.realtime and monitor.diagnostics is None)) \
            and time.monotonic() < deadline:
        time.sleep(0.05)
    if spec.realtime:
        summary["realtime"] = monitor.diagnostics
    summary["inputs"] = {"dropped": monitor.inputs, **{k: int(v) for k, v in monitor.plant_stats.items()
                                                       if k in ("refused_set_grip", "duplicated_topics")}}
    summary["timing"] = _timing(spec, parts, children, monitor, t_launch, n_ticks)
    recorders = [p for p in parts if p.kind == "recorder"]
    if recorders:
        summary["recording"] = str(recorders[0].path)
    return {**summary, **stopped_part}


def _timing(spec: RunSpec, parts: list[Part], children: list[Child], monitor: "Monitor", t_launch: float,
            n_ticks: int) -> dict[str, Any]:
    """How long the run took: the plant's own clock of its whole loop when it reported every tick
    (the monitor may hear states late: a reader matched after the run began gets the history in
    one burst), else the monitor's first and last body state."""
    span = monitor.last_wall - monitor.first_wall
    startup = monitor.first_wall - t_launch
    ps = monitor.plant_stats
    plant_clock = ps.get("loop_s", 0) > 0 and ps.get("ticks", -1) >= n_ticks and not spec.realtime
    if plant_clock:
        span = ps["loop_s"]
        if any(p.kind == "plant" for p in parts):  # the same host: one CLOCK_MONOTONIC
            startup = ps["loop_started_monotonic"] - t_launch
    return {"startup_s": startup, "run_wall_s": span, "clock": "plant" if plant_clock else "monitor",
            "ticks_per_s": n_ticks / span if span > 0 else float("nan"),
            "real_time_factor": spec.duration * (n_ticks / max(spec.n_ticks, 1)) / span if span > 0 else float("nan"),
            "nodes_per_process": spec.nodes_per_process,
            "segment_processes": sum(1 for ch in children if ch.indices and ch.name != "plant"),
            "composed": next((len(ch.indices) for ch in children if ch.name == "plant"), 0)}


def _check_plant_alive(monitor: "Monitor", spec: RunSpec, t_launch: float) -> None:
    """Hosts without the plant follow it by its once-a-second status; silence ends the run here."""
    now = time.monotonic()
    plant = f"{NAMESPACE}/plant"
    if monitor.plant_heard is None:
        if now - t_launch > spec.discovery_timeout:
            others = ", ".join(repr(r) for r in sorted(monitor.foreign_plants))
            hint = (f"; heard the plant of run {others} instead: an old or another run file?" if others
                    else f" (is its host up, on domain {spec.domain}?)")
            raise DiscoveryFailed(f"never heard the plant {plant} of run {spec.run_id!r} within "
                                  f"{spec.discovery_timeout:g} s" + hint, node=plant)
    elif now - monitor.plant_heard > spec.input_timeout:
        raise PlantLost(f"lost the plant {plant}: no word from it for {now - monitor.plant_heard:.1f} s "
                        f"(input timeout {spec.input_timeout:g} s; its host is down or cut off) "
                        f"at tick {monitor.plant_tick}", node=plant, tick=monitor.plant_tick)


# a plant that ended with one of these is not respawned: a bad parameter, a stall or a graph that never
# came together (the graph's, not the plant's), mixed inputs (another publisher)
PLANT_FINAL_STATUSES = (EXIT_USAGE, EXIT_TIMEOUT, EXIT_DISCOVERY, EXIT_MIXED)


def completed_then_held(plant: Child, code: int, monitor: "Monitor") -> bool:
    """A plant that completed its run (its status said so) and then went past its own bound on its
    shutdown (runtime.bound_shutdown: status 1, faulthandler's "Timeout (" with the stacks on its
    log): Fast DDS's teardown held the process after every message was out. The run is complete;
    the launcher says so in a warning, with the log that has the stacks."""
    if code != 1 or monitor.plant_state != "complete":
        return False
    try:
        tail = plant.log.read_text(errors="replace")[-20_000:]
    except OSError:
        return False
    if "Timeout (" not in tail.partition("shutting down")[2]:
        return False
    print(f"caterpillar launch: warning: the plant completed the run, then its shutdown went past its bound "
          f"(held in Fast DDS's teardown; the stacks are in {plant.log})", file=sys.stderr)
    return True


def respawn_env(spec: RunSpec, env: dict[str, str], run_dir: Path, child: Child) -> dict[str, str]:
    """The environment of a respawned process: the run's, with a DDS profile that gives its participant
    an id no process on this machine has used on the run's domain (net/dds.py: unused_participant_id).
    Fast DDS would give it the dead process's id, and so its shared-memory port, which the live writers
    still have mapped: a respawned plant once heard nothing for a minute, its graph never complete,
    while the others heard it (a known limitation of Fast DDS 2.14's shared-memory transport after a
    process is killed). Unchanged: a secure run (TCP only), a user's own FASTRTPS_DEFAULT_PROFILES_FILE,
    and a domain with no such id left."""
    if spec.secure or "FASTRTPS_DEFAULT_PROFILES_FILE" in os.environ:
        return env
    from ..net.dds import unused_participant_id, write_profile

    participant_id = unused_participant_id(int(env.get("ROS_DOMAIN_ID", spec.domain)))
    if participant_id is None:
        return env
    name = f"fastdds_respawn_{child.name.replace(' ', '_')}_{child.restarts}.xml"
    path = write_profile(run_dir, spec.heartbeat_ms, participant_id, name=name)
    return {**env, "FASTRTPS_DEFAULT_PROFILES_FILE": str(path)}


def _respawns_plant(spec: RunSpec, plant: Child, code: int, monitor: "Monitor") -> bool:
    """With --respawn, a plant that crashed, was killed or lost its board is started again (5 times at
    most) from the last body state the monitor has; not the body with weight (a body state does not
    hold its vertical motion), nor a plant that ended on a status of PLANT_FINAL_STATUSES."""
    backend = spec.parameters[f"{NAMESPACE}/plant"]["ros__parameters"].get("backend", "sim")
    return (spec.respawn and plant.restarts < 5 and code not in PLANT_FINAL_STATUSES and backend != "mujoco"
            and monitor.last is not None)


def _resume_args(ch: Child, last_state, run_dir: Path, plant: bool = False) -> list[str]:
    """Where a respawned segment picks up: its phase in the newest body state the
    monitor has (the plant's record of every phase); the inputs of the ticks since
    are still in the live publishers' transient-local history. A respawned plant
    (`plant`) goes on from that body state (plant_sim.settings.ResumeState)."""
    values = {f"{NAMESPACE}/{segment_name(k)}": {"ros__parameters": {
        "initial_phase": float(last_state.phase[k]), "initial_tick": int(last_state.tick)}} for k in ch.indices}
    stem = run_dir / f"resume_{ch.name.replace(' ', '_')}_{ch.restarts}"
    if plant:
        from plant_sim.settings import ResumeState

        ResumeState(tick=int(last_state.tick), position=tuple(last_state.position), velocity=tuple(last_state.velocity),
                    phase=tuple(last_state.phase), resting_length=tuple(last_state.resting_length)).save(
            f"{stem}_state.yaml")
        values[f"{NAMESPACE}/plant"] = {"ros__parameters": {"resume_state": f"{stem}_state.yaml"}}
    path = Path(f"{stem}.yaml")
    path.write_text(yaml.safe_dump(values))
    return ["--params-file", str(path)]


def _root_cause(children: list[Child], grace: float = 1.0, where: str = "") -> RunFailed:
    """The failure to report when nodes die: in lockstep one stuck node stalls its
    neighbours too, so after a short grace the report is the failed node stuck at
    the earliest tick (the one whose input really was missing), else the first."""
    time.sleep(grace)
    failed = [(ch, ch.proc.poll()) for ch in children if ch.proc is not None and ch.proc.poll() not in (None, 0)]
    if not failed:
        return RunFailed("a node failed without an exit status")

    def tick(item):
        m = re.search(r"for tick (\d+)", item[0].reason())
        return int(m.group(1)) if m else sys.maxsize

    ch, code = min(failed, key=tick)
    host = where.removeprefix(" on ") or None
    reason = ch.reason()
    if len(ch.indices) > 1 or (ch.name == "plant" and ch.indices):  # a process of several nodes: the one that failed names itself
        m = re.search(rf"({re.escape(NAMESPACE)}/(?:segment_\d+|plant)): ", reason)
        return failure(f"process {ch.name} exited with status {code}: {reason}{where}",
                       node=m.group(1) if m else None, status=code, host=host)
    node = f"{NAMESPACE}/{ch.name}"
    return failure(f"node {node} exited with status {code}: {reason}{where}", node=node, status=code, host=host)


def sigterm_as_interrupt(signum, frame) -> None:
    """The SIGTERM handler of a run: raise KeyboardInterrupt, so that SIGTERM stops it as Ctrl-C does."""
    raise KeyboardInterrupt()


STOP_GRACE_S = 5.0  # from SIGINT to SIGTERM: a node stops in about a second
# over TLS a participant whose peer vanished mid-handshake waits that handshake out first: 0.4-1.3 s
# in 15 of 16 secure stops here, 5.7 s in one
SECURE_STOP_GRACE_S = 10.0


def _stop(children: list[Child], grace: float = STOP_GRACE_S) -> None:
    """SIGINT every child, then (after `grace` seconds) SIGTERM, then SIGKILL: nothing is left running.
    The recorder goes after the others, once nothing else can publish. A child that did not end
    cleanly on SIGINT (a crash at shutdown, an error status, a stop that needed SIGTERM or
    SIGKILL) is named in a warning: its log has the rest."""
    recorders = [c for c in children if c.name == "recorder"]
    unclean = _stop_procs([c for c in children if c.name != "recorder"], grace)
    time.sleep(0.3 if recorders else 0.0)
    unclean += _stop_procs(recorders, grace)
    for ch, how in unclean:
        print(f"caterpillar launch: warning: {ch.name} {how} (its log: {ch.log})", file=sys.stderr)


def _ending(code: int | None, sent, grace: float) -> str | None:
    """How a stopped child ended, if not cleanly (None): after SIGINT alone a node exits with 0."""
    if sent is not None:
        return f"did not stop within {grace:g} s of SIGINT, and was stopped with {sent.name}"
    if code is None or code == 0:
        return None
    if code < 0:
        return f"ended on signal {-code} ({signal.Signals(-code).name}) as it stopped"
    return f"ended with status {code} as it stopped"


def _stop_procs(children: list[Child], grace: float = STOP_GRACE_S) -> list[tuple[Child, str]]:
    """Stop the live ones of `children`; those that did not end cleanly, with how they ended."""
    live = [c for c in children if c.proc is not None and c.proc.poll() is None]
    sent: dict[int, signal.Signals] = {}
    for c in live:
        c.proc.send_signal(signal.SIGINT)
    for sig, wait in ((None, grace), (signal.SIGTERM, 2.0), (signal.SIGKILL, 2.0)):
        if sig is not None:
            for c in live:
                if c.proc.poll() is None:
                    c.proc.send_signal(sig)
                    sent[id(c)] = sig
        deadline = time.monotonic() + wait
        for c in live:
            try:
                c.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
        if all(c.proc.poll() is not None for c in live):
            break
    return [(c, how) for c in live if (how := _ending(c.proc.poll(), sent.get(id(c)), grace)) is not None]
