"""The plant node: the body, behind a backend (plant_sim.backend), on the ROS graph.

    subscribes  segment_<k>/phase   caterpillar_msgs/SegmentPhase    k = 0..N-2 (resting lengths)
    publishes   segment_<k>/shear   caterpillar_msgs/SegmentShear    each segment's own sensed shear
                body/state          caterpillar_msgs/BodyState       every tick
                body/markers        visualization_msgs/MarkerArray   every `markers_every` ticks
                /clock              rosgraph_msgs/Clock              lockstep: the simulated time
                /diagnostics        diagnostic_msgs/DiagnosticArray  realtime: late and missed ticks
    service     set_grip            caterpillar_msgs/SetGrip         change a mass's alpha while running
    parameter   alpha               the whole grip layout (also settable while running)

Lockstep (default): the plant owns simulated time. It waits until the graph has
discovered itself, then at tick n, once every segment's phase for tick n is in,
publishes the body state of tick n, integrates [t_n, t_{n+1}] with the resting
lengths L(theta(n)) held, and publishes the shears and the clock of tick n+1.
At `duration` it publishes the last state and exits 0. A phase missing for
longer than `input_timeout` is reported (which topic, which tick): exit 3.

A managed (lifecycle) node: unconfigured at start; configure reads the parameters and opens
and checks the backend; activate starts the loop below; deactivate stops it and puts the body
at rest (the robot's motors unwound; the link stays); cleanup closes the backend; shutdown
rests and closes from any state. A fault of the running body (a lost board, a body the engine
lost, a stall) goes through error processing: at rest as far as the fault allows, the reason
on /diagnostics (ERROR), then Finalized, and the process exits with the fault's status. The
launcher configures it, and activates it once every node of the run is on the graph;
`autostart:=true` makes it do both itself.

Realtime: a wall-clock timer at 1 / control_dt; the latest resting lengths are
used; late and missed ticks are counted and published; `duration` is wall time.
With backend:=serial a board that stops answering ends the run (exit 5), unless
`reconnect_timeout` > 0: then the ticks while the link is down publish nothing,
/diagnostics says ERROR, and the run goes on if the board is back in time.
"""

from __future__ import annotations

import argparse
import collections
import functools
import json
import sys
import time
import traceback

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point
from lifecycle_msgs.msg import State
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from caterpillar_msgs.msg import BodyState, SegmentPhase, SegmentShear
from caterpillar_msgs.srv import SetGrip
from segment_controller import (  # what a node accepts of the exchange messages, and their bytes (pure, shared)
    inputs,
    runtime,
    wire,
)
from segment_controller.period import PeriodClock  # real time: the periods a late callback stands for

from .backend import BodyReading
from .errors import CaterpillarError, ParameterError
from .mujoco_body import BodyUnstable  # the engine itself is imported only by a MuJoCo body
from .serial_backend import HardwareError, LinkLost  # pyserial itself is imported only by a serial backend
from .settings import PARAMETERS, PlantSettings, make_backend

# The exchange topics' QoS is the segments' (segment_controller.runtime, where the depths are explained;
# inputs.WINDOW covers them): one definition for both ends.
EXCHANGE_QOS, INPUT_QOS = runtime.EXCHANGE_QOS, runtime.INPUT_QOS
STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                       reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
# reliable (best-effort time sources still match) so a recorder keeps every tick, and transient-local
# (volatile time sources still match and get no history) so a recorder gets the ticks published before
# its reader's side of the match: the plant starts on the writer's side, and under packet loss the
# reader's can follow some ticks later (a volatile /clock lost 15 of 301 to a recording at 5 % loss)
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)
MARKER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
EXIT_TIMEOUT, EXIT_DISCOVERY, EXIT_HARDWARE, EXIT_MIXED = (runtime.EXIT_TIMEOUT, runtime.EXIT_DISCOVERY,
                                                     runtime.EXIT_HARDWARE, runtime.EXIT_MIXED)
WAITING_STATUS_PERIOD = 0.2  # s: the plant's status while it waits for its graph (else once a second)
GRAPH_WAIT_LOG_S = 10.0  # s: while the graph is incomplete, what it lacks is logged this often
WATCH_PERIOD = 0.05  # s: the plant's watch (discovery, stalls, and a share of the graph check)
GRAPH_CHECK_SHARES = 20  # the graph check spreads over this many watches: every own topic once a second
STALE_TICKS = 5  # real time: an input older than this many control periods counts the tick as lost





def guard_change_state(node: LifecycleNode) -> None:
    """Refuse a change_state request for a transition that does not exist, instead of dying of it
    (rclpy raises inside spin for an unknown transition id; by label it refuses cleanly)."""
    service = node._service_change_state  # rclpy's own service: its callback is wrapped, nothing else
    inner = service.callback

    def guarded(request, response):
        try:
            return inner(request, response)
        except Exception as exc:
            t = request.transition
            node.get_logger().warning(f"refused change_state to transition {t.id} {t.label!r}: {exc}",
                                      throttle_duration_sec=1.0)
            response.success = False
            return response

    service.callback = guarded


def logged(callback):
    """A transition callback whose exception is logged with its traceback (rclpy turns it into ERROR
    silently), kept as the node's failure, and answered with ERROR (error processing follows);
    error processing's own exception still ends in Finalized."""

    @functools.wraps(callback)
    def wrapper(self, state):
        try:
            return callback(self, state)
        except Exception as exc:
            self.get_logger().error(f"{callback.__name__} from {state.label} raised:\n{traceback.format_exc()}")
            if self.failure is None:
                self.failure = PlantFailure(f"{self.get_fully_qualified_name()}: {callback.__name__} raised {exc!r}",
                                            runtime.EXIT_USAGE)
            if callback.__name__ == "on_error":
                self.ended = True
                return TransitionCallbackReturn.FAILURE
            return TransitionCallbackReturn.ERROR

    return wrapper


