"""The centralized reference integrator and `caterpillar simulate`."""

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from caterpillar_bringup import analysis, config, reference


def test_deterministic_for_a_seed_and_different_across_seeds():
    cfg = config.load("model_ii", {"duration": 5.0})
    a, b = reference.simulate(cfg), reference.simulate(cfg)
    np.testing.assert_array_equal(a.final_x, b.final_x)
    np.testing.assert_array_equal(a.final_theta, b.final_theta)
    c = reference.simulate(cfg.replace(seed=1))
    assert not np.allclose(a.final_theta, c.final_theta)


def test_a_batch_equals_its_runs_alone():
    cfgs = [config.load(m, {"duration": 3.0}) for m in ("model_i", "model_iii")]
    cfgs.append(cfgs[0].replace(sigma=0.7, seed=4))
    batch = reference.simulate(cfgs)
    for r, cfg in enumerate(cfgs):
        alone = reference.simulate(cfg)
        np.testing.assert_allclose(batch.final_x[r], alone.final_x[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(batch.final_theta[r], alone.final_theta[0], rtol=0, atol=1e-12)


def test_control_tick_equal_to_physics_step_is_a_special_case():
    cfg = config.load("model_iii", {"duration": 2.0, "control_dt": 0.001})
    traj = reference.simulate(cfg)
    assert cfg.substeps == 1
    assert np.all(np.isfinite(traj.final_x))


def test_initial_state_is_at_rest_on_the_initial_resting_lengths():
    cfg = config.load("model_ii", {"duration": 0.01})
    traj = reference.simulate(cfg)
    th0 = reference.initial_phases(cfg)
    np.testing.assert_array_equal(traj.theta[0, 0], th0)
    l0 = np.diff(traj.x[0, 0])
    np.testing.assert_allclose(l0, 0.5 * (1 + 0.3 * (np.cos(th0) - 1)))


@pytest.mark.slow
def test_speed_ordering_of_the_three_models():
    # Section 2.5 / figure 4a: Model (iii) fastest, Model (i) slowest.
    cfgs = [config.load(m, {"duration": 150.0}) for m in ("model_i", "model_ii", "model_iii")]
    traj = reference.simulate(cfgs)
    speed = [analysis.summarize_trajectory(traj, r)["speed_cm_s"] for r in range(3)]
    assert 0 < speed[0] < speed[1] < speed[2]


def test_summary_of_a_known_trajectory():
    # Hand-made samples: the centre of mass moves 1 cm/s, the wave is a fixed 0.5 rad per pair.
    t = np.linspace(0, 10, 101)
    x = t[:, None] + np.arange(4)[None, :]
    theta = np.mod(3.0 * t[:, None] - 0.5 * np.arange(3)[None, :] + 2.0, 2 * math.pi)
    s = analysis.summarize(t, x, theta)
    assert s["distance_cm"] == pytest.approx(10.0)
    assert s["speed_cm_s"] == pytest.approx(1.0)
    assert s["phase_lag_rad"] == pytest.approx(1.0)
    assert s["pair_lags_rad"] == pytest.approx([0.5, 0.5])
    assert s["gait"] == "crawling"  # 0.5 rad per pair >= 0.15 pi
    assert analysis.classify(1.0, np.array([0.4, 0.5])) == "inching"
    assert analysis.classify(1.0, np.array([0.5, 0.5])) == "crawling"
    assert analysis.classify(1.0, np.array([-0.5, 0.1])) == "retrograde"
    assert analysis.classify(0.0, np.array([0.5, 0.5])) == "stalled"


def _caterpillar(*args, check=True):
    exe = os.path.join(os.path.dirname(sys.executable), "caterpillar")
    cmd = [exe] if os.path.exists(exe) else [sys.executable, "-m", "caterpillar_bringup.cli"]
    return subprocess.run(cmd + list(args), capture_output=True, text=True, timeout=120, check=check)


def test_cli_simulate_json_matches_the_library():
    out = _caterpillar("simulate", "--config", "model_iii", "--segments", "6", "--duration", "4",
                       "--seed", "2", "--set", "p=3", "--json")
    summary = json.loads(out.stdout)
    for key in ("distance_cm", "speed_cm_s", "phase_lag_rad", "gait", "final_positions", "final_phases"):
        assert key in summary
    cfg = config.load("model_iii", {"segments": 6, "duration": 4.0, "seed": 2, "p": 3.0})
    traj = reference.simulate(cfg)
    assert summary["final_positions"] == pytest.approx(list(traj.final_x[0]), abs=1e-12)
    assert len(summary["final_phases"]) == 5


@pytest.mark.parametrize("args,needle", [
    (["--set", "A=1.5"], "A=1.5"),
    (["--segments", "1"], "segments"),
    (["--config", "nowhere.yaml"], "nowhere.yaml"),
    (["--set", "m=-1"], "m=-1"),
])
def test_cli_errors_are_one_clear_line_and_exit_2(args, needle):
    out = _caterpillar("simulate", "--duration", "1", *args, check=False)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in out.stderr
