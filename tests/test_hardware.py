"""The serial bridge against the emulated board, over a real pseudo-terminal."""

import contextlib
import os
import time

import numpy as np
import pytest

from plant_sim import protocol as p
from plant_sim.emulator import RobotEmulator, RobotSpec
from plant_sim.serial_backend import HardwareError, IncompatibleBoard, LinkLost, SerialBackend
from segment_controller.period import CAP


@pytest.fixture
def board():
    emu = RobotEmulator(RobotSpec(seed=1, backdrive=0.0)).start()  # a rigid motor: PD alone sets the angle
    yield emu
    emu.stop()


def test_handshake_and_command_reaches_the_motors(board):
    hw = SerialBackend(board.port, 4)
    try:
        assert hw.ack.n_segments == 4 and hw.ack.protocol_version == p.VERSION
        target = np.array([0.45, 0.40, 0.35, 0.30])  # resting lengths (cm)
        for _ in range(60):  # 0.3 s at 200 Hz
            hw.write(target)
            hw.wait_for_sensor()
        r = hw.read()
        np.testing.assert_allclose(r.resting_length, target, atol=0.01)  # PD converged on the angles
        assert np.all(np.isfinite(r.segment_shear)) and np.all(np.isfinite(r.position))
        assert hw.decoder.bad_frames == 0
    finally:
        hw.close()


def test_a_board_with_the_wrong_segment_count_is_refused():
    emu = RobotEmulator(RobotSpec(n_segments=3)).start()
    try:
        with pytest.raises(HardwareError, match="reports 3 segments, the configuration has 4"):
            SerialBackend(emu.port, 4)
    finally:
        emu.stop()


def test_corrupted_bytes_are_counted_and_dropped_and_the_link_goes_on(board):
    hw = SerialBackend(board.port, 4)
    try:
        hw.wait_for_sensor()
        os.write(board.master, b"\xa5\x5a\x01\x11\x05\x00\x10\x00" + b"\xff" * 20)  # a bad frame towards the host
        hw.port.write(p.encode(p.COMMAND, 9, p.pack_command([1.0, 1.0, 1.0, 1.0]))[:-1] + b"\x00")  # bad CRC to the board
        for _ in range(20):
            hw.write([0.4] * 4)
            hw.wait_for_sensor()
        assert hw.decoder.bad_frames >= 1
        assert board.decoder.bad_frames >= 1
        # the board reports its count in STATUS, after every sensor_rate_hz SENSOR frames (once a second at
        # its pace): two such periods, counted in frames, whatever this machine's pace
        for _ in range(2 * board.spec.sensor_rate_hz):
            if hw.stats.board_bad_frames >= 1:
                break
            hw.write([0.4] * 4)
            hw.wait_for_sensor()
        assert hw.stats.board_bad_frames >= 1
    finally:
        hw.close()


def test_the_board_holds_and_flags_when_commands_stop(board):
    hw = SerialBackend(board.port, 4)
    try:
        for _ in range(100):
            hw.write([0.3] * 4)
            hw.wait_for_sensor()
        assert not hw.stats.board_flags & p.COMMAND_TIMEOUT
        # no command for longer than the 250 ms timeout: the flag comes with one of the next frames,
        # as soon as the board has run that long (frames, not this machine's clock: a starved board
        # sends the frames it had queued first); 400 frames are 2 s of the board at 200 Hz
        for _ in range(400):
            hw.wait_for_sensor()
            if hw.stats.board_flags & p.COMMAND_TIMEOUT:
                break
        assert hw.stats.board_flags & p.COMMAND_TIMEOUT
        np.testing.assert_allclose(hw.read().resting_length, [0.3] * 4, atol=0.01)  # held at the last command
    finally:
        hw.close()