class PlantFailure(CaterpillarError, RuntimeError):
    """The plant cannot go on (a stall, a lost segment, the hardware); `code` is its exit status."""

    def __init__(self, message: str, code: int) -> None:
        super().__init__(message)
        self.code = code


class TickTiming:
    """Real time: how the control loop kept to its period dt. Jitter is each interval's distance from
    the period (percentiles over the last 10,000 intervals, the maximum over the run); a gap of k
    periods missed k - 1 ticks; an interval over 1.5 periods is late."""

    def __init__(self, dt: float) -> None:
        self.dt = dt
        self.late = self.missed = 0
        self.jitter = np.zeros(10_000)  # a ring of the last intervals' jitter (allocated once: flat memory)
        self.n_jitter = 0
        self.max = 0.0
        self.t0: float | None = None  # monotonic time of the first tick
        self.prev: float | None = None
        self.paused_at: float | None = None  # deactivated since then
        self.link_down_ticks = 0  # ticks with the hardware link down
        self.stale_input_ticks = 0  # ticks on an input older than STALE_TICKS periods

    def pause(self, now: float) -> None:
        """The loop stops (deactivated) at monotonic time `now`."""
        self.paused_at = now

    def resume(self, now: float) -> None:
        """The loop starts again at `now`: the next callback is not late, and the pause is not run time."""
        if self.t0 is not None and self.paused_at is not None:
            self.t0 += now - self.paused_at
        self.paused_at = None
        self.prev = None

    def beat(self, now: float) -> None:
        """A control callback at monotonic time `now`."""
        if self.t0 is None:
            self.t0 = now
        elif self.prev is not None:
            interval = now - self.prev
            j = abs(interval - self.dt)
            self.jitter[self.n_jitter % len(self.jitter)] = j
            self.n_jitter += 1
            self.max = max(self.max, j)
            self.missed += max(0, round(interval / self.dt) - 1)
            if interval > 1.5 * self.dt:
                self.late += 1
        self.prev = now

    def stats(self) -> dict:
        """late, missed and stale-input ticks; jitter p50, p99 and max in ms."""
        j = self.jitter[:min(self.n_jitter, len(self.jitter))] if self.n_jitter else np.zeros(1)
        return {"late": self.late, "missed": self.missed, "stale_input_ticks": self.stale_input_ticks,
                "jitter_p50_ms": float(np.percentile(j, 50) * 1e3), "jitter_p99_ms": float(np.percentile(j, 99) * 1e3),
                "jitter_max_ms": float(self.max * 1e3)}


