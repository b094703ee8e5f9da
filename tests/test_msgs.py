"""caterpillar_msgs: the interfaces as installed in the venv.

- each message / service type imports, has exactly the documented fields, and
  round-trips through CDR serialization (rclpy.serialization);
- the package is registered in the ament index (what ROS 2 tools look up);
- the venv is self-sufficient: its python imports and serializes the messages with
  an empty environment (no AMENT_PREFIX_PATH, LD_LIBRARY_PATH, PYTHONPATH);
- a SegmentPhase published in this process reaches a subscriber in another
  process over DDS (Fast DDS), on a private ROS_DOMAIN_ID.
"""
from __future__ import annotations

import json
import math
import os
import queue
import subprocess
import sys
import textwrap
import threading
import time

import pytest
from builtin_interfaces.msg import Time
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Header

from caterpillar_msgs.msg import BodyState, SegmentPhase, SegmentShear
from caterpillar_msgs.srv import SetGrip


def _header(sec: int = 12, nanosec: int = 345_000_000, frame: str = 'caterpillar') -> Header:
    return Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=frame)


def _round_trip(msg):
    data = serialize_message(msg)
    assert isinstance(data, bytes)
    assert len(data) > 4  # CDR encapsulation header + payload
    back = deserialize_message(data, type(msg))
    assert type(back) is type(msg)
    return data, back


# --- field layout: the interface is a contract between packages -------------------

EXPECTED_FIELDS = {
    SegmentPhase: {
        'header': 'std_msgs/Header', 'segment': 'uint32', 'tick': 'uint64',
        'theta': 'double', 'resting_length': 'double', 'run_id': 'string',
    },
    SegmentShear: {
        'header': 'std_msgs/Header', 'segment': 'uint32', 'tick': 'uint64', 'shear': 'double', 'run_id': 'string',
    },
    BodyState: {
        'header': 'std_msgs/Header', 'tick': 'uint64',
        'position': 'sequence<double>', 'velocity': 'sequence<double>',
        'alpha': 'sequence<double>', 'friction_coefficient': 'sequence<double>',
        'friction_force': 'sequence<double>', 'length': 'sequence<double>',
        'resting_length': 'sequence<double>', 'phase': 'sequence<double>', 'run_id': 'string',
        # the body with weight in its plane, after run_id: the older recordings end at run_id
        'height': 'sequence<double>', 'pitch': 'sequence<double>',
    },
    SetGrip.Request: {'mass': 'uint32', 'alpha': 'double'},
    SetGrip.Response: {'success': 'boolean', 'message': 'string', 'previous_alpha': 'double'},
}


@pytest.mark.parametrize('msg_type', list(EXPECTED_FIELDS), ids=lambda t: t.__qualname__)
def test_fields_are_as_documented(msg_type):
    assert msg_type.get_fields_and_field_types() == EXPECTED_FIELDS[msg_type]


# --- serialization round trips ------------------------------------------------------

def test_segment_phase_round_trip():
    msg = SegmentPhase(header=_header(), segment=7, tick=2**40 + 3,
                       theta=1.25 * math.pi, resting_length=2.875)
    _, back = _round_trip(msg)
    assert back == msg
    assert back.header.stamp.sec == 12 and back.header.stamp.nanosec == 345_000_000
    assert back.header.frame_id == 'caterpillar'
    assert back.segment == 7
    assert back.tick == 2**40 + 3
    assert back.theta == 1.25 * math.pi
    assert back.resting_length == 2.875


def test_segment_shear_round_trip():
    msg = SegmentShear(header=_header(sec=3, nanosec=1), segment=0, tick=99, shear=-0.03125)
    _, back = _round_trip(msg)
    assert back == msg
    assert (back.segment, back.tick, back.shear) == (0, 99, -0.03125)
    assert back.header.stamp.nanosec == 1


def test_body_state_round_trip():
    n = 13  # masses; n - 1 RTS segments
    pos = [0.5 * i for i in range(n)]
    msg = BodyState(
        header=_header(),
        tick=123456,
        position=pos,
        velocity=[-1.0 + 0.1 * i for i in range(n)],
        alpha=[0.0 if i % 3 else 1.5 for i in range(n)],
        friction_coefficient=[0.01 * i for i in range(n)],
        friction_force=[-(0.001 * i) for i in range(n)],
        length=[0.5] * (n - 1),
        resting_length=[0.4 + 0.01 * k for k in range(n - 1)],
        phase=[0.1 * k for k in range(n - 1)],
    )
    data, back = _round_trip(msg)
    assert back == msg
    assert back.tick == 123456
    assert list(back.position) == pos
    assert len(back.length) == len(back.resting_length) == n - 1
    assert list(back.alpha)[::3] == [1.5] * len(range(0, n, 3))
    # the payload carries 8 sequences of doubles: at least 8 bytes per element
    assert len(data) >= 8 * (5 * n + 3 * (n - 1))


def test_body_state_empty_sequences_round_trip():
    msg = BodyState(header=_header(), tick=0)
    _, back = _round_trip(msg)
    assert back == msg
    assert len(back.position) == 0 and len(back.resting_length) == 0


def test_set_grip_round_trip():
    req = SetGrip.Request(mass=11, alpha=0.75)
    _, back = _round_trip(req)
    assert back == req
    assert (back.mass, back.alpha) == (11, 0.75)

    res = SetGrip.Response(success=False, message='alpha must be >= 0', previous_alpha=2.5)
    _, back = _round_trip(res)
    assert back == res
    assert back.success is False
    assert back.message == 'alpha must be >= 0'
    assert back.previous_alpha == 2.5


