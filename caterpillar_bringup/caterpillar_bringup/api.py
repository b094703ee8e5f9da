"""The launcher as a Python API: a script describes a run, starts it without blocking,
follows the body, steers it, stops it, and gets the summary `caterpillar launch --json`
prints. `caterpillar launch` is a thin user of this module.

    from caterpillar_bringup.api import Run

    with Run("model_ii", masses=12, duration=60) as run:
        for s in run.follow(every=5.0):
            print(f"t = {s.time:5.1f} s  distance {s.distance_cm:6.3f} cm")
    print(run.summary()["gait"])

The options (`masses=12`, `realtime=True`, ...) are `caterpillar launch`'s flags by
name (run/options.py, RunOptions). A run is a context manager: leaving the block (normally,
by an exception or by Ctrl-C) stops every process it started. Every error is a
CaterpillarError carrying what the command prints:

    OptionError                  a bad run option (named as a flag and a keyword)
    LaunchError                  the run cannot start, or failed:
      RunFailed                  a started run failed (.node, .host, .topic, .tick)
        NodeFailed               a node exited with an error or was killed (.status)
          InputMissing           a node waited too long for an input (.topic, .tick)
        DiscoveryFailed          the run's nodes never found each other
        PlantLost                a host lost the plant
      Refused                    a parameter or grip change refused by the node (.reason)
    ConfigError, ParameterError  a bad model parameter (before anything starts)
    RunFileError                 a bad run file or part
"""

from __future__ import annotations

import os
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Iterator, Mapping, Sequence

import numpy as np

from segment_controller.errors import CaterpillarError, ParameterError

from .run import launch as _launch, options as _options
from .run.errors import DiscoveryFailed, InputMissing, LaunchError, NodeFailed, OptionError, PlantLost, RunFailed
from .run.options import RunOptions
from .run.runfile import NAMESPACE, Part, RunFileError, RunSpec, all_parts, parse_part
from .science import config as _config
from .science.config import ConfigError

__all__ = ["Run", "RunOptions", "BodySample", "CaterpillarError", "OptionError", "LaunchError", "RunFailed",
           "NodeFailed", "InputMissing", "DiscoveryFailed", "PlantLost", "Refused", "RunFileError", "ConfigError",
           "ParameterError"]


class Refused(LaunchError):
    """A node refused a change (a parameter, a grip); `reason` is what it answered."""

    def __init__(self, message: str, reason: str) -> None:
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class BodySample:
    """The body at one control tick, as the plant published it."""

    tick: int
    time: float  # simulated (lockstep) or run time (real time), s
    positions: np.ndarray  # (N,) cm
    phases: np.ndarray  # (N-1,) rad
    distance_cm: float  # centre of mass, since tick 0

    @property
    def phase_lag_rad(self) -> float:
        """The rear-to-front phase lag at this tick (the sum of the wrapped pair lags)."""
        from .science.analysis import pair_lags

        return float(pair_lags(self.phases[None, :]).sum())


def _poll(event: threading.Event, timeout: float | None, period: float = 0.05) -> bool:
    """Wait until `event` is set (True) or `timeout` seconds pass (False), by is_set and sleep: the
    caller's thread is the one Ctrl-C interrupts, and a sleep holds no lock there that the run's
    thread, setting the event as it ends, would need (Event.wait runs threading.Condition's Python
    code with the event's lock held)."""
    return _poll_until(event.is_set, timeout, period)


def _poll_until(predicate, timeout: float | None, period: float = 0.05) -> bool:
    """Wait until `predicate()` is true (True) or `timeout` seconds pass (False), by sleeping between looks."""
    deadline = None if timeout is None else time.monotonic() + timeout
    while not predicate():
        if deadline is not None and time.monotonic() > deadline:
            return False
        time.sleep(period)
    return True