class PlantNode(LifecycleNode):
    """The body on the graph: one backend (the simulated chain or the robot's board), its shears out
    and the segments' phases in, in lockstep or in real time (the module docstring). A managed node:
    `configure` reads the parameters and opens and checks the backend, `activate` starts the loop,
    `deactivate` stops it and puts the body at rest, a fault goes through error processing."""

    def __init__(self, **kwargs) -> None:
        super().__init__("plant", **kwargs)
        for name, default in PARAMETERS:
            self.declare_parameter(name, default)
        self.backend = None
        self.settings: PlantSettings | None = None
        self.active = False
        self.ended = False  # Finalized, or a configure failed that ends the process: the spin loop ends
        self.failure: PlantFailure | None = None  # the fault that ended the run (its exit code), if any
        self.complete = False
        self.mode = "lockstep"
        self.reported = False
        self.published: collections.Counter = collections.Counter()
        self.drops = inputs.Drops()
        self.refused_grips = 0
        self._entities: list = []  # what configure made and cleanup destroys
        self.add_on_set_parameters_callback(self._on_set_parameters)
        guard_change_state(self)
        if self.get_parameter("autostart").value:
            if self.trigger_configure() == TransitionCallbackReturn.SUCCESS:
                self.trigger_activate()
        else:
            self.get_logger().info(f"unconfigured: waiting for a lifecycle manager (ros2 lifecycle set "
                                   f"{self.get_fully_qualified_name()} configure), or start it with -p autostart:=true")

    # ------------------------------------------------------------------ lifecycle
    @logged
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Read the parameters and open and check the backend (the serial port's handshake, the
        simulated body); a bad parameter or an unreachable board fails the transition, named on stderr."""
        try:
            s = PlantSettings.from_parameters(lambda name: self.get_parameter(name).value, self.get_namespace())
            backend = make_backend(s)
        except (ParameterError, HardwareError) as exc:
            code = runtime.EXIT_USAGE if isinstance(exc, ParameterError) else EXIT_HARDWARE
            self.failure = PlantFailure(str(exc), code)
            self.get_logger().error(f"configure failed: {exc}")
            print(f"error: {exc}", file=sys.stderr, flush=True)
            if self.get_parameter("exit_on_configure_failure").value:
                self.ended = True  # the spin loop ends; the process exits with the failure's status
            return TransitionCallbackReturn.FAILURE
        self.settings, self.backend, self.failure = s, backend, None
        self.n, self.K, self.run_id, self.dt, self.mode = s.n, s.n - 1, s.run_id, s.control_dt, s.mode
        self.duration, self.n_ticks = s.duration, s.n_ticks
        self.timeout, self.discovery_timeout, self.startup_timeout = (s.input_timeout, s.discovery_timeout,
                                                                      s.startup_timeout)
        self.markers_every, self.clock_every = s.markers_every, s.clock_every
        self.expect_state_subs, self.observers, self.expect_monitors = (s.expect_state_subscribers, s.observers,
                                                                        s.expect_monitors)
        self.expect_nodes = list(s.expect_nodes)
        self.max_length = s.chain.max_length
        self._init_state()
        if s.resume is not None:
            self._resume(s.resume)
        self._make_interfaces()
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._entities += [self.create_timer(WATCH_PERIOD, self._watch, clock=steady),
                           # once a second in every state but unconfigured: the run's state (other hosts'
                           # launchers follow the plant by it)
                           self.create_timer(1.0, self._publish_diagnostics, clock=steady)]
        if self.mode == "realtime":
            self.period = PeriodClock(self.dt)
            self._entities.append(self.create_timer(self.dt, self._realtime_tick, clock=steady))
        self.get_logger().info(f"configured: {self.n} masses on {backend.hardware_id}, {self.mode}")
        return TransitionCallbackReturn.SUCCESS

    @logged
    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Start the loop: the body is driven once the graph is complete (from now, within the discovery timeout)."""
        now = time.monotonic()
        self.active = True
        self.t_start = self.last_progress = now
        if self.mode == "realtime":  # a pause is not a run of missed ticks: the period's grid starts again
            self.period = PeriodClock(self.dt)
            self.timing.resume(now)
        self.kick = self.ready  # lockstep, activated again: the inputs of this tick may all be in already
        self.get_logger().info(f"active at tick {self.tick}")
        self._publish_diagnostics()
        return TransitionCallbackReturn.SUCCESS

    @logged
    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop the loop and put the body at rest (the link stays open); a fault goes on to error processing."""
        if self.failure is not None:
            return TransitionCallbackReturn.ERROR
        self.active = False
        if self.mode == "realtime":
            self.timing.pause(time.monotonic())
        self.get_logger().info(f"inactive at tick {self.tick}: {self._rest()}")
        self._publish_diagnostics()
        return TransitionCallbackReturn.SUCCESS

    @logged
    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Close the backend and destroy what configure made: unconfigured, the parameters may change."""
        self._release(endpoints=True)
        return TransitionCallbackReturn.SUCCESS

    @logged
    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """From any state: the body at rest, the backend closed; the process then ends."""
        if self.active:
            self.active = False
            self.get_logger().info(f"shutting down at tick {self.tick}: {self._rest()}")
        self._release()
        self.ended = True
        return TransitionCallbackReturn.SUCCESS

    @logged
    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Error processing: the body at rest as far as the fault allows, why on /diagnostics (ERROR),
        the backend closed, then Finalized: the process ends with the fault's exit status."""
        if self.failure is None:  # an exception in a transition (rclpy swallows it): name that much
            self.failure = PlantFailure(f"{self.get_fully_qualified_name()}: an error in a transition from "
                                        f"{state.label}", runtime.EXIT_USAGE)
        self.active = False
        rest = self._rest()
        if self.backend is not None:
            self._publish_status(DiagnosticStatus.ERROR, f"error: {self.failure}; {rest}",
                                 {"run_id": self.run_id, "state": "error", "ticks": self.tick})
            self.diag_pub.wait_for_all_acked(Duration(seconds=1.0))  # said before the publisher goes
        self.get_logger().warning(f"error processing at tick {getattr(self, 'tick', 0)}: {rest}")
        self._release()
        self.ended = True
        return TransitionCallbackReturn.FAILURE

    def fail(self, failure: PlantFailure) -> None:
        """A fault of the running body (raised out of a callback): error processing (`on_error`)
        through the deactivate transition, whose callback returns ERROR for it."""
        self.failure = failure
        if self.active:
            self.trigger_deactivate()
        elif not self.ended:
            self.on_error(LifecycleState(state_id=State.PRIMARY_STATE_INACTIVE, label="inactive"))

    def end(self) -> None:
        """However the process ends (the run complete, Ctrl-C, SIGTERM): the shutdown transition, unless
        the node is Finalized already."""
        if not self.ended:
            try:
                self.trigger_shutdown()
            except Exception as exc:  # a context already shut down: rest and close without the state machine
                self.get_logger().warning(f"shutdown transition failed ({exc}); closing the backend")
                self.on_shutdown(LifecycleState(state_id=State.PRIMARY_STATE_FINALIZED, label="finalized"))

    def exit_status(self) -> int:
        """The process's exit status: the fault's (a failed configure, error processing), else 0."""
        return self.failure.code if self.failure is not None else 0

    def _resume(self, r) -> None:
        """Go on from the body state `r` (settings.ResumeState) of tick n, which the plant before this
        one published: the simulated body is set to it (the robot's starts again) and the next state
        published is tick n+1's. Lockstep: tick n's phases come again from the segments' history
        (transient-local; the state holds the lengths held up to tick n, not those of tick n), and
        the body is integrated from n as the plant before would have: the run goes on unchanged.
        Real time: the state's phases stand for the segments' until theirs arrive."""
        n = r.tick
        resumed = self.backend.resume(r.position, r.velocity, r.resting_length, n * self.dt)
        self.started = resumed
        self.resumed_at = n
        if self.mode == "lockstep":
            self.tick = n
            self.buffer.advance(n)
        else:
            self.tick = n + 1
            self.latest = {k: (r.phase[k], r.resting_length[k]) for k in range(self.K)}
            self.latest_at = {k: time.monotonic() for k in range(self.K)}
            if self.duration > 0:  # real time: what is left of the run's wall-clock duration
                self.duration = max(self.dt, self.duration - n * self.dt)
        self.get_logger().info(f"resuming at tick {n} from the last body state"
                               + ("" if resumed else f" ({self.backend.hardware_id} starts again)"))

    def _rest(self) -> str:
        """The backend's safe state (backend.rest), once it has driven the body; what was done."""
        if self.backend is None or not getattr(self, "started", False):
            return "the body was not driven yet"
        return self.backend.rest()

    def _release(self, endpoints: bool = False) -> None:
        """Close the backend and destroy the timers of configure and, with `endpoints` (cleanup: the
        node lives on), its publishers, subscriptions and services. Shutdown and error processing
        leave those to the end of the process (runtime.end_nodes), whose close is bounded: deleting a
        DDS endpoint can wait on a peer that has already ended, and here it once held a plant past
        its shutdown bound."""
        if self.backend is not None:
            self.backend.close()
        self.backend = None
        kept = []
        for entity in self._entities:
            if not self.destroy_timer(entity) and not (endpoints and (
                    self.destroy_subscription(entity) or self.destroy_publisher(entity)
                    or self.destroy_service(entity))):
                kept.append(entity)
        self._entities = kept

    def _make_interfaces(self) -> None:
        """The publishers, subscriptions and the set_grip service (topics in the module docstring)."""
        self.ready_monitors: set[str] = set()  # names of this run's monitors whose readers have matched
        self.shear_pubs = [self.create_publisher(SegmentShear, f"segment_{k}/shear", EXCHANGE_QOS)
                           for k in range(self.K)]
        # the exchange messages as CDR bytes (segment_controller/wire.py: what rclpy's message objects cost, 1/5)
        self.shear_encoders = [wire.shear_encoder(k, self.run_id) for k in range(self.K)]
        self.state_encoder = wire.BodyStateEncoder("body", self.run_id)
        self.phase_subs = [self.create_subscription(SegmentPhase, f"segment_{k}/phase",
                                                    lambda b, k=k: self._on_phase_bytes(b, k), INPUT_QOS, raw=True)
                           for k in range(self.K)]
        self.state_pub = self.create_publisher(BodyState, "body/state", STATE_QOS)
        self.marker_pub = self.create_publisher(MarkerArray, "body/markers", MARKER_QOS)
        self.clock_pub = self.create_publisher(ClockMsg, "/clock", CLOCK_QOS) if self.mode == "lockstep" else None
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.set_grip = self.create_service(SetGrip, "set_grip", self._on_set_grip)
        self.ready_sub = self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 10) if (
            self.expect_monitors) else None
        self._entities += [*self.shear_pubs, *self.phase_subs, self.state_pub, self.marker_pub, self.diag_pub,
                           self.set_grip] + [e for e in (self.clock_pub, self.ready_sub) if e is not None]
        own = [s.topic_name for s in self.phase_subs] + [p.topic_name for p in self.shear_pubs] + [
            self.state_pub.topic_name, self.marker_pub.topic_name] + ([self.clock_pub.topic_name] if self.clock_pub else [])
        self.watch = inputs.PublisherWatch(own)

    def _init_state(self) -> None:
        """The run's state before its first tick: counters, the inputs heard, the real-time timing."""
        self.published = collections.Counter()  # per topic, reported at the end
        self.tick = 0
        self.complete = False  # the run reached `duration`: the spin loop ends (not an exception: rclpy logs those)
        self.started = False
        self.loop_started = self.loop_ended = None  # time.monotonic() of the first and the last lockstep tick
        self.ready = False
        self.buffer = inputs.TickBuffer()  # lockstep phases by tick and segment (bounded)
        self.latest: dict[int, tuple[float, float]] = {}
        self.latest_at: dict[int, float] = {}  # when each segment's latest phase arrived (monotonic)
        self.heard: set[int] = set()  # segments a phase of this run came from
        self.drops = inputs.Drops()  # refused inputs by reason (foreign: another run's), on /diagnostics
        self.refused_grips = 0
        self._next_graph_check = 0.0
        self._next_waiting_status = 0.0
        self.t_start = time.monotonic()
        self._next_missing_log = self.t_start + GRAPH_WAIT_LOG_S
        self.last_progress = time.monotonic()
        self.timing = TickTiming(self.dt)
        self.link_down = False
        self.resumed_at = -1  # the tick this plant went on from (respawned), else -1
        self.kick = False  # activated again with the graph complete: the watch steps the lockstep loop

    # ------------------------------------------------------------------ graph
    def unseen_nodes(self) -> list[str]:
        """The run's nodes not (yet) on the graph, wherever they run."""
        seen = {f"{ns.rstrip('/')}/{n}" for n, ns in self.get_node_names_and_namespaces()}
        return [n for n in self.expect_nodes if n not in seen]

    def missing_peers(self) -> list[str]:
        """What the graph still lacks before the run can start, one line each (empty: complete): nodes not seen, segment
        phases of this run not heard, topics short of publishers or subscribers, monitors not ready."""
        obs = self.observers
        unseen = self.unseen_nodes()
        missing = [f"never saw node{'s' if len(unseen) > 1 else ''} {', '.join(unseen)}"] if unseen else []
        unheard = [self.phase_subs[k].topic_name for k in range(self.K)
                   if k not in self.heard and self.phase_subs[k].topic_name.rsplit("/", 1)[0] not in unseen]
        if unheard:
            line = f"no phase of run {self.run_id!r} on {', '.join(unheard)}"
            foreign = self.drops.foreign_runs
            if foreign:
                line += (" (refused the messages of run" + ("s " if len(foreign) > 1 else " ")
                         + ", ".join(repr(r) for r in sorted(foreign))
                         + ": a node started from another or an old run file?)")
            missing.append(line)
        missing += [p.topic_name + f" (fewer than {1 + obs} subscribers)" for p in self.shear_pubs
                   if p.get_subscription_count() < 1 + obs]
        missing += [s.topic_name + " (no publisher)" for s in self.phase_subs if s.get_publisher_count() < 1]
        for k, s in enumerate(self.phase_subs):  # the plant, the neighbours, the observers
            want = 1 + (k > 0) + (k < self.K - 1) + obs
            if obs and self.count_subscribers(s.topic_name) < want:
                missing.append(s.topic_name + f" (fewer than {want} subscribers)")
        # markers and /clock: the observers (segments stamp their ticks themselves, without sim time)
        for pub, want in ((self.marker_pub, obs), (self.clock_pub, obs)):
            if obs and pub is not None and pub.get_subscription_count() < want:
                missing.append(pub.topic_name + f" (fewer than {want} subscribers)")
        if self.state_pub.get_subscription_count() < self.expect_state_subs + obs:
            missing.append(self.state_pub.topic_name + f" (fewer than {self.expect_state_subs + obs} subscribers)")
        if len(self.ready_monitors) < self.expect_monitors:
            missing.append(f"/diagnostics (a ready monitor: {len(self.ready_monitors)} of {self.expect_monitors})")
        return missing

    def finish(self) -> None:
        """At the end of a complete run: the final status (the launcher's summary reads it), the
        outputs flushed, and the counts (`report`)."""
        self.get_logger().info(f"run complete at tick {self.tick}")
        self._publish_diagnostics()
        self.flush()
        self.report()

    def report(self) -> None:
        """At the end of its process, however the run ended: the counts on stderr (what was published;
        what was refused), which the launcher and the tests read. Once."""
        if self.reported:
            return
        self.reported = True
        print("published " + json.dumps(dict(self.published)), file=sys.stderr, flush=True)
        if self.drops.total or self.refused_grips:
            print("dropped " + json.dumps({"/caterpillar/plant": self.drops.by_topic,
                                           "refused_set_grip": self.refused_grips}), file=sys.stderr, flush=True)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        """Monitors of this run say "ready" here once their readers have matched this node's writers."""
        if self.ready:
            return
        for status in msg.status:
            if status.name.endswith(": ready") and any(kv.key == "run_id" and kv.value == self.run_id
                                                         for kv in status.values):
                if len(self.ready_monitors) < 64:
                    self.ready_monitors.add(status.name[:-len(": ready")])

    def _watch(self) -> None:
        now = time.monotonic()
        if not self.active:  # configured: "inactive" five times a second, which the launcher waits for
            if now >= self._next_waiting_status:
                self._next_waiting_status = now + WAITING_STATUS_PERIOD
                self._publish_diagnostics()
            return
        if self.kick and self.mode == "lockstep":  # the next watch after activation goes on, not the next input
            self.kick = False
            self._lockstep()
        if self.ready:  # running: every topic once a second, a share per watch (no burst between two ticks)
            self._check_graph(now, self.watch.share(GRAPH_CHECK_SHARES, runtime.graph_nodes(self, now), now))
        elif now >= self._next_graph_check:  # waiting: all at once, once a second
            self._next_graph_check = now + 1.0
            self._check_graph(now, self.watch.topics)
        if not self.ready and now >= self._next_waiting_status:
            # the monitor says "ready" once it has heard this status: five a second while waiting
            self._next_waiting_status = now + WAITING_STATUS_PERIOD
            self._publish_diagnostics()
        if not self.ready:
            missing = self.missing_peers()
            if not missing:
                self._check_graph(now, self.watch.topics)  # and all as the run starts: a short run is checked too
                self.ready = True
                self.last_progress = now
                self.get_logger().info(f"graph complete: {self.K} segments; starting")
                if self.mode == "lockstep":
                    self._lockstep()
            elif now - self.t_start > self.discovery_timeout:
                raise PlantFailure(f"{self.get_fully_qualified_name()}: graph incomplete after "
                                   f"{self.discovery_timeout:g} s: {', '.join(missing)}", EXIT_DISCOVERY)
            elif now >= self._next_missing_log:  # a long wait says what it waits for before it fails on it
                self._next_missing_log = now + GRAPH_WAIT_LOG_S
                self.get_logger().info(f"waiting {now - self.t_start:.0f} s for the graph: {', '.join(missing)}")
            return
        # the first ticks may wait for segment-to-segment discovery the plant cannot see
        limit = self.timeout if self.tick >= 3 else self.startup_timeout
        if self.mode == "lockstep" and now - self.last_progress > limit:
            have = self.buffer.get(self.tick)
            missing = [self.phase_subs[k].topic_name for k in range(self.K) if k not in have]
            dropped = (f" ({self.drops.total} inputs dropped: "
                       + ", ".join(f"{n} {r}" for r, n in self.drops.by_reason.items() if n) + ")") if self.drops.total else ""
            raise PlantFailure(f"{self.get_fully_qualified_name()}: no input on {', '.join(missing)} "
                               f"for tick {self.tick} within {limit:g} s{dropped}{self._flood_hint(missing)}",
                               EXIT_TIMEOUT)

    def _flood_hint(self, missing: list[str]) -> str:
        """A flood on the topics it waits for (runtime.flood_hint), and its own topics that another
        node publishes on too (a flood of a segment's shear starves that segment, and the plant
        then waits for its phase)."""
        return runtime.flood_hint(self, self.drops, missing) + "".join(
            f"; {self.watch.describe(t)}" for t in sorted(self.watch.duplicates))

    def _check_graph(self, now: float, topics: list[str]) -> None:
        """Publishers on the topics of one node, by name: a second one is reported (by itself not an
        error: another run's messages are told apart by run id, and a killed node stays in the
        graph until its lease runs out; conflicting values for one tick end a lockstep run)."""
        for topic in topics:
            names = runtime.publisher_names(self, topic) if self.count_publishers(topic) > 1 else []
            if self.watch.update(topic, names, now) is not None:
                self.get_logger().warning(f"{self.watch.describe(topic)}: a topic of one node; another run's "
                                          "messages are dropped by run id, conflicting ones end a lockstep run")

    # ------------------------------------------------------------------ inputs
    def _on_phase_bytes(self, data: bytes, k: int) -> None:
        msg = wire.decode_phase(data)
        if msg is None:
            topic = self.phase_subs[k].topic_name
            self.drops.add("malformed", topic)
            self.get_logger().warning(f"dropped a phase on {topic}: not a well-formed CDR sample "
                                      f"({self.drops.total} dropped so far)", throttle_duration_sec=1.0)
            return
        self._on_phase(msg, k)

    def _on_phase(self, msg: wire.Phase, k: int) -> None:
        why = inputs.check_phase(msg, self.run_id, k, self.max_length)
        if why is None and self.mode == "lockstep":
            why = self.buffer.put(msg.tick, k, (msg.theta, msg.resting_length))
            if why == "past" and msg.tick < self.resumed_at:  # a respawned plant hears the run's history again
                return
        if why:
            topic = self.phase_subs[k].topic_name
            self.drops.add(why, topic, msg.run_id)
            origin = f", from run {msg.run_id!r} (this run is {self.run_id!r})" if why == "foreign" else ""
            self.get_logger().warning(f"dropped a phase on {topic} for tick {msg.tick} (at tick {self.tick}): {why}"
                                      f"{origin} ({self.drops.total} dropped so far)", throttle_duration_sec=1.0)
            if why == "conflict":  # two publishers mix in: fail rather than integrate a mix
                names = runtime.publisher_names(self, topic, runtime.NAME_WAIT_S)
                self.watch.update(topic, names, time.monotonic())  # who, as of now
                raise PlantFailure(f"{self.get_fully_qualified_name()}: {self.watch.describe(topic)} sent different "
                                   f"values for tick {msg.tick}: refusing to integrate a mix", EXIT_MIXED)
            return
        self.latest[k] = (msg.theta, msg.resting_length)
        self.latest_at[k] = time.monotonic()
        self.heard.add(k)
        if self.mode == "lockstep" and self.ready and self.active:
            self._lockstep()

    def _on_set_grip(self, req: SetGrip.Request, res: SetGrip.Response) -> SetGrip.Response:
        if self.backend is None:  # shut down, its process ending
            res.success, res.message = False, "the plant is shut down"
            return res
        try:
            res.previous_alpha = self.backend.set_alpha(int(req.mass), float(req.alpha))
            res.success = True
            res.message = f"alpha[{req.mass}] = {req.alpha:g} from tick {self.tick}"
            self.get_logger().info(res.message)
        except ParameterError as exc:
            res.success, res.message = False, str(exc)
            self.refused_grips += 1
            self.get_logger().warning(f"refused set_grip: {exc} ({self.refused_grips} refused so far)",
                                      throttle_duration_sec=1.0)
        return res

    def _on_set_parameters(self, params) -> SetParametersResult:
        if self.backend is None:  # unconfigured: anything goes, configure checks it
            return SetParametersResult(successful=True)
        for p in params:
            if p.name != "alpha":
                return SetParametersResult(successful=False, reason=f"{p.name} cannot change once configured "
                                                                    "(cleanup first)")
            values = list(p.value)
            if len(values) != self.n:
                return SetParametersResult(successful=False,
                                           reason=f"alpha needs {self.n} entries, got {len(values)}")
            try:
                for i, a in enumerate(values):
                    if a != self.backend.alpha[0, i]:
                        self.backend.set_alpha(i, float(a))
            except ParameterError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ lockstep
    def _lockstep(self) -> None:
        while not self.complete:
            n = self.tick
            got = self.buffer.get(n)
            if len(got) < self.K:
                return
            theta = np.array([got[k][0] for k in range(self.K)])
            L = np.array([got[k][1] for k in range(self.K)])
            if not self.started:
                self.backend.start(L)
                self.started = True
                self.loop_started = time.monotonic()  # the lockstep loop's own timing, for the summary
                self._publish_shear(self.backend.read(), 0, 0.0)
            reading = self.backend.read()
            self.last_progress = time.monotonic()
            if self.n_ticks and n >= self.n_ticks:
                self._publish_state(reading, n, n * self.dt, theta)
                self.loop_ended = time.monotonic()
                self.complete = True
                return
            self.backend.write(L)
            self._update(self.dt)
            self.tick = n + 1
            self.buffer.advance(self.tick)
            self._publish_shear(self.backend.read(), n + 1, (n + 1) * self.dt)
            # tick n's state after tick n+1's shears: the segments start on those while this is sent
            if n != self.resumed_at:  # a resumed run's first state was the plant before's last
                self._publish_state(reading, n, n * self.dt, theta)

    def _update(self, dt: float) -> None:
        """backend.update; a simulated body the physics engine lost ends the run (PlantFailure)."""
        try:
            self.backend.update(dt)
        except BodyUnstable as exc:
            raise PlantFailure(f"{self.get_fully_qualified_name()}: tick {self.tick}: {exc}", EXIT_HARDWARE) from None

    # ------------------------------------------------------------------ realtime
    def _realtime_tick(self) -> None:
        if self.complete or not self.active or not self.ready or len(self.latest) < self.K:
            return
        now = time.monotonic()
        rt = self.timing
        rt.beat(now)
        # the periods since the last callback: a late one (a busy machine) lets the body's time pass as
        # the wall clock's does, rather than slowing the body down with the load
        steps = self.period.steps(now)
        if not steps:
            return
        self.tick += steps - 1  # the tick of the state this callback publishes
        # a tick on a phase older than STALE_TICKS periods is a tick the network lost (a cut link, a dead node)
        if min(self.latest_at.values()) < now - STALE_TICKS * self.dt:
            rt.stale_input_ticks += steps
        theta = np.array([self.latest[k][0] for k in range(self.K)])
        L = np.array([self.latest[k][1] for k in range(self.K)])
        t = self.tick * self.dt
        try:
            if not self.started:
                self.backend.start(L)
                self.started = True
            else:
                self.backend.write(L)
                self._update(steps * self.dt)
            reading = self.backend.read()
        except LinkLost as exc:  # reconnecting: nothing sensed, nothing published this tick
            reading = None
            rt.link_down_ticks += steps
            if not self.link_down:
                self.link_down = True
                self.get_logger().warning(f"tick {self.tick}: {exc}")
                self._publish_diagnostics()
        except HardwareError as exc:
            raise PlantFailure(f"{self.get_fully_qualified_name()}: {exc}", EXIT_HARDWARE) from None
        if reading is not None:
            if self.link_down:
                self.link_down = False
                self.get_logger().info(f"tick {self.tick}: link to {self.backend.hardware_id} back "
                                       f"(reconnect {self.backend.link_stats()['reconnects']})")
                self._publish_diagnostics()
            self._publish_shear(reading, self.tick, t)
            self._publish_state(reading, self.tick, t, theta)
        self.tick += 1
        # real time: `duration` is wall-clock seconds; ticks the loop could not keep up with are missed
        if self.duration and now - rt.t0 >= self.duration:
            self.complete = True

    def realtime_stats(self) -> dict:
        """The control loop's timing (TickTiming.stats) and, with hardware, the link's counts."""
        link = self.backend.link_stats()
        if link:  # a link to hardware: also the ticks it was down
            link["link_down_ticks"] = self.timing.link_down_ticks
        return {**link, "ticks": self.tick, **self.timing.stats()}

    def input_stats(self) -> dict:
        """The refused inputs by reason, the refused set_grip calls, the duplicated topics."""
        return {**{f"dropped_{r}": n for r, n in self.drops.by_reason.items()},
                "refused_set_grip": self.refused_grips, "duplicated_topics": len(self.watch.duplicates)}

    def _publish_diagnostics(self) -> None:
        """The run's state once a second and at the end: run id, tick, state, the refused inputs,
        and in real time the control loop's late and missed ticks and jitter."""
        state = "complete" if self.complete else ("inactive" if not self.active else
                                                  "running" if self.ready else "waiting")
        stats = {"run_id": self.run_id, "state": state}
        if self.mode == "realtime":
            stats.update(self.realtime_stats())
            level = DiagnosticStatus.OK if stats["missed"] == 0 else DiagnosticStatus.WARN
            message = f"{stats['missed']} missed, {stats['late']} late of {stats['ticks']} ticks"
        else:
            stats["ticks"] = self.tick
            if self.loop_started is not None:  # CLOCK_MONOTONIC: one clock for every process of a host
                stats["loop_started_monotonic"] = self.loop_started
                stats["loop_s"] = (self.loop_ended or time.monotonic()) - self.loop_started
            level, message = DiagnosticStatus.OK, f"lockstep, tick {self.tick}"
        if self.drops.by_reason["foreign"]:
            stats["foreign"] = self.drops.by_reason["foreign"]
        stats.update(self.input_stats())
        if self.drops.total:
            level = max(level, DiagnosticStatus.WARN)
            message = f"{message}; {self.drops.total} inputs dropped"
        message = f"{state}; {message}"
        if self.link_down:
            level, message = DiagnosticStatus.ERROR, f"link down, reconnecting; {message}"
        self._publish_status(level, message, stats)

    def _publish_status(self, level, message: str, stats: dict) -> None:
        status = DiagnosticStatus(level=level, name=f"{self.get_fully_qualified_name()}: control loop",
                                  message=message,
                                  hardware_id=self.backend.hardware_id,
                                  values=[KeyValue(key=k, value=repr(v) if isinstance(v, float) else str(v))
                                          for k, v in stats.items()])
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(arr)

    # ------------------------------------------------------------------ outputs
    def _stamp(self, t: float) -> tuple[int, int]:
        """(sec, nanosec): simulated time t in lockstep, the node's clock in real time."""
        if self.mode == "lockstep":
            return wire.stamp_of(t)
        return divmod(self.get_clock().now().nanoseconds, 1_000_000_000)

    def _publish_shear(self, reading: BodyReading, tick: int, t: float) -> None:
        sec, nanosec = self._stamp(t)
        for pub, enc, shear in zip(self.shear_pubs, self.shear_encoders, reading.segment_shear.tolist()):
            pub.publish(enc.encode(sec, nanosec, tick, shear))  # SegmentShear, frame "body", as CDR bytes
            self.published[pub.topic_name] += 1
        if self.clock_pub is not None and tick % self.clock_every == 0:
            self.clock_pub.publish(ClockMsg(clock=Time(sec=sec, nanosec=nanosec)))
            self.published[self.clock_pub.topic_name] += 1

    def _publish_state(self, r: BodyReading, tick: int, t: float, theta: np.ndarray) -> None:
        """BodyState (frame "body"), as CDR bytes; every `markers_every` ticks the markers too."""
        sec, nanosec = self._stamp(t)
        self.state_pub.publish(self.state_encoder.encode(sec, nanosec, tick, (
            r.position, r.velocity, r.alpha, r.friction_coefficient, r.friction_force, r.length, r.resting_length,
            theta), (r.height, r.pitch)))  # in wire.BODY_STATE_ARRAYS and BODY_STATE_TAIL order
        self.published[self.state_pub.topic_name] += 1
        if tick % self.markers_every == 0:
            self.marker_pub.publish(body_markers(r, Time(sec=sec, nanosec=nanosec)))
            self.published[self.marker_pub.topic_name] += 1

    def destroy_node(self) -> None:
        """The shutdown transition unless Finalized (the body at rest, the serial port closed), then
        destroy the node."""
        self.end()
        super().destroy_node()

    def flush(self, timeout: float = 2.0) -> None:
        """Say the run is complete and wait, `timeout` seconds at most in all, until reliable
        subscribers have acknowledged the last messages of every writer: a sample still in
        retransmission when the process ends is lost (a recorder on another host under 5 % loss
        missed the last two shears of a segment)."""
        self._publish_diagnostics()
        deadline = time.monotonic() + timeout
        for pub in [self.state_pub, *self.shear_pubs, self.marker_pub, self.clock_pub, self.diag_pub]:
            if pub is not None:
                pub.wait_for_all_acked(Duration(seconds=max(0.0, deadline - time.monotonic())))


