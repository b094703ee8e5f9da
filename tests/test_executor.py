"""WaitSetExecutor (segment_controller/executor.py) with real rclpy nodes over DDS in this process."""

from __future__ import annotations

import itertools
import time

import pytest

pytestmark = pytest.mark.ros


@pytest.fixture
def ctx(ros_domain):
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain)
    yield context
    context.try_shutdown()


def _executor(ctx, nodes):
    from segment_controller.executor import WaitSetExecutor

    ex = WaitSetExecutor(context=ctx)
    for n in nodes:
        ex.add_node(n)
    return ex


def _spin_until(ex, cond, timeout=10.0):
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, "condition not met in time"
        ex.spin_once(timeout_sec=0.05)


def test_messages_raw_and_typed_timers_and_entities_made_while_spinning(ctx):
    import rclpy
    from std_msgs.msg import Int32

    node = rclpy.create_node("wse_a", context=ctx)
    pub = node.create_publisher(Int32, "numbers", 50)
    typed, raw, ticks = [], [], []
    node.create_subscription(Int32, "numbers", lambda m: typed.append(m.data), 50)
    node.create_subscription(Int32, "numbers", raw.append, 50, raw=True)
    node.create_timer(0.01, lambda: ticks.append(time.monotonic()))
    ex = _executor(ctx, [node])
    _spin_until(ex, lambda: pub.get_subscription_count() == 2)
    for i in range(20):
        pub.publish(Int32(data=i))
    _spin_until(ex, lambda: len(typed) == 20 and len(raw) == 20)
    assert typed == list(range(20))
    from rclpy.serialization import serialize_message

    assert raw[5] == serialize_message(Int32(data=5))
    # an entity made after spinning began is waited on too (rclpy wakes the executor)
    late = []
    node.create_subscription(Int32, "numbers", lambda m: late.append(m.data), 50)
    _spin_until(ex, lambda: pub.get_subscription_count() == 3)
    pub.publish(Int32(data=99))
    _spin_until(ex, lambda: late == [99])
    _spin_until(ex, lambda: len(ticks) >= 20)
    periods = [b - a for a, b in zip(ticks, ticks[1:])]
    assert sum(periods) / len(periods) == pytest.approx(0.01, rel=0.5)


def test_a_due_timer_runs_between_two_messages_of_a_burst(ctx):
    """200 queued messages at 1 ms of work each: the 5 ms timer must not wait for the whole burst."""
    import rclpy
    from std_msgs.msg import Int32

    node = rclpy.create_node("wse_b", context=ctx)
    pub = node.create_publisher(Int32, "burst", 500)
    got, fired = [], []

    def slow(msg):
        t = time.monotonic()
        while time.monotonic() - t < 0.001:
            pass
        got.append(len(fired))

    node.create_subscription(Int32, "burst", slow, 500)
    ex = _executor(ctx, [node])
    _spin_until(ex, lambda: pub.get_subscription_count() == 1)
    node.create_timer(0.005, lambda: fired.append(time.monotonic()))
    ex.spin_once(timeout_sec=0.0)  # rebuild with the timer
    for i in range(200):
        pub.publish(Int32(data=i))
    time.sleep(0.2)  # all 200 arrive before the executor looks
    _spin_until(ex, lambda: len(got) == 200)
    # the timer fired during the burst (about 40 times in 200 ms), not once after it
    assert got[-1] - got[0] >= 20, (got[0], got[-1])
    # and never waited for more than about two periods' worth of messages (5 per period). Counted in
    # messages, not milliseconds: a time bound (gaps < 9 ms) failed in CI on one 10.5 ms preemption
    # of the shared machine, which delays the messages as much as the timer.
    longest = max(sum(1 for _ in run) for _, run in itertools.groupby(got))
    assert longest <= 12, longest


def test_services_clients_parameters_and_coroutine_callbacks(ctx):
    import rclpy
    from rcl_interfaces.srv import GetParameters

    server = rclpy.create_node("wse_server", context=ctx)
    server.declare_parameter("sigma", 0.25)
    client_node = rclpy.create_node("wse_client", context=ctx)
    cli = client_node.create_client(GetParameters, "/wse_server/get_parameters")
    ex = _executor(ctx, [server, client_node])
    _spin_until(ex, cli.service_is_ready)
    future = cli.call_async(GetParameters.Request(names=["sigma"]))
    _spin_until(ex, future.done)
    assert future.result().values[0].double_value == 0.25

    done = []

    async def coro():
        done.append(True)

    server.create_timer(0.01, coro)
    _spin_until(ex, lambda: done)


def test_a_callback_that_raises_leaves_spin_once(ctx):
    import rclpy

    node = rclpy.create_node("wse_c", context=ctx)

    def boom():
        raise RuntimeError("boom in a timer")

    node.create_timer(0.01, boom)
    ex = _executor(ctx, [node])
    with pytest.raises(RuntimeError, match="boom in a timer"):
        _spin_until(ex, lambda: False, timeout=5.0)