def test_a_board_that_stops_reading_never_blocks_the_bridge(board):
    """Its commands are kept while the line takes none, up to UNSENT_LIMIT, then the link is lost naming
    the port (a blocking write would wait for the board for ever)."""
    from plant_sim.serial_backend import UNSENT_LIMIT

    hw = SerialBackend(board.port, 4)
    try:
        hw.wait_for_sensor()
        board._stop.set()  # the board's loop ends: nobody reads the line any more
        board.thread.join()
        frame = len(p.encode(p.COMMAND, 0, p.pack_command([0.4] * 4)))
        # the kernel takes about 68 kB (its 64 kB of tty buffers and the 4 kB line buffer) first
        with pytest.raises(HardwareError, match=f"board on {board.port} takes no bytes"):
            for _ in range((80_000 + UNSENT_LIMIT) // frame):
                hw.write([0.4] * 4)
    finally:
        hw.close()


def test_a_silent_board_is_an_error_naming_the_port(board):
    hw = SerialBackend(board.port, 4, sensor_timeout=0.2)
    try:
        hw.wait_for_sensor()
        board._stop.set()
        board.thread.join()
        with pytest.raises(HardwareError, match=f"board on {board.port} silent"):
            for _ in range(100):
                hw.update(0.01)
                time.sleep(0.01)
    finally:
        hw.close()


def test_the_tendon_back_drives_the_motor_by_the_predicted_droop():
    # holding angle a against the body's push-back k * (L_bar - l) with l = L_bar - r * a, the PD settles
    # where kp * (a_cmd - a) = backdrive * r * k * r * a:  a = a_cmd / (1 + backdrive * k * r^2 / kp)
    spec = RobotSpec(seed=1, noise=0.0, backdrive=400.0)
    emu = RobotEmulator(spec).start()
    hw = SerialBackend(emu.port, 4)
    try:
        a_cmd = 4.0
        # until the encoders have settled: 100 frames in a row (0.5 s of the board) without a change,
        # counted in the board's frames (a starved board sends the frames it had queued first)
        prev, still = None, 0
        for _ in range(4000):  # 20 s of the board at most; a PD settles in well under 1 s
            hw.write([spec.L_bar - spec.radius * a_cmd] * 4)
            angles = np.array(hw.wait_for_sensor().angles)
            still = still + 1 if prev is not None and np.max(np.abs(angles - prev)) < 1e-5 else 0
            prev = angles
            if still >= 100:
                break
        k = emu.body.params.k
        predicted = a_cmd / (1 + spec.backdrive * k * spec.radius ** 2 / spec.kp)  # 2.0 rad
        np.testing.assert_allclose(hw.sensor.angles, [predicted] * 4, atol=0.05)
    finally:
        hw.close()
        emu.stop()


def test_relaxed_motors_let_the_body_spring_back_to_full_length():
    spec = RobotSpec(seed=1, noise=0.0, relax_on_timeout=True)
    emu = RobotEmulator(spec).start()
    hw = SerialBackend(emu.port, 4)
    try:
        for _ in range(100):
            hw.write([0.3] * 4)
            hw.wait_for_sensor()
        held = hw.read().resting_length
        assert np.all(held < 0.33)  # contracted
        # > the 250 ms command timeout: the motors relax and the tendon unwinds them; with no torque the
        # angle decays as d(a)/dt = -(backdrive * k * r^2 / kd) a, a time constant of 2 s here
        time.sleep(1.5)
        for _ in range(50):  # past the frames the pty buffered while nobody read
            hw.wait_for_sensor()
        assert hw.stats.board_flags & p.COMMAND_TIMEOUT
        assert np.all(hw.read().resting_length > held + 0.05), (held, hw.read().resting_length)
    finally:
        hw.close()
        emu.stop()


def drive(hw, seconds: float, until=lambda: False) -> bool:
    """Command and update at about 100 Hz, as the plant does, riding out LinkLost, until `until()`
    holds (True) or `seconds` pass (False); any other HardwareError propagates."""
    deadline = time.monotonic() + seconds
    while not until():
        if time.monotonic() > deadline:
            return False
        with contextlib.suppress(LinkLost):
            hw.write([0.4] * 4)
            hw.update(0.01)
        time.sleep(0.01)
    return True


def unplugged(tmp_path, reconnect_timeout: float):
    """A reconnecting bridge to a board on a stable path, once that board is gone (unplugged)."""
    link = str(tmp_path / "robot")
    first = RobotEmulator(RobotSpec(seed=1), link=link).start()
    hw = SerialBackend(link, 4, reconnect_timeout=reconnect_timeout, sensor_timeout=0.2)
    hw.wait_for_sensor()
    first.stop()
    return link, hw


def test_a_board_that_comes_back_on_the_same_path_is_reconnected(tmp_path):
    link, hw = unplugged(tmp_path, reconnect_timeout=5.0)
    second = None
    try:
        assert not os.path.exists(link)  # the pty and the path are gone
        with pytest.raises(LinkLost, match="reconnecting"):
            for _ in range(100):
                hw.write([0.4] * 4)
                hw.update(0.01)
                time.sleep(0.01)
        time.sleep(0.5)
        second = RobotEmulator(RobotSpec(seed=2), link=link).start()  # plugged in again: a new pty
        assert drive(hw, 4.0, until=lambda: hw.connected), "not reconnected"
        assert hw.stats.reconnects == 1 and hw.stats.down_s >= 0.5
        for _ in range(20):
            hw.write([0.4] * 4)
            hw.wait_for_sensor()
        assert second.commands >= 20  # the new board is the one driven
        assert np.all(np.isfinite(hw.read().segment_shear))
        assert hw.decoder.lost_frames == 0  # the sequence restarts with the new board: not counted as lost
    finally:
        hw.close()
        if second is not None:
            second.stop()


def test_a_board_that_does_not_come_back_in_time_is_an_error(tmp_path):
    link, hw = unplugged(tmp_path, reconnect_timeout=0.6)
    try:
        with pytest.raises(HardwareError, match=f"{link}.*not back within 0.6 s") as err:
            drive(hw, 5.0)
        assert not isinstance(err.value, LinkLost)
    finally:
        hw.close()


def test_a_board_that_comes_back_with_another_segment_count_is_refused(tmp_path):
    link, hw = unplugged(tmp_path, reconnect_timeout=5.0)
    other = None
    try:
        other = RobotEmulator(RobotSpec(n_segments=3), link=link).start()
        with pytest.raises(IncompatibleBoard, match="reports 3 segments"):
            drive(hw, 4.0)
    finally:
        hw.close()
        if other is not None:
            other.stop()


def test_commands_are_clamped_to_the_actuator_range(board):
    hw = SerialBackend(board.port, 4)
    try:
        np.testing.assert_allclose(hw.angles_for([5.0, -5.0, 0.5, 0.2]), [0.0, 6.0, 0.0, 6.0], atol=1e-12)
    finally:
        hw.close()


def test_rest_brings_every_motor_back_to_its_rest_angle_and_says_so():
    board = RobotEmulator(RobotSpec(seed=1, backdrive=0.0)).start()
    hw = SerialBackend(board.port, 4)
    try:
        contracted = np.array([0.3, 0.25, 0.3, 0.25])  # 4 and 5 rad of pulley
        for _ in range(60):
            hw.write(contracted)
            hw.wait_for_sensor()
        assert board.angle.min() > 3.5  # the emulated motors (ground truth) wound the tendons
        said = hw.rest()
        assert np.abs(board.angle).max() < 0.1, board.angle  # back at 0 rad: full length, no tension
        assert said.startswith(f"motors at rest on {board.port}"), said
        board.stop()  # a board that is gone cannot be commanded: rest says so, and does not raise
        said = hw.rest(timeout=0.2)
        assert said.startswith("motors not commanded to rest") or "from it after" in said, said
    finally:
        hw.close()
        if board.thread is not None and board.thread.is_alive():
            board.stop()


# ----------------------------------------------------------------------------- end to end
import json  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402

EXE = os.path.join(os.path.dirname(sys.executable), "caterpillar")


def _as_a_board() -> None:
    """The emulated board stands for a microcontroller, which has a core of its own: on a machine that
    the tests load (or beside a CPU hog) it must not starve past the link watchdog, as no real board
    would. As root it runs at a raised priority (nice -10); elsewhere as it is."""
    if os.geteuid() == 0:
        os.setpriority(os.PRIO_PROCESS, 0, -10)


class EmulatorProcess:
    def __init__(self, *args):
        self.proc = subprocess.Popen([EXE, "emulate-robot", *args], stdout=subprocess.PIPE,
                                     stderr=subprocess.DEVNULL, text=True, preexec_fn=_as_a_board)
        self.port = self.proc.stdout.readline().strip()
        if not os.path.realpath(self.port).startswith("/dev/pts/"):
            self.proc.kill()
            raise AssertionError(f"emulate-robot printed {self.port!r}, not a pty")

    def stop(self):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()


# The emulated line is a pty, and Linux delivers a tty's bytes from a kernel worker that a machine
# busy with another ROS graph (the suite's other worker) can leave unscheduled for seconds. So the
# runs over it are marked `alone` (make test runs them after the rest, one at a time), and they hold
# the board for 2 s of silence; the 0.5 s default is tested on its own
# (test_a_silent_board_is_an_error_naming_the_port).
LINK_TIMEOUT = "2"


def _robot_command(config, port, domain, log_dir, extra, duration) -> list[str]:
    return [EXE, "launch", "--config", config, "--hardware", port, "--duration", str(duration),
            "--link-timeout", LINK_TIMEOUT, "--domain", str(domain), "--log-dir", str(log_dir), "--json", *extra]


def launch_robot(config, port, domain, log_dir, *extra, duration="15"):
    return subprocess.run(_robot_command(config, port, domain, log_dir, extra, duration),
                          capture_output=True, text=True, timeout=180)


def start_robot(config, port, domain, log_dir, *extra, duration="15") -> subprocess.Popen:
    """`launch_robot` without waiting for it."""
    return subprocess.Popen(_robot_command(config, port, domain, log_dir, extra, duration),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.alone
@pytest.mark.ros
@pytest.mark.parametrize("config", ["robot_crawling", "robot_inching"])
def test_the_robot_moves_forward_with_an_anterograde_wave_and_is_recorded(config, ros_domain, tmp_path):
    from caterpillar_bringup.bag import reader

    emu = EmulatorProcess("--config", config)  # the same config on both sides: inching tapes segments 1-2
    try:
        bag = tmp_path / "robot.mcap"
        # 30 s: the first ~10 s are the transient from random initial phases (fig. 7)
        out = launch_robot(config, emu.port, ros_domain, tmp_path, "--record", str(bag), duration="30")
        assert out.returncode == 0, out.stderr
    finally:
        emu.stop()
    s = json.loads(out.stdout)
    assert s["distance_cm"] > 0.3 and s["speed_cm_s"] > 0, s  # ground truth from the emulated body
    assert s["phase_lag_rad"] > 0 and sum(v > 0 for v in s["pair_lags_rad"]) >= 2  # rear leads
    assert s["realtime"]["bad_frames"] <= 1  # at most a frame cut by opening the port mid-stream
    info = reader.info(bag)
    assert info.topics["/caterpillar/body/state"].count >= 1000
    assert info.topics["/caterpillar/segment_3/shear"].count >= 1000


@pytest.mark.alone
@pytest.mark.ros
def test_corrupted_bytes_on_the_line_are_counted_and_the_run_goes_on(ros_domain, tmp_path):
    emu = EmulatorProcess("--corrupt-every", "25")
    try:
        out = launch_robot("robot_crawling", emu.port, ros_domain, tmp_path, duration="6")
    finally:
        emu.stop()
    assert out.returncode == 0, out.stderr
    s = json.loads(out.stdout)
    assert s["realtime"]["bad_frames"] > 10 and s["distance_cm"] > 0


@pytest.mark.alone
@pytest.mark.ros
def test_a_killed_board_is_a_clear_error_and_the_recording_is_intact(probe, ros_domain, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    from caterpillar_bringup.bag import reader

    statuses = []
    probe.node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: statuses.extend(m.status), 100)

    emu = EmulatorProcess()
    bag = tmp_path / "cut.mcap"
    proc = subprocess.Popen([EXE, "launch", "--config", "robot_crawling", "--hardware", emu.port, "--duration", "60",
                             "--link-timeout", LINK_TIMEOUT, "--domain", str(ros_domain), "--log-dir", str(tmp_path), "--record", str(bag)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        from tests.helpers import wait_for_line

        wait_for_line(tmp_path / "plant.log", "graph complete")
        time.sleep(3.0)
        emu.proc.kill()
        probe.spin_until(lambda: proc.poll() is not None, 60)
        _, err = proc.communicate(timeout=60)
    finally:
        emu.stop()
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode != 0
    assert f"board on {emu.port} silent" in err or emu.port in err, err
    info = reader.info(bag)  # complete: the recorder was stopped cleanly
    assert info.topics["/caterpillar/body/state"].count > 100
    # error processing: the plant said why on /diagnostics, at ERROR, and ended Finalized
    errors = [s for s in statuses if s.name.startswith("/caterpillar/plant") and s.level == DiagnosticStatus.ERROR]
    assert errors and emu.port in errors[-1].message and "error" in errors[-1].message, statuses[-3:]
    assert {kv.key: kv.value for kv in errors[-1].values}["state"] == "error"
    assert "error processing at tick" in (tmp_path / "plant.log").read_text()


@pytest.mark.alone
@pytest.mark.ros
def test_with_reconnect_a_board_restarted_mid_run_is_found_again_and_the_run_goes_on(ros_domain, tmp_path):
    from caterpillar_bringup.bag import reader
    from tests.helpers import wait_for_line

    link = str(tmp_path / "robot")
    emu = EmulatorProcess("--link", link)
    assert emu.port == link
    bag = tmp_path / "reconnect.mcap"
    proc = subprocess.Popen([EXE, "launch", "--config", "robot_crawling", "--hardware", link, "--reconnect", "10",
                             "--link-timeout", LINK_TIMEOUT, "--duration", "12", "--domain", str(ros_domain), "--log-dir", str(tmp_path),
                             "--record", str(bag), "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    again = None
    try:
        wait_for_line(tmp_path / "plant.log", "graph complete")
        time.sleep(3.0)
        emu.proc.kill()  # SIGKILL: the path is left dangling, as an unplugged board's would be stale
        time.sleep(1.5)
        again = EmulatorProcess("--link", link, "--seed", "7")
        out, err = proc.communicate(timeout=90)
    finally:
        for e in (emu, again):
            if e is not None:
                e.stop()
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    rt = json.loads(out)["realtime"]
    assert rt["reconnects"] == 1 and rt["link_down_ticks"] >= 100, rt  # >= 1 s of 10 ms ticks
    log = (tmp_path / "plant.log").read_text()
    assert "reconnecting" in log and "back (reconnect 1)" in log
    from mcap.reader import make_reader  # an independent reader
    from mcap_ros2.decoder import DecoderFactory

    with open(bag, "rb") as fh:
        ticks = [m.tick for _, _, _, m in make_reader(fh, decoder_factories=[DecoderFactory()])
                 .iter_decoded_messages(topics=["/caterpillar/body/state"])]
    # a late callback on a busy machine steps a few periods at once (PeriodClock): an outage is longer
    gaps = [(a, b) for a, b in zip(ticks, ticks[1:]) if b - a > CAP]
    assert len(gaps) == 1 and gaps[0][1] - gaps[0][0] > 100, gaps  # one outage, then the run went on
    assert sum(t < gaps[0][0] for t in ticks) > 100 and sum(t > gaps[0][1] for t in ticks) > 300
    assert reader.info(bag).topics["/caterpillar/segment_0/shear"].count == len(ticks)
    assert all(b > a for a, b in zip(ticks, ticks[1:]))


@pytest.mark.alone
@pytest.mark.ros
def test_a_robot_deactivated_mid_run_rests_its_motors_and_goes_on_when_activated(probe, ros_domain, tmp_path):
    """A pause of a hardware run through the plant's lifecycle services, as `ros2 lifecycle set` makes
    it: the motors (the emulated board's own angles) go to rest and the body's states stop; activated
    again, the run goes on; Ctrl-C then rests the motors once more."""
    from tests.conftest import UNTIL_STOPPED
    from tests.helpers import BodyStates, LifecycleCli, wait_for_line

    states = BodyStates(probe)
    emu = RobotEmulator(RobotSpec(seed=2)).start()
    proc = start_robot("robot_crawling", emu.port, ros_domain, tmp_path, duration=UNTIL_STOPPED)
    try:
        wait_for_line(tmp_path / "plant.log", "graph complete")
        cli = LifecycleCli(probe)
        probe.spin_until(lambda: states.tick >= 300 and emu.angle.max() > 1.0, 60)  # 3 s in, a segment contracted
        assert cli.set("deactivate") and cli.state() == "inactive"
        assert np.abs(emu.angle).max() < 0.1, emu.angle  # every pulley back at 0 rad
        paused = states.tick
        t_end = time.monotonic() + 1.0
        probe.spin_until(lambda: time.monotonic() > t_end, 5)
        assert states.tick <= paused + 2, (paused, states.tick)  # no more states (but those already sent)
        assert cli.set("activate") and cli.state() == "active"
        probe.spin_until(lambda: states.tick >= paused + 200 and emu.angle.max() > 1.0, 60)  # driving again
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
        emu.stop()
    assert proc.returncode == 130, err
    assert json.loads(out)["stopped"] is True
    assert np.abs(emu.angle).max() < 0.1, emu.angle  # the shutdown transition rested the motors too
    log = (tmp_path / "plant.log").read_text()
    assert f"motors at rest on {emu.port}" in log.split("inactive at tick")[1].splitlines()[0], log
    assert f"motors at rest on {emu.port}" in log and "shutting down at tick" in log, log


@pytest.mark.alone
@pytest.mark.ros
def test_a_killed_plant_is_respawned_reconnects_to_the_board_and_the_run_goes_on(probe, ros_domain, tmp_path):
    from caterpillar_bringup.net import shm
    from tests.helpers import BodyStates, domain_ports, plant_pid, wait_for_line

    states = BodyStates(probe)
    emu = EmulatorProcess()
    proc = start_robot("robot_crawling", emu.port, ros_domain, tmp_path, "--respawn", duration="12")
    try:
        wait_for_line(tmp_path / "plant.log", "graph complete")
        probe.spin_until(lambda: states.tick >= 300, 60)
        killed = plant_pid(tmp_path)
        killed_ports = domain_ports(shm.listened_ports(killed), ros_domain)
        os.kill(killed, signal.SIGKILL)
        killed_at = states.tick
        probe.spin_until(lambda: states.tick > killed_at + 100 or proc.poll() is not None, 60)
        gap = states.longest_silence()  # the plant's outage
        respawned_ports = domain_ports(shm.listened_ports(plant_pid(tmp_path)), ros_domain)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
        emu.stop()
    assert proc.returncode == 0, err
    assert "the plant exited with status -9; respawning it from tick" in err, err
    log = (tmp_path / "plant.log").read_text()
    assert log.count("configured: 5 masses on " + emu.port) == 2, log  # the board handshaked and checked again
    assert f"({emu.port} starts again)" in log, log
    assert json.loads(out)["final_tick"] > killed_at + 200  # and drove the robot on
    # the new participant listens on ports of its own, not on the shared-memory ports the killed one left behind
    assert killed_ports and respawned_ports and not killed_ports & respawned_ports, (killed_ports, respawned_ports)
    print(f"plant respawned: no body state for {gap:.2f} s (killed at tick {killed_at}); "
          f"shared-memory ports {sorted(killed_ports)} then {sorted(respawned_ports)}")


@pytest.mark.ros
def test_a_board_with_the_wrong_segment_count_is_refused_by_the_launcher(ros_domain, tmp_path):
    emu = EmulatorProcess("--segments", "3")
    try:
        out = launch_robot("robot_crawling", emu.port, ros_domain, tmp_path, duration="3")
    finally:
        emu.stop()
    assert out.returncode != 0
    assert "reports 3 segments, the configuration has 4" in out.stderr.strip().splitlines()[-1]


@pytest.mark.alone  # its clauses time the emulator (round trips under 50 ms, rates within 10 %): a CPU of its own
def test_check_board_passes_the_emulator_and_stops_the_link_removing_its_path(tmp_path):
    link = str(tmp_path / "robot")
    emu = EmulatorProcess("--link", link)
    try:
        # the emulator is a Python process on this shared machine: the protocol's 50 ms p99 round trip is a
        # board's bound, not the emulator's (p50 1 ms, and a stall of 60 ms seen under load); every HELLO answered
        # within 200 ms is still checked
        out = subprocess.run([EXE, "check-board", link, "--json", "--round-trip-ms", "200"], capture_output=True,
                             text=True, timeout=60)
    finally:
        emu.proc.terminate()  # SIGTERM: a clean stop, as Ctrl-C
        emu.proc.wait(timeout=10)
    assert out.returncode == 0, out.stdout + out.stderr
    checks = {c["name"]: c for c in json.loads(out.stdout)}
    assert {"handshake", "command applied", "clamping", "bad frame ignored", "command timeout", "status",
            "stream clean"} <= set(checks)
    assert all(c["ok"] is not False for c in checks.values()), checks
    assert "flag after 2" in checks["command timeout"]["detail"]  # ~250 ms, the emulator's timeout
    assert not os.path.lexists(link)  # the emulator removed its path on SIGTERM


def test_check_board_fails_a_board_that_garbles_its_frames_or_has_another_segment_count():
    from plant_sim.board_check import check_board

    emu = RobotEmulator(RobotSpec(corrupt_every=10)).start()
    try:
        checks = {c.name: c for c in check_board(emu.port, 4)}
    finally:
        emu.stop()
    assert checks["handshake"].ok and "stream clean" in checks, checks  # HELLO is repeated: one lost ACK is no failure
    assert checks["stream clean"].ok is False
    emu = RobotEmulator(RobotSpec(n_segments=3)).start()
    try:
        out = subprocess.run([EXE, "check-board", emu.port], capture_output=True, text=True, timeout=60)
    finally:
        emu.stop()
    assert out.returncode == 1
    assert out.stdout.startswith("FAIL  handshake") and "reports 3 segments" in out.stdout
    assert "fails 1 of 1 checks: handshake" in out.stderr
    out = subprocess.run([EXE, "check-board", "/dev/null", "--round-trip-ms", "-5"], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 2 and "--round-trip-ms must be positive" in out.stderr, out.stderr


def test_emulate_robot_takes_its_body_from_a_config_and_names_a_bad_one():
    proc = subprocess.Popen([EXE, "emulate-robot", "--config", "robot_inching"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        port = proc.stdout.readline().strip()
        assert port.startswith("/dev/pts/"), port
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    assert "4-segment board" in err and "grip per mass: 10 0 0 10 10" in err  # tape on segments 1 and 2
    out = subprocess.run([EXE, "emulate-robot", "--config", "no_such_robot"], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 2 and "no_such_robot" in out.stderr and "Traceback" not in out.stderr


def test_calibrate_measures_the_offsets_at_rest_even_after_the_body_was_contracted(tmp_path):
    emu = EmulatorProcess("--noise", "0")
    try:
        hw = SerialBackend(emu.port, 4)  # contract the body first, as a run ends: it must be let out and settle
        for _ in range(100):
            hw.write([0.3] * 4)
            hw.wait_for_sensor()
        hw.close()
        out = subprocess.run([EXE, "calibrate", emu.port, "--out", str(tmp_path / "cal.yaml"), "--seconds", "0.5"],
                             capture_output=True, text=True, timeout=60)
    finally:
        emu.stop()
    assert out.returncode == 0, out.stderr
    from plant_sim.serial_backend import Calibration

    cal = Calibration.load(str(tmp_path / "cal.yaml"), 4)
    np.testing.assert_allclose(cal.offset, [2048.0] * 4, atol=1.0)  # the emulator's true offset
