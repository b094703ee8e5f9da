"""The serial bridge against the emulated board, over a real pseudo-terminal."""

import os
import time

import numpy as np
import pytest

from plant_sim import protocol as p
from plant_sim.emulator import RobotEmulator, RobotSpec
from plant_sim.serial_backend import HardwareError, SerialBackend


@pytest.fixture
def board():
    emu = RobotEmulator(RobotSpec(seed=1)).start()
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
        assert hw.stats.board_flags & p.BAD_FRAME_SEEN
    finally:
        hw.close()


def test_the_board_holds_and_flags_when_commands_stop(board):
    hw = SerialBackend(board.port, 4)
    try:
        for _ in range(100):
            hw.write([0.3] * 4)
            hw.wait_for_sensor()
        assert not hw.stats.board_flags & p.COMMAND_TIMEOUT
        time.sleep(0.5)  # > the 250 ms command timeout
        hw.wait_for_sensor()
        assert hw.stats.board_flags & p.COMMAND_TIMEOUT
        np.testing.assert_allclose(hw.read().resting_length, [0.3] * 4, atol=0.01)  # held at the last command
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


def test_commands_are_clamped_to_the_actuator_range(board):
    hw = SerialBackend(board.port, 4)
    try:
        np.testing.assert_allclose(hw.angles_for([5.0, -5.0, 0.5, 0.2]), [0.0, 6.0, 0.0, 6.0], atol=1e-12)
    finally:
        hw.close()


# ----------------------------------------------------------------------------- end to end
import json  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402

EXE = os.path.join(os.path.dirname(sys.executable), "caterpillar")


class EmulatorProcess:
    def __init__(self, *args):
        self.proc = subprocess.Popen([EXE, "emulate-robot", *args], stdout=subprocess.PIPE,
                                     stderr=subprocess.DEVNULL, text=True)
        self.port = self.proc.stdout.readline().strip()
        assert self.port.startswith("/dev/"), self.port

    def stop(self):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()


def launch_robot(config, port, domain, log_dir, *extra, duration="15"):
    return subprocess.run([EXE, "launch", "--config", config, "--hardware", port, "--duration", duration,
                           "--domain", str(domain), "--log-dir", str(log_dir), "--json", *extra],
                          capture_output=True, text=True, timeout=180)


@pytest.mark.ros
@pytest.mark.parametrize("config,tape", [("robot_crawling", []), ("robot_inching", ["--tape"])])
def test_the_robot_moves_forward_with_an_anterograde_wave_and_is_recorded(config, tape, ros_domain, tmp_path):
    from caterpillar_bringup.bag import reader

    emu = EmulatorProcess(*tape)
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


@pytest.mark.ros
def test_a_killed_board_is_a_clear_error_and_the_recording_is_intact(ros_domain, tmp_path):
    from caterpillar_bringup.bag import reader

    emu = EmulatorProcess()
    bag = tmp_path / "cut.mcap"
    proc = subprocess.Popen([EXE, "launch", "--config", "robot_crawling", "--hardware", emu.port, "--duration", "60",
                             "--domain", str(ros_domain), "--log-dir", str(tmp_path), "--record", str(bag)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        from tests.test_graph import wait_for_line

        wait_for_line(tmp_path / "plant.log", "graph complete")
        time.sleep(3.0)
        emu.proc.kill()
        _, err = proc.communicate(timeout=60)
    finally:
        emu.stop()
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode != 0
    assert f"board on {emu.port} silent" in err or emu.port in err, err
    info = reader.info(bag)  # complete: the recorder was stopped cleanly
    assert info.topics["/caterpillar/body/state"].count > 100


@pytest.mark.ros
def test_a_board_with_the_wrong_segment_count_is_refused_by_the_launcher(ros_domain, tmp_path):
    emu = EmulatorProcess("--segments", "3")
    try:
        out = launch_robot("robot_crawling", emu.port, ros_domain, tmp_path, duration="3")
    finally:
        emu.stop()
    assert out.returncode != 0
    assert "reports 3 segments, the configuration has 4" in out.stderr.strip().splitlines()[-1]


def test_calibrate_measures_the_offsets_at_rest(tmp_path):
    emu = EmulatorProcess("--noise", "0")
    try:
        out = subprocess.run([EXE, "calibrate", emu.port, "--out", str(tmp_path / "cal.yaml"), "--seconds", "0.5"],
                             capture_output=True, text=True, timeout=60)
    finally:
        emu.stop()
    assert out.returncode == 0, out.stderr
    from plant_sim.serial_backend import Calibration

    cal = Calibration.load(str(tmp_path / "cal.yaml"), 4)
    np.testing.assert_allclose(cal.offset, [2048.0] * 4, atol=1.0)  # the emulator's true offset