def test_field_types_are_checked_when_asked():
    # Jazzy checks field types only with check_fields=True or ROS_PYTHON_CHECK_FIELDS=1
    # (scripts/env.sh sets the latter); without, a misspelt keyword is silently dropped.
    with pytest.raises(AssertionError):
        SegmentPhase(segment=-1, check_fields=True)  # uint32
    with pytest.raises(AssertionError):
        SetGrip.Request(mass=2**32, check_fields=True)
    with pytest.raises(AssertionError):
        SegmentShear(shaer=1.0, check_fields=True)  # misspelt field
    with pytest.raises((AssertionError, TypeError)):
        BodyState(position=[0.0, 'x'], check_fields=True)


# --- installation -------------------------------------------------------------------

def test_registered_in_ament_index():
    from ament_index_python import get_resource
    from ament_index_python.packages import get_package_share_directory

    content, _prefix = get_resource('rosidl_interfaces', 'caterpillar_msgs')
    entries = set(content.split())
    for name in ('msg/SegmentPhase.msg', 'msg/SegmentShear.msg', 'msg/BodyState.msg',
                 'srv/SetGrip.srv'):
        assert name in entries, f'{name} missing from the ament index: {sorted(entries)}'
    share = get_package_share_directory('caterpillar_msgs')
    assert os.path.isfile(os.path.join(share, 'msg', 'SegmentPhase.msg'))
    assert os.path.isfile(os.path.join(share, 'package.xml'))


def _in_wheels_venv() -> bool:
    if sys.prefix == sys.base_prefix:
        return False
    try:
        import ros_wheels_bootstrapper  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.mark.skipif(not _in_wheels_venv(), reason='only meaningful in the PyPI-wheels venv')
def test_venv_is_self_sufficient():
    """The venv python needs no environment at all to use the messages."""
    code = textwrap.dedent('''
        import os
        from rclpy.serialization import serialize_message, deserialize_message
        from caterpillar_msgs.msg import SegmentPhase
        m = SegmentPhase(segment=3, tick=5, theta=0.5)
        assert deserialize_message(serialize_message(m), SegmentPhase) == m
        print(os.environ.get('AMENT_PREFIX_PATH'))
    ''')
    env = {'PATH': '/usr/bin:/bin', 'HOME': os.environ.get('HOME', '/tmp')}
    proc = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == sys.prefix  # defaulted by caterpillar_venv.pth


# --- over DDS, across processes -------------------------------------------------------

_SUBSCRIBER = textwrap.dedent('''
    import json, sys, time
    import rclpy
    from caterpillar_msgs.msg import SegmentPhase

    deadline = time.monotonic() + float(sys.argv[1])
    rclpy.init()
    node = rclpy.create_node('test_msgs_listener')
    got = []
    node.create_subscription(SegmentPhase, '/caterpillar/segment_4/phase', got.append, 10)
    print('READY', flush=True)
    while not got and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    if not got:
        print('TIMEOUT', flush=True)
        sys.exit(2)
    m = got[0]
    print('MSG ' + json.dumps({
        'sec': m.header.stamp.sec, 'nanosec': m.header.stamp.nanosec,
        'frame_id': m.header.frame_id, 'segment': m.segment, 'tick': m.tick,
        'theta': m.theta, 'resting_length': m.resting_length,
    }), flush=True)
    import faulthandler
    faulthandler.dump_traceback_later(12, exit=True)  # a close that hangs says where
    node.destroy_node()
    rclpy.shutdown()
''')


@pytest.mark.ros
@pytest.mark.timeout(90)
def test_segment_phase_across_processes(ros_domain):
    import rclpy
    from rclpy.context import Context

    domain = ros_domain
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    child_timeout = 30.0
    child = subprocess.Popen([sys.executable, '-c', _SUBSCRIBER, str(child_timeout)],
                             env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
    lines: queue.Queue[str] = queue.Queue()

    def pump():
        for line in child.stdout:
            lines.put(line.rstrip('\n'))
        lines.put('EOF')

    threading.Thread(target=pump, daemon=True).start()

    context = Context()
    rclpy.init(context=context, domain_id=domain)
    received = None
    sent = {}
    try:
        node = rclpy.create_node('test_msgs_talker', context=context)
        pub = node.create_publisher(SegmentPhase, '/caterpillar/segment_4/phase', 10)
        deadline = time.monotonic() + child_timeout + 10.0
        tick = 0
        while received is None and time.monotonic() < deadline:
            msg = SegmentPhase(header=_header(sec=100 + tick, frame='segment_4'), segment=4,
                               tick=tick, theta=(0.1 * tick) % (2 * math.pi),
                               resting_length=0.5 + 0.001 * tick)
            sent[tick] = msg
            pub.publish(msg)
            tick += 1
            try:
                line = lines.get(timeout=0.05)
            except queue.Empty:
                continue
            if line.startswith('MSG '):
                received = json.loads(line[4:])
            elif line in ('TIMEOUT', 'EOF'):
                break
        # the listener ends first, while the talker is still there: its close then never waits on a
        # participant that has gone (a child once hung in its close past 15 s after the talker had ended)
        try:
            child.wait(timeout=15)
        except subprocess.TimeoutExpired:
            pass  # killed below
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
        if child.poll() is None:
            child.kill()
            child.wait()
    stderr = child.stderr.read()
    assert received is not None, f'subscriber got nothing on domain {domain}: {stderr}'
    assert child.returncode == 0, stderr
    want = sent[received['tick']]
    assert received == {
        'sec': want.header.stamp.sec, 'nanosec': want.header.stamp.nanosec,
        'frame_id': 'segment_4', 'segment': 4, 'tick': want.tick,
        'theta': want.theta, 'resting_length': want.resting_length,
    }
