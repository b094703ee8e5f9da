"""The centralized reference integrator and `caterpillar simulate`."""

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from caterpillar_bringup.science import analysis, config, kernel, reference
from plant_sim import chain
from segment_controller import oscillator as osc


def literal_run(cfg, duration, record_every=None):
    """The schedule of reference.simulate written with the literal cores, one run, one numpy call per step:
    chain.advance (eq. 2.1-2.5 as printed) and oscillator.step_chain (eq. 2.6). The oracle of the compiled loop."""
    p, op = cfg.chain_params(), cfg.oscillator_params()
    theta = reference.initial_phases(cfg)
    state = chain.at_rest(osc.resting_length(theta, op))
    samples = [(state.x, theta)]
    for n in range(round(duration / cfg.control_dt)):
        L = osc.resting_length(theta, op)
        s = chain.segment_shear(chain.shear(state.x, state.v, p.alpha), cfg.shear_source)
        theta_next = osc.step_chain(theta, s, cfg.control_dt, op)
        state = chain.advance(state, L, p, cfg.substeps)
        theta = theta_next
        if record_every and (n + 1) % record_every == 0:
            samples.append((state.x, theta))
    return state, theta, samples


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


@pytest.mark.parametrize("name,overrides", [
    ("model_ii", {}),
    ("model_iii", {"feedback": "rescaled", "p": 3.0}),
    ("model_i", {"integrator": "semi_implicit_euler"}),
    ("robot_inching", {}),  # eq. 3.1, N = 5
    ("robot_crawling", {"shear_source": "front", "sigma": 2.0}),
    ("model_ii", {"shear_source": "mean", "masses": 7, "m": 0.5, "k": 80.0, "c": 0.5}),
    ("model_i", {"masses": 2, "initial_phase": "zero"}),  # one oscillator: no neighbours at all
    ("model_iii", {"control_dt": 0.001}),  # a control tick of one physics step
])
def test_the_compiled_loop_equals_the_literal_equations(name, overrides):
    cfg = config.load(name, {"duration": 3.0, **overrides})
    state, theta, _ = literal_run(cfg, 3.0)
    fast = reference.simulate(cfg)
    assert np.max(np.abs(state.x - state.x[0])) > 0.1  # the body moved: the comparison is not of a resting chain
    np.testing.assert_allclose(fast.final_x[0], state.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(fast.final_v[0], state.v, rtol=0, atol=1e-11)
    np.testing.assert_allclose(fast.final_theta[0], theta, rtol=0, atol=1e-12)


def test_the_samples_are_the_state_after_their_tick():
    cfg = config.load("model_ii", {"duration": 1.0, "seed": 5})
    fast = reference.simulate(cfg, record_dt=0.25)
    _, _, samples = literal_run(cfg, 1.0, record_every=25)
    np.testing.assert_allclose(fast.t, [0.0, 0.25, 0.5, 0.75, 1.0])
    assert fast.x.shape == (1, 5, 12) and fast.theta.shape == (1, 5, 11)
    for j, (x, th) in enumerate(samples):
        np.testing.assert_allclose(fast.x[0, j], x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fast.theta[0, j], th, rtol=0, atol=1e-12)


def test_threads_chunks_and_batch_order_do_not_change_a_run():
    # A run's numbers are its own: the same bits on one thread or several, in one call or in
    # progress-bar chunks, and wherever it sits in the batch.
    cfgs = [config.load(m, {"duration": 12.0, "seed": s, "p": p})
            for m, s, p in (("model_i", 0, 10.0), ("model_ii", 1, 2.0), ("model_iii", 2, 0.5), ("model_ii", 3, 10.0), ("model_i", 4, 1.0))]
    one = reference.simulate(cfgs, threads=1)
    for other in (reference.simulate(cfgs, threads=2), reference.simulate(cfgs, threads=5),
                  reference.simulate(cfgs, threads=1, progress=True)):  # 1,000-tick chunks
        np.testing.assert_array_equal(other.x, one.x)
        np.testing.assert_array_equal(other.final_v, one.final_v)
        np.testing.assert_array_equal(other.theta, one.theta)
    reordered = reference.simulate(cfgs[::-1], threads=2)
    np.testing.assert_array_equal(reordered.x[::-1], one.x)
    np.testing.assert_array_equal(reordered.final_theta[::-1], one.final_theta)


def test_the_compiled_force_is_eq_2_1():
    # One evaluation of the compiled right-hand side against chain.acceleration (literal eq. 2.1-2.5),
    # on random states of a batch with different parameters per run.
    rng = np.random.default_rng(11)
    R, N = 9, 12
    x = np.cumsum(rng.uniform(0.2, 0.6, (R, N)), axis=-1)
    v = rng.normal(0, 0.5, (R, N))
    L = rng.uniform(0.3, 0.5, (R, N - 1))
    alpha = rng.uniform(0, 10, (R, N)) * (rng.random((R, N)) < 0.6)
    m, k, c = rng.uniform(0.1, 1.0, R), rng.uniform(50, 150, R), rng.uniform(0, 2, R)
    expected = chain.acceleration(x, v, L, alpha, m[:, None], k[:, None], c[:, None])
    a = np.empty((N, R))
    kernel.acceleration(x.T.copy(), v.T.copy(), L.T.copy(), k / m, c / m, (alpha / m[:, None]).T.copy(),
                         np.empty((N - 1, R)), np.empty((N - 1, R)), a)
    np.testing.assert_allclose(a.T, expected, rtol=1e-13, atol=1e-11)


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
    out = _caterpillar("simulate", "--config", "model_iii", "--masses", "6", "--duration", "4",
                       "--seed", "2", "--set", "p=3", "--json")
    summary = json.loads(out.stdout)
    for key in ("distance_cm", "speed_cm_s", "phase_lag_rad", "gait", "final_positions", "final_phases"):
        assert key in summary
    cfg = config.load("model_iii", {"masses": 6, "duration": 4.0, "seed": 2, "p": 3.0})
    traj = reference.simulate(cfg)
    assert summary["final_positions"] == pytest.approx(list(traj.final_x[0]), abs=1e-12)
    assert len(summary["final_phases"]) == 5


@pytest.mark.parametrize("args,needle", [
    (["--set", "A=1.5"], "A=1.5"),
    (["--masses", "1"], "masses"),
    (["--segments", "12"], "give --masses N"),  # the model is sized by its masses; the flag says so
    (["--config", "nowhere.yaml"], "nowhere.yaml"),
    (["--set", "m=-1"], "m=-1"),
])
def test_cli_errors_are_one_clear_line_and_exit_2(args, needle):
    out = _caterpillar("simulate", "--duration", "1", *args, check=False)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in out.stderr


def test_a_percentile_of_recovery_times_with_one_that_never_ended():
    """inf (never re-entrained) sorts last: the median of eight times with one inf is the median of
    the same times with any large number in its place; a rank that reaches it is inf."""
    from caterpillar_bringup.science.analysis import order_percentile, recovery_stats

    times = [3.0, 1.0, 7.0, 2.0, 5.0, 4.0, 6.0, math.inf]
    stand_in = [v if math.isfinite(v) else 1e9 for v in times]
    for q in (0, 10, 50, 75, 85):
        assert order_percentile(times, q) == pytest.approx(np.percentile(stand_in, q)), q
    assert order_percentile(times, 50) == 4.5
    assert math.isinf(order_percentile(times, 95)) and math.isinf(order_percentile(times, 100))
    finite = [0.5, 9.0, 2.5, 4.0]
    for q in (0, 33, 50, 95, 100):
        assert order_percentile(finite, q) == pytest.approx(np.percentile(finite, q)), q
    assert recovery_stats(times) == {"n": 8, "never": 1, "p50_s": 4.5, "p95_s": math.inf, "max_s": math.inf}
    assert math.isnan(order_percentile([], 50))
    with pytest.raises(ValueError, match="NaN"):
        order_percentile([1.0, math.nan], 50)