class Run:
    """One run of the node graph: the plant and N - 1 segment nodes (or this host's parts of it).

    Describe it with a model config (a name such as "model_ii", a YAML path or a
    `ModelConfig`) and options, or load a run file (`Run.from_run_file`). Nothing starts
    until `start()` (or entering the `with` block)."""

    def __init__(self, config: str | Path | _config.ModelConfig = "model_ii", *,
                 options: RunOptions | None = None, segment_params: Mapping[int, Mapping[str, Any]] | None = None,
                 parts: Sequence[str | Part] | None = None, run_file: str | Path | None = None,
                 log_dir: str | Path | None = None, progress: bool = False, **option_values) -> None:
        """`option_values`: the run's options by name, as RunOptions has them (run/options.py, the
        same as `caterpillar launch`'s flags: `masses` (N masses: N - 1 segment nodes), `duration`, `seed`, `set` (model
        parameters for every node, as `--set NAME=VALUE`), `realtime`, `domain`, `record` (a
        .mcap path), `remaps`, `respawn`, `hosts` and `loss`, `foxglove` (a port), `secure`
        (a folder from `caterpillar certs`) and `tls_name`, the timeouts, ...); or `options`,
        a RunOptions. `segment_params`: per-segment overrides, e.g. {3: {"sigma": 0.5}};
        `parts`: this host's share (default all); `run_file`: written at start (then the other
        hosts take it); `log_dir`: the nodes' logs (default a temporary folder). With `hosts`
        the run is on that many hosts simulated here (network namespaces, root). With
        `secure` every participant talks TLS with the run's authority (net/tls.py): Fast DDS
        reads its transports once per process, so start a secure run before anything else in
        the process uses ROS. A bad option raises OptionError naming it."""
        values = {n: getattr(options, n) for n in _options.names()} if options is not None else {}
        if options is None or config != "model_ii":  # a config given here wins over the options'
            values["config"] = config
        o = _options.from_keywords(**{**values, **option_values})
        if o.hosts is not None and (parts or run_file is not None):
            raise LaunchError("hosts places every part itself: no parts or run file with it")
        if isinstance(o.config, _config.ModelConfig):
            cfg = _config.from_mapping(o.model_overrides(), base=o.config)
        else:
            cfg = _config.load(str(o.config), o.model_overrides())
        spec = _launch.describe(cfg, o.with_values(subnet=o.subnet or run_file is not None or o.hosts is not None),
                                record=o.record is not None)
        for k, values in (segment_params or {}).items():
            _override_segment(spec, cfg, int(k), values)
        self.options = o
        self._init(spec, parts, o.record, log_dir, progress, cfg.name, o.foxglove)
        self._run_file = Path(run_file) if run_file is not None else None
        self._hosts, self._loss = o.hosts, o.loss
        self._secure = _identity(o.secure, o.tls_name, o.hosts)

    @classmethod
    def from_run_file(cls, path: str | Path, parts: Sequence[str | Part] | None = None, *,
                      log_dir: str | Path | None = None, progress: bool = False,
                      foxglove: int | None = None, secure: str | Path | None = None,
                      tls_name: str | None = None) -> "Run":
        """This host's `parts` of the run a run file describes (all parts by default);
        `secure`/`tls_name`: this host's certificate, for a run described as secure."""
        self = cls.__new__(cls)
        spec = RunSpec.load(path)
        if spec.secure and secure is None:
            raise LaunchError(f"{path} describes a secure run: give --secure DIR (the run's authority and this "
                              f"host's certificate)")
        if secure is not None and not spec.secure:
            raise LaunchError(f"{path} describes a run that is not secure: drop --secure (or describe a new run "
                              f"with it)")
        self._init(spec, parts, None, log_dir, progress, spec.config, foxglove)
        self._run_file = None
        self._hosts, self._loss = None, 0.0
        self._secure = _identity(secure, tls_name, None)
        return self

    def _init(self, spec: RunSpec, parts, record, log_dir, progress, name: str, foxglove: int | None = None) -> None:
        self.spec = spec
        self.config_name = name
        self._record = str(record) if record is not None else None
        self._parts_given = [p if isinstance(p, Part) else parse_part(p, spec.n_oscillators) for p in parts or []]
        self._foxglove = [Part("foxglove", first=foxglove)] if foxglove is not None else []
        self._log_dir = str(log_dir) if log_dir is not None else None
        self._progress = progress
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._monitor = None
        self._monitor_ready = threading.Event()
        # set when the run's thread is done. Polled (is_set and sleep, see `_poll`) instead of
        # Thread.join: a join that KeyboardInterrupt interrupts can make the next join return at
        # once on CPython 3.11 (gh-90882), and the process would then exit under the run's clean-up.
        self._done = threading.Event()
        self._result: dict[str, Any] | None = None
        self._error: BaseException | None = None
        self._steer = None
        self._server_part: list[Part] = []

    # ------------------------------------------------------------------ lifecycle
    @property
    def parts(self) -> list[Part]:
        """The parts this process runs: the run's Discovery Server when it starts with the run, the given parts (every
        part of the run by default), and the Foxglove bridge when a port was given."""
        return self._server_part + (self._parts_given or all_parts(self.spec, self._record)) + self._foxglove

    @property
    def run_id(self) -> str:
        """The run's id, as its description (the run file) has it."""
        return self.spec.run_id

    @property
    def domain(self) -> int:
        """The ROS domain (picked at `start()` when none was given)."""
        return self.spec.domain

    def start(self) -> "Run":
        """Start every process of this host's parts and return at once."""
        if self._thread is not None:
            raise LaunchError("this run was started already: make a new Run")
        if self._hosts is not None:
            from .net.hosts import SimulatedHosts

            SimulatedHosts(self._hosts, self._loss)  # bad values and a missing root or tool: refused here
        else:
            if self.spec.discovery.server == "auto" and self._parts_given:
                raise LaunchError("a run split into parts needs --discovery-server HOST:PORT, an address every "
                                  "host reaches (auto serves this host only; with --part discovery-server on it)")
            if self.spec.discovery.server == "auto":  # on this host, started with the run
                self.spec.discovery.server = f"127.0.0.1:{_launch.free_tcp_port()}"
                if not self._parts_given:
                    self._server_part = [Part("discovery-server")]
            if self.spec.domain < 0 and self.spec.secure:  # no probe: it would fix this process's transports
                self.spec.domain = _launch.pick_domain()
            elif self.spec.domain < 0:
                self.spec.domain = _launch.free_domain(discovery_range=self.spec.discovery.range)
        if self._run_file is not None:
            if self._run_file.exists():
                raise RunFileError(f"{self._run_file} exists: use Run.from_run_file to take it, or remove it")
            self.spec.write(self._run_file)
        self._thread = threading.Thread(target=self._main, name=f"run {self.run_id}", daemon=True)
        self._thread.start()
        return self

    def _main(self) -> None:
        try:
            if self._hosts is not None:
                from .run.hosts import run_on_simulated_hosts

                self._result = run_on_simulated_hosts(self.spec, self._hosts, loss=self._loss, record=self._record,
                                                      log_dir=self._log_dir, progress=self._progress,
                                                      stop=self._stop, secure=self._secure)
            else:
                self._result = _launch.run_parts(self.spec, self.parts, log_dir=self._log_dir,
                                                 progress=self._progress, stop=self._stop,
                                                 on_monitor=self._on_monitor, identity=self._secure)
        except BaseException as exc:  # re-raised in the caller's thread by wait()
            self._error = exc
        finally:
            self._monitor_ready.set()
            self._done.set()

    def _on_monitor(self, monitor) -> None:
        self._monitor = monitor
        self._monitor_ready.set()

    @property
    def running(self) -> bool:
        """Whether the run has started and its thread has not finished yet."""
        return self._thread is not None and not self._done.is_set()

    def _wait_done(self, timeout: float | None) -> bool:
        return _poll(self._done, timeout)

    def stop(self) -> None:
        """End the run early (the summary is of the ticks so far, with "stopped": true)."""
        self._stop.set()

    def wait(self, timeout: float | None = None) -> dict[str, Any]:
        """Wait for the end of the run; return the summary, or raise what failed it."""
        if self._thread is None:
            raise LaunchError("the run was not started: call start() first")
        if not self._wait_done(timeout):
            raise TimeoutError(f"run {self.run_id} still running after {timeout} s")
        if self._error is not None:
            raise self._error
        assert self._result is not None
        return {"config": self.config_name, "feedback": self.spec.feedback or None, **self._result}

    def summary(self) -> dict[str, Any]:
        """The summary of a finished run (what `caterpillar launch --json` prints)."""
        return self.wait()

    def __enter__(self) -> "Run":
        return self.start()

    def __exit__(self, exc_type, exc, tb) -> None:
        self.stop()
        if self._thread is not None:
            self._wait_done(None)  # every process stopped, every namespace removed
        if self._steer is not None:
            self._steer.close()
            self._steer = None
        if exc_type is None and self._error is not None:
            raise self._error

    # ------------------------------------------------------------------ following
    def follow(self, every: float | None = None, timeout: float | None = None) -> Iterator[BodySample]:
        """Body samples as the run goes, at most one per `every` seconds of run time
        (default: every tick the monitor keeps), until the run ends; then it re-raises
        what failed the run, if anything. Needs the monitor part on this host."""
        monitor = self._wait_monitor(timeout)
        dt = self.spec.control_dt
        step = max(1, round(every / dt)) if every else 1
        next_tick, x0 = 0, None
        while True:
            kept = monitor.samples.get(next_tick) if next_tick % monitor.every == 0 else None
            last = monitor.last
            if kept is not None:  # the monitor keeps every `record_dt`: exact ticks
                tick, x, theta = next_tick, kept[0], kept[1]
            elif last is not None and last.tick >= next_tick and (
                    next_tick % monitor.every or last.tick > next_tick + 2 * monitor.every or not self.running):
                tick, x, theta = int(last.tick), np.array(last.position), np.array(last.phase)
            elif not self.running and (last is None or last.tick < next_tick):
                if self._error is not None:
                    raise self._error
                return
            else:
                time.sleep(min(0.02, dt))
                continue
            if x0 is None:
                first = monitor.samples.get(0)
                x0 = float(np.mean(first[0])) if first is not None else float(np.mean(x))
            yield BodySample(tick, tick * dt, np.asarray(x), np.asarray(theta), float(np.mean(x)) - x0)
            next_tick = (tick // step + 1) * step

    @property
    def tick(self) -> int:
        """The newest tick of the body this process has heard (-1 before the first); in lockstep the
        graph runs as fast as it can, so it is ahead of what `follow` has yielded so far."""
        return self._monitor.last_tick if self._monitor is not None else -1

    def _wait_monitor(self, timeout: float | None):
        if self._thread is None:
            raise LaunchError("the run was not started: call start() first")
        if self._hosts is not None or not any(p.kind == "monitor" for p in self.parts):
            raise LaunchError("follow() needs the monitor part in this process (not with hosts)")
        _poll(self._monitor_ready, timeout)
        if self._monitor is None:
            if self._error is not None:
                raise self._error
            raise TimeoutError(f"run {self.run_id}: the monitor did not start within {timeout} s")
        return self._monitor

    # ------------------------------------------------------------------ steering
    def set_parameters(self, node: str | int | Iterable[str | int], timeout: float = 20.0, **values: Any) -> None:
        """Set live parameters of a node: a segment index or name (`omega`, `epsilon`,
        `sigma`, `bump_phase`) or "plant" (`alpha`); or of several at once (e.g. `range(11)`:
        the calls go out together, so that a fast lockstep run does not run on between them).
        Raises Refused with the node's reason."""
        nodes = [node] if isinstance(node, (int, str)) else list(node)
        names = [f"{NAMESPACE}/" + (f"segment_{n}" if isinstance(n, int) else str(n)) for n in nodes]
        self._steering().set_parameters(names, values, timeout)

    def set_grip(self, mass: int, alpha: float, timeout: float = 20.0) -> float:
        """Change one mass's alpha while running (the plant's set_grip); return the previous value."""
        return self._steering().set_grip(int(mass), float(alpha), timeout)

    def deactivate_plant(self, timeout: float = 20.0) -> None:
        """The plant's deactivate transition, as `ros2 lifecycle set /caterpillar/plant deactivate`:
        its loop stops and the body is put at rest (a robot's motors at their rest angle); nothing of
        the body is published until `activate_plant`. Meanwhile a lockstep run's segments wait for
        their shear (their input timeout at most) and a real-time run's oscillate on the last one.
        Returns once the run's own plant says it is inactive; Refused if it cannot be."""
        self._steering().transition("deactivate", timeout)
        self._until_plant(("inactive",), "inactive", timeout)

    def activate_plant(self, timeout: float = 20.0) -> None:
        """The plant's activate transition: it drives the body again (a lockstep run goes on from the
        tick it stopped at, unchanged). Returns once the run's own plant says it is active."""
        self._steering().transition("activate", timeout)
        self._until_plant(("waiting", "running", "complete"), "active", timeout)

    def _until_plant(self, states: tuple[str, ...], what: str, timeout: float) -> None:
        """Until this run's plant (its status, by run id: a request reaches every plant of the domain) is in one of
        `states`."""
        monitor = self._wait_monitor(timeout)
        if not _poll_until(lambda: monitor.plant_state in states, timeout):
            raise LaunchError(f"{NAMESPACE}/plant of run {self.run_id} did not say it is {what} within {timeout:g} s "
                              f"(it says {monitor.plant_state or 'nothing'})")

    def _steering(self) -> "_Steering":
        if self._hosts is not None:
            raise LaunchError("steering a run on simulated hosts is not supported: its nodes are in namespaces")
        if not self.running:
            raise LaunchError(f"run {self.run_id} is not running")
        if self._steer is None:
            self._steer = _Steering(self.spec.domain, self._monitor.environ if self._monitor is not None else None)
        return self._steer


def _override_segment(spec: RunSpec, cfg: _config.ModelConfig, k: int, values: Mapping[str, Any]) -> None:
    """Per-segment parameters, validated as the node will validate them."""
    from segment_controller.oscillator import OscillatorParams

    key = f"{NAMESPACE}/segment_{k}"
    if key not in spec.parameters:
        raise LaunchError(f"invalid segment_params {{{k}: ...}}: this run has segments 0-{spec.n_oscillators - 1}")
    params = spec.parameters[key]["ros__parameters"]
    allowed = {"omega", "epsilon", "sigma", "L_bar", "A", "waveform", "initial_phase"}
    bad = set(values) - allowed
    if bad:
        raise LaunchError(f"invalid segment_params for segment {k}: {', '.join(sorted(bad))} "
                          f"(per-segment: {', '.join(sorted(allowed))})")
    merged = {**params, **{n: float(v) if n != "waveform" else v for n, v in values.items()}}
    OscillatorParams(**{n: merged[n] for n in ("omega", "epsilon", "sigma", "L_bar", "A", "waveform")})
    params.update({n: merged[n] for n in values})


class _Steering:
    """A node of this process on the run's domain, for parameters and services."""

    def __init__(self, domain: int, environ: Mapping[str, str] | None = None) -> None:
        from rclpy.executors import SingleThreadedExecutor

        from segment_controller.runtime import own_context

        self.ctx, self.node = own_context(domain, f"api_{os.getpid()}", namespace=NAMESPACE, environ=environ,
                                          start_parameter_services=False)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.lock = threading.Lock()
        self.clients: dict[str, Any] = {}  # parameter clients by node, kept: a new one is discovered anew

    def _until(self, predicate, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                raise LaunchError(f"{what}: no answer within {timeout:g} s")
            self.ex.spin_once(timeout_sec=0.05)

    def set_parameters(self, nodes: list[str], values: Mapping[str, Any], timeout: float) -> None:
        from rclpy.parameter import Parameter
        from rclpy.parameter_client import AsyncParameterClient

        with self.lock:
            clients = []
            for node in nodes:
                if node not in self.clients:
                    self.clients[node] = AsyncParameterClient(self.node, node)
                clients.append(self.clients[node])
            what = ", ".join(nodes)
            self._until(lambda: all(c.services_are_ready() for c in clients), timeout, f"parameters of {what}")
            params = [Parameter(k, value=float(v) if isinstance(v, int) and not isinstance(v, bool) else v)
                      for k, v in values.items()]
            futures = [c.set_parameters(params) for c in clients]
            self._until(lambda: all(f.done() for f in futures), timeout, f"set parameters of {what}")
            for node, fut in zip(nodes, futures):
                for p, r in zip(params, fut.result().results):
                    if not r.successful:
                        raise Refused(f"{node} refused {p.name} = {p.value!r}: {r.reason}", r.reason)

    def transition(self, label: str, timeout: float) -> None:
        """Ask the plant for lifecycle transition `label` (lifecycle_msgs ChangeState); Refused if it says no."""
        from lifecycle_msgs.srv import ChangeState

        name = f"{NAMESPACE}/plant/change_state"
        with self.lock:
            cli = self.node.create_client(ChangeState, name)
            self._until(cli.service_is_ready, timeout, name)
            request = ChangeState.Request()
            request.transition.label = label
            fut = cli.call_async(request)
            self._until(fut.done, timeout, name)
            self.node.destroy_client(cli)
            if not fut.result().success:
                raise Refused(f"{NAMESPACE}/plant refused the {label} transition (its log says why)", label)

    def set_grip(self, mass: int, alpha: float, timeout: float) -> float:
        from caterpillar_msgs.srv import SetGrip

        with self.lock:
            cli = self.node.create_client(SetGrip, f"{NAMESPACE}/set_grip")
            self._until(cli.service_is_ready, timeout, f"{NAMESPACE}/set_grip")
            fut = cli.call_async(SetGrip.Request(mass=mass, alpha=alpha))
            self._until(fut.done, timeout, f"{NAMESPACE}/set_grip")
            res = fut.result()
            self.node.destroy_client(cli)
            if not res.success:
                raise Refused(f"{NAMESPACE}/plant refused set_grip mass {mass} alpha {alpha:g}: {res.message}",
                              res.message)
            return float(res.previous_alpha)

    def close(self) -> None:
        from segment_controller.runtime import close_in_time

        if not close_in_time(self.node, self.ctx):
            print("caterpillar: warning: the steering node's ROS context did not shut down within 5 s; "
                  "leaving it", file=sys.stderr)


def _identity(secure, tls_name, hosts):
    """This host's checked certificate (net/tls.py); with simulated hosts, the folder
    (each host takes hostI), checked for every host now."""
    if secure is None:
        if tls_name is not None:
            raise LaunchError("--tls-name names a certificate of --secure DIR: give --secure too")
        return None
    from .net import tls

    if hosts is not None:
        if tls_name is not None:
            raise LaunchError("with --hosts every simulated host takes its own certificate (host0, host1, ...): "
                              "no --tls-name")
        for i in range(hosts):
            tls.identity(secure, f"host{i}")
        return Path(secure).resolve()
    return tls.identity(secure, tls_name)
