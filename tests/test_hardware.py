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
