"""What several test files use: waiting for a log line, a probe node on a run's domain, a
lifecycle client (what `ros2 lifecycle` calls), and runs on simulated hosts (network
namespaces). The fixtures built on them are in conftest.py."""

from __future__ import annotations

import json
import os
import threading
import time
from pathlib import Path

import pytest

from caterpillar_bringup.net import hosts as nethosts, sysdeps
from caterpillar_bringup.run import hosts as runhosts, launch
from caterpillar_bringup.science import config


def wait_for_line(path: Path, needle: str, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and needle in path.read_text(errors="replace"):
            return
        time.sleep(0.05)
    raise AssertionError(f"{needle!r} never appeared in {path}")


class Probe:
    """An rclpy node in this process, on the run's domain."""

    def __init__(self, domain: int) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.rclpy = rclpy
        self.ctx = rclpy.Context()
        rclpy.init(args=[], context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("probe", context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)

    def spin_until(self, predicate, timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                raise AssertionError("probe: condition not met in time")
            self.ex.spin_once(timeout_sec=0.05)

    def wait_future(self, future, timeout: float = 20.0):
        self.spin_until(future.done, timeout)
        return future.result()

    def close(self) -> None:
        from segment_controller.runtime import close_in_time

        assert close_in_time(self.node, self.ctx, 20.0), "the probe's ROS context did not shut down in 20 s"


class LifecycleCli:
    """What `ros2 lifecycle` calls: get_state, get_available_transitions, change_state, and the
    transition_event topic, on node `node` through `probe`."""

    def __init__(self, probe, node: str = "/caterpillar/plant") -> None:
        from lifecycle_msgs.msg import TransitionEvent
        from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState

        self.probe, self.ChangeState = probe, ChangeState
        self.get = probe.node.create_client(GetState, f"{node}/get_state")
        self.transitions = probe.node.create_client(GetAvailableTransitions, f"{node}/get_available_transitions")
        self.change = probe.node.create_client(ChangeState, f"{node}/change_state")
        self.events: list[tuple[str, str]] = []
        probe.node.create_subscription(TransitionEvent, f"{node}/transition_event",
                                       lambda e: self.events.append((e.start_state.label, e.goal_state.label)), 10)
        probe.spin_until(lambda: all(c.service_is_ready() for c in (self.get, self.transitions, self.change)), 30)

    def state(self) -> str:
        from lifecycle_msgs.srv import GetState

        return self.probe.wait_future(self.get.call_async(GetState.Request())).current_state.label

    def available(self) -> set[str]:
        from lifecycle_msgs.srv import GetAvailableTransitions

        res = self.probe.wait_future(self.transitions.call_async(GetAvailableTransitions.Request()))
        return {t.transition.label for t in res.available_transitions}

    def set(self, label: str = "", transition_id: int = 0) -> bool:
        request = self.ChangeState.Request()
        request.transition.label, request.transition.id = label, transition_id
        return self.probe.wait_future(self.change.call_async(request)).success


class BodyStates:
    """The run's body states as `probe` hears them: the newest tick and when each state arrived."""

    def __init__(self, probe) -> None:
        from caterpillar_msgs.msg import BodyState
        from plant_sim.node import STATE_QOS

        self.tick, self.arrivals = -1, []
        probe.node.create_subscription(BodyState, "/caterpillar/body/state", self._on_state, STATE_QOS)

    def _on_state(self, msg) -> None:
        self.tick = max(self.tick, msg.tick)
        self.arrivals.append(time.monotonic())

    def longest_silence(self) -> float:
        """The longest time between two states (s): a plant's outage."""
        return float(max(b - a for a, b in zip(self.arrivals, self.arrivals[1:])))


def plant_pid(log_dir: Path) -> int:
    """The pid of the run's plant process (its command line names the run's log folder)."""
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            cmd = open(f"/proc/{d}/cmdline", "rb").read().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if str(log_dir) in cmd and ("plant_sim.node" in cmd or "container --plant" in cmd):
            return int(d)
    raise AssertionError(f"no plant process of the run in {log_dir}")


def domain_ports(ports: set[int], domain: int) -> set[int]:
    """Those of `ports` in `domain`'s band, 7400 + 250 domain and the 249 after it (RTPS 9.6.1.1 with the default
    port gains: its participants' unicast ports)."""
    first = 7400 + 250 * domain
    return {port for port in ports if first <= port < first + 250}


def hosts_skip(loss: bool = False) -> str | None:
    if os.geteuid() != 0:
        return "simulated hosts need root (network namespaces): CI runs as root"
    gone = sysdeps.missing(["ip"] + (["iptables"] if loss else []))
    return f"simulated hosts need {', '.join(gone)}" if gone else None


def needs_hosts(loss: bool = False):
    reason = hosts_skip(loss)
    return pytest.mark.skipif(reason is not None, reason=reason or "")


def our_namespaces() -> list[str]:
    return [ns for ns in nethosts.namespaces() if ns.startswith(f"cat{os.getpid()}_")]


def run_on_hosts(tmp_path: Path, domain: int, model: str, n: int, duration: float, hosts: int, *,
                 loss: float = 0.0, layout=None, faults=None, record: str | None = None, seed: int = 0,
                 sets: dict | None = None, secure: Path | None = None, stop=None, **describe):
    """One run on simulated hosts through the same code as `launch --hosts`, with a hook
    for faults: `faults(net, procs)` runs in a thread once every host is started; `stop`
    (a threading.Event) ends the run early, with the summary of its ticks so far."""
    cfg = config.load(model, {"masses": n, "duration": duration, "seed": seed, **(sets or {})})
    spec = launch.describe(cfg, domain=domain, subnet=True, record=record is not None, secure=secure is not None,
                           **describe)
    with nethosts.SimulatedHosts(hosts, loss) as net:
        runhosts.prepare(spec, net)
        layout = layout(spec) if layout else runhosts.place(spec, hosts, record)
        run_file = spec.write(tmp_path / "run.yaml")
        threads = []

        def started(procs):
            if faults is not None:
                th = threading.Thread(target=faults, args=(net, procs), daemon=True)
                th.start()
                threads.append(th)
        try:
            return cfg, runhosts.run_parts_on(net, spec, layout, run_file, tmp_path, on_started=started,
                                              secure=secure, stop=stop)
        finally:
            for th in threads:
                th.join(timeout=30)


def wait_running(tmp_path: Path, host: int = 0, timeout: float = 120.0) -> None:
    log = tmp_path / f"host{host}" / "plant.log"
    deadline = time.monotonic() + timeout
    while not (log.exists() and "graph complete" in log.read_text(errors="replace")):
        assert time.monotonic() < deadline, "the plant never started"
        time.sleep(0.05)


def reference_at_stop(model: str, summary: dict, **overrides):
    """The reference integrator's run of `model` (with `overrides`) up to the tick where a stopped
    run's `summary` says it stopped (its `final_tick`)."""
    from caterpillar_bringup.science import reference

    cfg = config.load(model, overrides)
    return reference.simulate(cfg.replace(duration=summary["final_tick"] * cfg.control_dt))


def published_counts(log_dir: Path) -> dict[str, int]:
    """What the nodes of a run say they published (the "published {...}" line of each log)."""
    out: dict[str, int] = {}
    for log in log_dir.glob("*.log"):
        for line in log.read_text(errors="replace").splitlines():
            if line.startswith("published "):
                out.update(json.loads(line[len("published "):]))
    return out
