"""The decentralized node graph: real node processes talking over DDS.

Every test runs `caterpillar launch` (the CLI, as a user would) on its own
ROS_DOMAIN_ID; probes are rclpy nodes in this process on the same domain.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from caterpillar_bringup import analysis, config, reference

EXE = os.path.join(os.path.dirname(sys.executable), "caterpillar")
pytestmark = pytest.mark.ros


def launch(*args, domain: int, log_dir: Path, timeout: float = 240, check: bool = True):
    cmd = [EXE, "launch", "--domain", str(domain), "--log-dir", str(log_dir), "--json", *args]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    if check:
        assert out.returncode == 0, out.stderr
    return out


def start_launch(*args, domain: int, log_dir: Path):
    cmd = [EXE, "launch", "--domain", str(domain), "--log-dir", str(log_dir), "--json", *args]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for_line(path: Path, needle: str, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and needle in path.read_text(errors="replace"):
            return
        time.sleep(0.05)
    raise AssertionError(f"{needle!r} never appeared in {path}")


@pytest.mark.parametrize("model,segments,duration", [
    ("model_ii", 4, 3.0), ("model_iii", 4, 3.0), ("model_ii", 12, 3.0), ("model_iii", 12, 3.0)])
def test_lockstep_graph_equals_the_reference_integrator(model, segments, duration, ros_domain, tmp_path):
    out = launch("--config", model, "--segments", str(segments), "--duration", str(duration), "--seed", "3",
                 domain=ros_domain, log_dir=tmp_path)
    graph = json.loads(out.stdout)
    cfg = config.load(model, {"segments": segments, "duration": duration, "seed": 3})
    ref = reference.simulate(cfg)
    np.testing.assert_allclose(graph["final_positions"], ref.final_x[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(graph["final_phases"], ref.final_theta[0], rtol=0, atol=1e-9)
    summary = analysis.summarize_trajectory(ref)
    assert graph["distance_cm"] == pytest.approx(summary["distance_cm"], abs=1e-9)
    assert graph["gait"] == summary["gait"]


def test_cli_launch_and_simulate_agree_on_the_done_when_run(ros_domain, tmp_path):
    args = ["--config", "model_ii", "--segments", "12", "--duration", "10"]
    graph = json.loads(launch(*args, domain=ros_domain, log_dir=tmp_path).stdout)
    sim = json.loads(subprocess.run([EXE, "simulate", *args, "--json"], capture_output=True, text=True,
                                    check=True, timeout=120).stdout)
    for key in ("distance_cm", "speed_cm_s", "phase_lag_rad"):
        assert graph[key] == pytest.approx(sim[key], abs=1e-9), key
    assert graph["gait"] == sim["gait"]
    np.testing.assert_allclose(graph["final_positions"], sim["final_positions"], rtol=0, atol=1e-9)


def test_a_missing_input_is_reported_with_topic_and_tick(ros_domain, tmp_path):
    # Miswire segment 1's front neighbour: it waits for tick 0 that never comes.
    out = launch("--config", "model_ii", "--segments", "5", "--duration", "5", "--input-timeout", "2",
                 "--remap", "segment_1:front/phase:=/nowhere/phase", domain=ros_domain, log_dir=tmp_path,
                 check=False, timeout=60)
    assert out.returncode != 0
    err = out.stderr.strip().splitlines()[-1]
    assert "tick" in err and ("segment_1" in err) and "Traceback" not in out.stderr, out.stderr


def test_bad_launch_values_are_refused_before_any_process_starts(tmp_path):
    for args, needle in ((["--domain", "233"], "--domain 233"), (["--set", "A=2"], "A=2"),
                         (["--nodes-per-process", "0", "--domain", "5"], "--nodes-per-process 0"),
                         (["--remap", "segment_99:phase:=x", "--domain", "5"], "segment_99")):
        t0 = time.monotonic()
        out = subprocess.run([EXE, "launch", "--log-dir", str(tmp_path), *args], capture_output=True, text=True,
                             timeout=60)
        assert out.returncode == 2, (args, out.stderr)
        assert needle in out.stderr and len(out.stderr.strip().splitlines()) == 1, out.stderr
        assert not (tmp_path / "plant.log").exists()
        assert time.monotonic() - t0 < 30


def _kill_segment_when_running(log_dir: Path, index: int, after_ticks_s: float = 1.0) -> threading.Thread:
    def kill():
        wait_for_line(log_dir / "plant.log", "graph complete")
        time.sleep(after_ticks_s)
        pattern = f"--index {index} --ros-args -r __ns:=/caterpillar --params-file {log_dir}/params.yaml"
        subprocess.run(["pkill", "-KILL", "-f", "--", pattern], check=True)
    th = threading.Thread(target=kill, daemon=True)
    th.start()
    return th


def test_a_dead_segment_fails_the_run_naming_it(ros_domain, tmp_path):
    proc = start_launch("--config", "model_ii", "--segments", "6", "--duration", "60", domain=ros_domain,
                        log_dir=tmp_path)
    killer = _kill_segment_when_running(tmp_path, 2)
    _, err = proc.communicate(timeout=120)
    killer.join()
    assert proc.returncode != 0
    assert "/caterpillar/segment_2 exited with status -9" in err, err
    time.sleep(0.5)
    left = subprocess.run(["pgrep", "-f", str(tmp_path)], capture_output=True, text=True).stdout.split()
    assert left == [], f"orphan processes: {left}"


def test_respawn_restarts_a_dead_segment_and_the_run_equals_the_reference(ros_domain, tmp_path):
    proc = start_launch("--config", "model_iii", "--segments", "6", "--duration", "20", "--respawn",
                        domain=ros_domain, log_dir=tmp_path)
    killer = _kill_segment_when_running(tmp_path, 2)
    out, err = proc.communicate(timeout=180)
    killer.join()
    assert proc.returncode == 0, err
    assert "segment_2 exited with status -9; respawning" in err
    assert "resumed at tick" in (tmp_path / "segment_2.log").read_text()
    graph = json.loads(out)
    ref = reference.simulate(config.load("model_iii", {"segments": 6, "duration": 20.0}))
    np.testing.assert_allclose(graph["final_positions"], ref.final_x[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(graph["final_phases"], ref.final_theta[0], rtol=0, atol=1e-9)


def test_ctrl_c_stops_everything(ros_domain, tmp_path):
    proc = start_launch("--config", "model_ii", "--segments", "6", "--duration", "600", domain=ros_domain,
                        log_dir=tmp_path)
    wait_for_line(tmp_path / "plant.log", "graph complete")
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    time.sleep(0.5)
    left = subprocess.run(["pgrep", "-f", str(tmp_path)], capture_output=True, text=True).stdout.split()
    assert left == [], f"orphan processes: {left}"
