"""A lean single-threaded executor: one wait set, kept and refilled, and timers first.

rclpy's SingleThreadedExecutor builds a new wait set, re-enters every entity and makes a
Task per callback on every `spin_once` (about 275 us of CPU a round trip here); the
EventsExecutor (60-85 us) has no priorities: a timer's event waits in one queue behind
every message that arrived before it. This executor

  * keeps the entity lists and the `_rclpy.WaitSet` between calls and rebuilds them only
    when the graph of this process changes (a node added or removed, an entity created
    or destroyed: rclpy then wakes the executor, see `wake`);
  * calls callbacks directly (no Task, no coroutine), and takes up to `drain_max` messages
    (64) of each ready subscription per round: a subscription whose messages keep coming
    faster than they are handled (a backlog of body states, a flooding publisher) never
    keeps the others, the slow timers or the services waiting for more than a round;
  * runs due timers before any message, and between two messages checks (one C call per
    timer) whether a timer came due, so a real-time tick waits for at most one callback;
    when it ran one there and a slow period is overdue, it polls the slow timers too: a
    process that cannot keep up (its tick due at every check) drains its subscriptions with
    a tick between every two messages, and one round can last seconds;
  * polls, without waiting, what is many and rarely ready: timers of a period of
    4 x `slow_period` or more and the services (parameter services: six per node) every
    `slow_period` seconds (20 ms), the waitables (QoS event handlers: one or two per
    publisher and subscription) every `event_period` (0.5 s); a poll that would start
    within `slow_guard` (2 ms) of a waited-on timer's call waits until after it (these
    polls took 0.5-2 ms in a plant of 48 segments), but never by more than one `slow_period`.

Callbacks that return a coroutine are run by a rclpy Task, as the other executors do.
An exception raised in a callback leaves `spin_once`, as in SingleThreadedExecutor.
"""

from __future__ import annotations

import time
from typing import Optional

from rclpy.executors import Executor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.subscription import Subscription
from rclpy.waitable import NumberOfEntities

_MESSAGE_ONLY = Subscription.CallbackType.MessageOnly