def test_a_process_that_cannot_keep_up_still_serves_its_slow_timers_and_services(ctx):
    """A 5 ms timer whose callback takes 8 ms is overdue at every call, as a real-time node's is on a
    machine too busy for it. The slow polls (timers of 80 ms or more, services) step aside for a due
    timer, but not for ever: a plant in that state once stopped sending its 1 s status and was taken
    for lost by the other hosts."""
    import rclpy
    from rcl_interfaces.srv import GetParameters

    node = rclpy.create_node("wse_busy", context=ctx)
    node.declare_parameter("sigma", 0.5)
    fast, slow = [], []

    def busy():
        t = time.monotonic()
        while time.monotonic() - t < 0.008:
            pass
        fast.append(t)

    node.create_timer(0.005, busy)
    node.create_timer(0.1, lambda: slow.append(time.monotonic()))
    client_node = rclpy.create_node("wse_asker", context=ctx)
    cli = client_node.create_client(GetParameters, "/wse_busy/get_parameters")
    ex = _executor(ctx, [node, client_node])
    _spin_until(ex, lambda: len(fast) >= 5)  # overdue from here on
    _spin_until(ex, cli.service_is_ready)
    future = cli.call_async(GetParameters.Request(names=["sigma"]))
    _spin_until(ex, future.done)
    assert future.result().values[0].double_value == 0.5
    n0 = len(slow)
    _spin_until(ex, lambda: len(fast) >= 125)  # 120 busy calls: at least 0.96 s, whatever the machine
    assert len(slow) - n0 >= 4, (len(slow) - n0, len(fast))  # about 9 of its 100 ms periods went by


def test_a_subscription_that_is_never_empty_keeps_neither_the_others_nor_the_slow_timers_waiting(ctx):
    """3,000 queued messages at 1 ms of work each are a subscription that never runs dry for 3 s, as a
    launcher's body states are when it cannot keep up with a lockstep run. A message on another
    subscription and the 1 s timer (polled, as the plant's status is) must not wait for all of them:
    a plant whose status waited so was taken for lost by the other hosts, and a monitor that heard
    the plant's status only after a backlog of states misjudged when the plant went silent."""
    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Int32

    qos = QoSProfile(depth=4000, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)
    node = rclpy.create_node("wse_flood", context=ctx)
    flood, other = node.create_publisher(Int32, "flood", qos), node.create_publisher(Int32, "other", qos)
    got, other_at, slow_at = [], [], []

    def busy(msg):
        t = time.monotonic()
        while time.monotonic() - t < 0.001:
            pass
        got.append(msg.data)

    node.create_subscription(Int32, "flood", busy, qos)
    node.create_subscription(Int32, "other", lambda m: other_at.append(len(got)), qos)
    ex = _executor(ctx, [node])
    _spin_until(ex, lambda: flood.get_subscription_count() == 1 and other.get_subscription_count() == 1)
    for i in range(3000):
        flood.publish(Int32(data=i))
    other.publish(Int32(data=-1))
    assert flood.wait_for_all_acked(rclpy.duration.Duration(seconds=10)) and other.wait_for_all_acked(
        rclpy.duration.Duration(seconds=10)), "the messages did not all reach the reader"
    node.create_timer(1.0, lambda: slow_at.append(len(got)))
    _spin_until(ex, lambda: len(got) == 3000, timeout=60.0)
    assert got == list(range(3000))
    assert other_at and other_at[0] <= 200, other_at  # within the first rounds, not after the backlog
    # 3,000 ms of work went by: the 1 s timer fired during it, not once after it
    assert len([n for n in slow_at if n < 3000]) >= 2, slow_at


def test_a_process_that_cannot_keep_up_serves_its_slow_timers_while_it_drains_its_subscriptions(ctx):
    """The plant of a real-time run that cannot keep up: its tick (here a 5 ms timer whose callback takes
    8 ms) is due at every check, so it runs between every two messages of its subscriptions (here four,
    each with a backlog), and one round of 4 x 64 messages lasts seconds. The 100 ms timer (as the
    plant's 1 s status) must still fire within it: a plant whose status waited for its rounds went
    unheard for up to 9.6 s in a 2-hour soak, and the other hosts took it for lost after 10."""
    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Int32

    qos = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)
    node = rclpy.create_node("wse_behind", context=ctx)
    pubs = [node.create_publisher(Int32, f"in_{k}", qos) for k in range(4)]
    fast, slow, got = [], [], []

    def busy():
        t = time.monotonic()
        while time.monotonic() - t < 0.008:
            pass
        fast.append(t)

    for k in range(4):
        node.create_subscription(Int32, f"in_{k}", lambda m: got.append(m.data), qos)
    ex = _executor(ctx, [node])
    _spin_until(ex, lambda: all(p.get_subscription_count() == 1 for p in pubs))
    for p in pubs:
        for i in range(1000):
            p.publish(Int32(data=i))
    for p in pubs:
        assert p.wait_for_all_acked(rclpy.duration.Duration(seconds=10)), "the backlog did not reach the reader"
    node.create_timer(0.005, busy)
    node.create_timer(0.1, lambda: slow.append(time.monotonic()))
    _spin_until(ex, lambda: len(fast) >= 10, timeout=30.0)  # overdue from here on
    n0, m0 = len(slow), len(got)
    _spin_until(ex, lambda: len(fast) >= 260, timeout=60.0)  # 250 busy calls: at least 2 s, whatever the machine
    assert len(got) - m0 < 4 * 1000, "the backlog ran dry: the rounds were not long"
    # 20 or more of its 100 ms periods went by; before, it fired once a round (4 x 64 ticks, 2 s or more)
    assert len(slow) - n0 >= 8, (len(slow) - n0, len(fast), len(got) - m0)