def body_markers(r: BodyReading, st: Time) -> MarkerArray:
    """The body for RViz and Foxglove: the masses (red where they grip) and the line through them, in m;
    a body in its plane at its modules' heights."""
    z = r.height if len(r.height) == len(r.position) else np.zeros(len(r.position))
    pts = [Point(x=float(x) / 100.0, y=0.0, z=float(h) / 100.0) for x, h in zip(r.position, z)]  # cm -> m for viewers
    gripping = r.friction_coefficient > 0.5 * np.maximum(r.alpha, 1e-12) * float(np.mean(r.length))
    body = Marker(type=Marker.SPHERE_LIST, id=0, ns="masses", action=Marker.ADD, points=pts,
                  colors=[ColorRGBA(r=0.9, g=0.1, b=0.1, a=1.0) if g else ColorRGBA(r=0.2, g=0.7, b=0.2, a=1.0)
                          for g in gripping])
    body.scale.x = body.scale.y = body.scale.z = 0.002
    line = Marker(type=Marker.LINE_STRIP, id=1, ns="body", action=Marker.ADD, points=pts,
                  color=ColorRGBA(r=0.5, g=0.5, b=0.5, a=1.0))
    line.scale.x = 0.0005
    for m in (body, line):
        m.header.stamp = st
        m.header.frame_id = "body"
        m.pose.orientation.w = 1.0
    return MarkerArray(markers=[body, line])


