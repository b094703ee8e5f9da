"""The segment oscillator (eq. 2.2, 2.6, 2.7, 3.1): the properties the paper states."""

import math

import numpy as np
import pytest

from segment_controller import oscillator as osc
from segment_controller.errors import ParameterError

P = osc.OscillatorParams()


def test_waveform_eq_2_2():
    assert osc.resting_length(0.0, P) == pytest.approx(P.L_bar)
    assert osc.resting_length(math.pi, P) == pytest.approx(P.L_bar * (1 - 2 * P.A))


def test_waveform_eq_3_1_contracts_only_in_the_first_half_cycle():
    r = osc.OscillatorParams(waveform="robot")
    assert osc.resting_length(math.pi / 2, r) == pytest.approx(r.L_bar * (1 - 2 * r.A))
    for th in (0.0, math.pi, 4.0, 2 * math.pi - 1e-9):
        assert osc.resting_length(th, r) == pytest.approx(r.L_bar)
    assert osc.resting_length_slope(4.0, r) == 0.0


@pytest.mark.parametrize("waveform", osc.WAVEFORMS)
def test_slope_is_the_derivative_of_the_waveform(waveform):
    p = osc.OscillatorParams(waveform=waveform)
    th = np.linspace(0.05, 2 * math.pi - 0.05, 200)
    th = th[np.abs(th - math.pi) > 0.02]
    h = 1e-6
    numeric = (osc.resting_length(th + h, p) - osc.resting_length(th - h, p)) / (2 * h)
    np.testing.assert_allclose(osc.resting_length_slope(th, p), numeric, atol=1e-7)


def test_without_feedback_neighbours_converge_in_phase():
    # "Without the third term ... all phase converge to in-phase" (section 2.4).
    p = osc.OscillatorParams(sigma=0.0)
    theta = np.random.default_rng(0).uniform(0, 2 * math.pi, 11)
    # The slowest diffusion mode of an 11-chain decays at eps (2 - 2 cos(pi / 11)) = 0.016 /s.
    for _ in range(20000):  # 2000 s
        theta = osc.step_chain(theta, np.full(11, 5.0), 0.1, p)
    lags = osc.wrap(theta[:-1] - theta[1:])
    assert np.max(np.abs(lags)) < 1e-6


@pytest.mark.parametrize("shear,target", [(-1.0, 0.0), (+1.0, math.pi)])
def test_feedback_pulls_the_phase_to_0_for_negative_and_to_pi_for_positive_shear(shear, target):
    # With omega = 0 and no neighbours, -dI/dtheta alone drives theta (section 2.4).
    p = osc.OscillatorParams(omega=0.0, epsilon=0.0, sigma=5.0)
    for start in (0.5, 2.0, 4.0, 5.8):
        theta = np.array([start])
        for _ in range(20000):
            theta = osc.step_chain(theta, np.array([shear]), 0.01, p)
        assert abs(osc.wrap(theta[0] - target)) < 1e-3, start


def test_feedback_sign_with_a_running_oscillator():
    # With omega > 0 the pull still slows the phase just past 0 when s < 0, speeds it when s > 0.
    assert osc.feedback(0.5, -1.0, P) < 0
    assert osc.feedback(0.5, +1.0, P) > 0
    assert osc.feedback(math.pi + 0.5, -1.0, P) > 0


def test_node_step_and_chain_step_are_bit_identical():
    # The distributed graph (one `step` per node) must equal the reference (`step_chain`).
    rng = np.random.default_rng(5)
    theta = rng.uniform(0, 2 * math.pi, 11)
    shear = rng.normal(0, 1, 11)
    chained = osc.step_chain(theta, shear, 0.01, P)
    for k in range(11):
        rear = theta[k - 1] if k > 0 else None
        front = theta[k + 1] if k < 10 else None
        single = osc.step(theta[k], rear, front, shear[k], 0.01, P)
        assert single == chained[k]


def test_wrap_range():
    w = osc.wrap(np.array([math.pi, -math.pi, 3 * math.pi, 0.1, -0.1, 7.0]))
    assert np.all(w > -math.pi) and np.all(w <= math.pi)
    np.testing.assert_allclose(w, [math.pi, math.pi, math.pi, 0.1, -0.1, 7.0 - 2 * math.pi])


@pytest.mark.parametrize("kwargs,name", [
    (dict(A=1.0), "A="),
    (dict(A=-0.1), "A="),
    (dict(L_bar=0.0), "L_bar"),
    (dict(epsilon=-1.0), "epsilon"),
    (dict(sigma=-0.2), "sigma"),
    (dict(omega=float("inf")), "omega"),
    (dict(waveform="square"), "waveform"),
])
def test_invalid_oscillator_parameters_are_named(kwargs, name):
    with pytest.raises(ParameterError, match=name):
        osc.OscillatorParams(**kwargs)


@pytest.mark.parametrize("waveform", ["cosine", "robot"])
def test_the_nodes_scalar_step_is_the_numpy_step_bit_for_bit(waveform):
    import random

    rng = random.Random(7)
    for _ in range(20000):
        p = osc.OscillatorParams(omega=rng.uniform(0, 10), epsilon=rng.uniform(0, 2), sigma=rng.uniform(0, 3),
                                 L_bar=rng.uniform(0.1, 2), A=rng.uniform(0, 0.99), waveform=waveform)
        theta = rng.uniform(0, 2 * math.pi)
        rear = rng.choice([None, rng.uniform(0, 2 * math.pi)])
        front = rng.choice([None, rng.uniform(0, 2 * math.pi)])
        shear, dt = rng.uniform(-5, 5), rng.choice([0.01, 0.002, 0.05])
        assert osc.step1(theta, rear, front, shear, dt, p) == float(osc.step(theta, rear, front, shear, dt, p))
        assert osc.resting_length1(theta, p) == float(osc.resting_length(theta, p))