class WaitSetExecutor(Executor):
    """`spin_once` with a kept wait set; see the module docstring."""

    def __init__(self, *, context=None, slow_period: float = 0.02, event_period: float = 0.5,
                 drain_max: int = 64) -> None:
        super().__init__(context=context)
        self.slow_period, self.event_period, self.drain_max = slow_period, event_period, drain_max
        self.slow_guard = 0.002  # s: the polls wait while a waited-on timer is due sooner than this
        self._dirty = True
        self._next_slow = self._next_events = self._next_slow_timers = 0.0

    # rclpy calls wake() when an entity of an added node is created or destroyed
    def wake(self) -> None:
        """Rebuild the entity lists at the next `spin_once`, and interrupt the current wait."""
        self._dirty = True
        super().wake()

    def add_node(self, node) -> bool:
        """Add `node` (True if it was not there yet); the entity lists are rebuilt at the next `spin_once`."""
        self._dirty = True
        return super().add_node(node)

    def remove_node(self, node) -> None:
        """Stop serving `node`; the entity lists are rebuilt at the next `spin_once`."""
        self._dirty = True
        super().remove_node(node)

    def _rebuild(self) -> None:
        self._dirty = False
        nodes = self.get_nodes()
        slow_ns = self.slow_period * 1e9
        timers = [t for n in nodes for t in n.timers]
        self._subs = [s for n in nodes for s in n.subscriptions]
        self._timers = [t for t in timers if t.timer_period_ns < 4 * slow_ns]  # waited on: woken when due
        self._slow_timers = [t for t in timers if t.timer_period_ns >= 4 * slow_ns]  # polled, 1 % late at most
        self._clients = [c for n in nodes for c in n.clients]
        self._guards = [g for n in nodes for g in n.guards] + [self._guard, self._sigint_gc]
        self._services = [s for n in nodes for s in n.services]
        self._waitables = [w for n in nodes for w in n.waitables]
        self._sub_of = {s.handle.pointer: s for s in self._subs}
        self._timer_of = {t.handle.pointer: t for t in timers}
        self._client_of = {c.handle.pointer: c for c in self._clients}
        self._guard_of = {g.handle.pointer: g for g in self._guards}
        self._service_of = {s.handle.pointer: s for s in self._services}
        self._fast = _rclpy.WaitSet(len(self._subs), len(self._guards), len(self._timers), len(self._clients), 0, 0,
                                    self._context.handle)
        self._slow = _rclpy.WaitSet(0, 0, len(self._slow_timers), 0, len(self._services), 0, self._context.handle)
        events = NumberOfEntities()
        for w in self._waitables:
            events += w.get_num_entities()
        self._events = _rclpy.WaitSet(events.num_subscriptions, events.num_guard_conditions, events.num_timers,
                                      events.num_clients, events.num_services, events.num_events, self._context.handle)
        self._due_at = None
        # never starve the polls: at most a quarter of the shortest waited-on period is kept free
        self._guard_s = min([self.slow_guard] + [0.25e-9 * t.timer_period_ns for t in self._timers])

    # ------------------------------------------------------------------ the loop
    def spin_once(self, timeout_sec: Optional[float] = None) -> None:
        """One round: pending tasks, the polls that are due, then a wait of at most `slow_period`
        (`timeout_sec` if shorter) and the ready guard conditions, timers, subscriptions (each drained) and
        client responses, in that order; at most `drain_max` messages of each subscription."""
        if self._is_shutdown:
            return
        if self._dirty:
            self._rebuild()
        self._run_tasks()
        now = time.monotonic()
        # the polls step aside for a timer about to fire, but for one slow period at most: a process
        # that cannot keep up has a timer overdue at every call, and would otherwise never poll again
        # (no services, no 1 s status: the other hosts took such a plant for lost)
        overdue = now >= self._next_slow + self.slow_period
        if now >= self._next_slow and (self._due_at is None or self._due_at - now > self._guard_s or overdue):
            self._poll_slow()
            if now >= self._next_events:
                self._next_events = now + self.event_period
                self._poll_events()
            self._next_slow = time.monotonic() + self.slow_period
            if self._dirty:  # a service made or destroyed entities (a managed node's configure, cleanup)
                self._rebuild()
        wait = self.slow_period if timeout_sec is None or timeout_sec < 0 else min(timeout_sec, self.slow_period)
        ws = self._fast
        ws.clear_entities()
        for s in self._subs:
            ws.add_subscription(s.handle)
        for t in self._timers:
            ws.add_timer(t.handle)
        for c in self._clients:
            ws.add_client(c.handle)
        for g in self._guards:
            ws.add_guard_condition(g.handle)
        ws.wait(int(wait * 1e9))
        if self._is_shutdown or not self._context.ok():
            return
        for p in ws.get_ready_entities("guard_condition"):
            g = self._guard_of.get(p)
            if g is not None and g.callback is not None:
                g.callback()
        timers = [self._timer_of[p] for p in ws.get_ready_entities("timer")]
        subs = [self._sub_of[p] for p in ws.get_ready_entities("subscription")]
        clients = [self._client_of[p] for p in ws.get_ready_entities("client")]
        self._run_timers(timers)
        for s in subs:
            self._drain(s)
        for c in clients:
            self._take_response(c)

    def _run_timers(self, timers) -> None:
        for t in timers:
            self._call_timer(t)
        self._plan_timers()

    def _plan_timers(self) -> None:
        """When the next waited-on timer is due (steady seconds), checked between two messages."""
        due = [t.handle.time_until_next_call() for t in self._timers]
        due = [d for d in due if d is not None]
        self._due_at = time.monotonic() + max(0, min(due)) * 1e-9 if due else None

    def _call_timer(self, t) -> None:
        if t.is_canceled() or not t.handle.is_timer_ready():  # rcl reports a cancelled timer ready
            return
        t.handle.call_timer()
        self._result(t.callback())

    def _drain(self, s) -> None:
        """Up to `drain_max` messages of `s`; what is left keeps it ready for the next round."""
        take, msg_type, raw = s.handle.take_message, s.msg_type, s.raw
        only = s._callback_type is _MESSAGE_ONLY
        for _ in range(self.drain_max):
            if (got := take(msg_type, raw)) is None:
                return
            self._result(s.callback(got[0]) if only else s.callback(*got))
            if self._due_at is not None and time.monotonic() >= self._due_at:  # a timer first
                self._run_timers(self._timers)
                if time.monotonic() >= self._next_slow_timers + self.slow_period:  # and the slow ones, overdue
                    self._poll_slow(services=False)

    def _take_response(self, c) -> None:
        header, response = c.handle.take_response(c.srv_type.Response)
        if header is None:
            return
        try:
            future = c.get_pending_request(header.request_id.sequence_number)
        except KeyError:  # the request was cancelled
            return
        future._set_executor(self)
        future.set_result(response)

    def _poll_slow(self, services: bool = True) -> None:
        """The slow timers and (`services`) the services, without waiting. In the middle of a round
        only the timers: a service may make or destroy entities that the round is going through."""
        ws = self._slow
        ws.clear_entities()
        for t in self._slow_timers:
            ws.add_timer(t.handle)
        for s in self._services if services else ():
            ws.add_service(s.handle)
        ws.wait(0)
        for p in ws.get_ready_entities("timer"):
            self._call_timer(self._timer_of[p])
        self._next_slow_timers = time.monotonic()
        for p in ws.get_ready_entities("service"):
            srv = self._service_of[p]
            request, header = srv.handle.service_take_request(srv.srv_type.Request)
            if header is not None:
                response = srv.callback(request, srv.srv_type.Response())
                srv.send_response(response, header)

    def _poll_events(self) -> None:
        """The waitables (QoS event handlers: incompatible QoS or type, lost messages), without waiting."""
        ws = self._events
        ws.clear_entities()
        for w in self._waitables:
            w.add_to_wait_set(ws)
        ws.wait(0)
        for w in self._waitables:
            if w.is_ready(ws):
                data = w.take_data()
                for future in w._futures:
                    future._set_executor(self)
                self._drive(w.execute(data))

    # ------------------------------------------------------------------ coroutines
    def _result(self, value) -> None:
        if hasattr(value, "send"):  # a coroutine callback: a Task runs it, as the other executors do
            self.create_task(value)

    @staticmethod
    def _drive(coro) -> None:
        try:
            coro.send(None)
        except StopIteration:
            return
        raise RuntimeError("a waitable's execute() awaited: WaitSetExecutor runs only synchronous ones")

    def _run_tasks(self) -> None:
        if not self._tasks:
            return
        with self._tasks_lock:
            tasks, self._tasks = self._tasks, []
        for task, _entity, _node in tasks:
            if not task.done():
                task()
            if task.exception() is not None:
                raise task.exception()
            if not task.done():
                with self._tasks_lock:
                    self._tasks.append((task, _entity, _node))