STOP = runtime.STOP  # set by SIGINT / SIGTERM: the spin loop ends between callbacks


def main(args=None) -> None:
    """The `plant_node` console entry (and `python -m plant_sim.node`): the managed plant node, until it
    is Finalized, its run complete or it is stopped; exit 0, the PlantFailure's code (error processing),
    or a failed configure's: EXIT_USAGE for a bad parameter, EXIT_HARDWARE when the robot's board cannot
    be reached."""
    from rclpy.utilities import remove_ros_args

    argv = sys.argv if args is None else args
    ap = argparse.ArgumentParser(prog="plant_node", description=__doc__.splitlines()[0])
    ap.add_argument("--executor", choices=runtime.EXECUTORS, default=runtime.DEFAULT_EXECUTOR)
    opts = ap.parse_args(remove_ros_args(args=argv)[1:])
    code = 0
    try:
        with runtime.ros_context(argv, STOP):
            node = PlantNode()
            ex = runtime.make_executor(opts.executor)
            ex.add_node(node)
            try:
                runtime.spin(ex, done=lambda: node.complete or node.ended, stop=STOP)
                if node.complete:
                    node.finish()
            except PlantFailure as exc:
                node.fail(exc)  # error processing: the body at rest, why on /diagnostics
                node.get_logger().error(str(exc))
                print(f"error: {exc}", file=sys.stderr, flush=True)  # the last word: the launcher reports it
            finally:
                bound = runtime.bound_shutdown()
                node.end()  # the shutdown transition: the body at rest, the backend closed
                code = node.exit_status()
                node.report()
                runtime.end_nodes([node], code, bound)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    sys.exit(code)


if __name__ == "__main__":
    main()
