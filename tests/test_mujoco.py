"""The body with weight in MuJoCo (plant_sim.body, plant_sim.mujoco_body) behind the plant's backend.

Tolerances of the validation against the reference chain, and why (they were set before the
comparison was run): held to the line, the MuJoCo body is the chain of eq. 2.1-2.5, integrated
by another engine with one difference in the arithmetic: MuJoCo takes the grip mu_i = alpha_i l~_i
of eq. 2.5 as a joint damping held over each 1-ms physics step, where the chain's RK4 evaluates
it at every stage. That is a first-order error of about omega A dt ~ 1e-3 in mu, so the speed may
differ by a few parts in 1e3 and the lag by a few mrad; the tolerances are 1 % of the speed and
0.02 rad of the accumulated rear-to-front lag, ten times that and still well below what the
paper's claims rest on (Models ii and iii differ by 60 % in speed and by more than 1 rad in lag).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pytest

from caterpillar_bringup.science import analysis, config, reference
from plant_sim.body import GRAVITY, BodyParams, mjcf
from plant_sim.errors import ParameterError
from plant_sim.mujoco_body import MujocoBody

EXE = os.path.join(os.path.dirname(sys.executable), "caterpillar")


def body_config(model: str, **changes) -> config.ModelConfig:
    return config.load(model, {"plant": "mujoco", **changes})


# ------------------------------------------------------------------ the model
@pytest.mark.parametrize("n", [5, 12])
def test_the_model_is_generated_from_the_config(n):
    p = BodyParams(alpha=(10.0,) * n, m=0.3, k=100.0, c=1.0, motor_mass=0.2, slope=10.0)
    root = ET.fromstring(mjcf(p))
    bodies = root.findall("./worldbody/body")
    assert len(bodies) == n
    for b in bodies:
        assert [(j.get("type"), j.get("axis")) for j in b.findall("joint")] == [("slide", "1 0 0"), ("slide", "0 0 1")]
    model = mujoco.MjModel.from_xml_string(mjcf(p))
    assert model.nbody == n + 1 and model.ntendon == n - 1
    np.testing.assert_allclose(model.body_mass[1:], 0.5)  # m + motor_mass
    g = np.radians(10.0)
    np.testing.assert_allclose(model.opt.gravity, [-GRAVITY * np.sin(g), 0, -GRAVITY * np.cos(g)])  # uphill
    np.testing.assert_allclose(model.tendon_stiffness, 100.0)  # eq. 2.3's k
    np.testing.assert_allclose(model.tendon_damping, 1.0)  # and c
    line = mujoco.MjModel.from_xml_string(mjcf(BodyParams(alpha=(10.0,) * n, held_to_line=True)))
    assert line.njnt == n and set(line.jnt_type) == {mujoco.mjtJoint.mjJNT_SLIDE}
    step = mujoco.MjModel.from_xml_string(mjcf(BodyParams(alpha=(10.0,) * n, step_height=0.3, step_at=4.0)))
    box = step.geom("step")
    assert box.pos[0] - box.size[0] == pytest.approx(4.0) and 2 * box.size[2] == pytest.approx(0.3)


@pytest.mark.parametrize("change,name", [
    ({"bending_stiffness": -5.0}, "bending_stiffness"), ({"motor_mass": -1.0}, "motor_mass"),
    ({"module_radius": 0.0}, "module_radius"), ({"gravity": float("nan")}, "gravity"), ({"slope": 95.0}, "slope"),
    ({"arch": -1.0}, "arch"), ({"plant": "gazebo"}, "plant"), ({"held_to_line": "yes"}, "held_to_line")])
def test_a_bad_body_parameter_is_named(change, name):
    with pytest.raises(ParameterError, match=name):
        config.load("model_ii", change)


def test_simulate_names_a_bad_plant_and_exits_2():
    out = subprocess.run([EXE, "simulate", "--config", "model_ii", "--plant", "gazebo"], capture_output=True,
                         text=True)
    assert out.returncode == 2 and "--plant" in out.stderr and "gazebo" in out.stderr


# ------------------------------------------------------------------ statics and the grip law
def at_rest(p: BodyParams, seconds: float = 1.0) -> MujocoBody:
    body = MujocoBody(p)
    L = np.full(p.n_masses - 1, 0.5)
    body.start(L)
    body.write(L)
    body.update(seconds)
    return body


@pytest.mark.parametrize("motor_mass", [0.0, 0.6])
def test_a_body_at_rest_carries_its_weight_on_its_legs(motor_mass):
    """Statics: level on flat ground with no bending load, each module rests on its own contact, so
    its normal force is its weight (m + motor_mass) g: a load share of 1, whatever the weight."""
    p = BodyParams(alpha=(10.0,) * 6, motor_mass=motor_mass)
    body = at_rest(p)
    np.testing.assert_allclose(body.share, 1.0, rtol=1e-3)
    np.testing.assert_allclose(body.height(), p.module_radius, atol=0.01 * p.module_radius)  # on the ground
    np.testing.assert_allclose(body.pitch(), 0.0, atol=1e-6)
    np.testing.assert_allclose(body.read().velocity, 0.0, atol=1e-6)


def test_the_bending_forces_are_the_gradient_of_the_rods_energy():
    """Against a numerical derivative of E = B/2 sum (beta_j - beta0_j)^2, written out here."""
    p = BodyParams(alpha=(10.0,) * 5, bending_stiffness=7.0, bending_damping=0.0, arch=1.5)
    body = MujocoBody(p)
    L = np.array([0.3, 0.5, 0.4, 0.45])
    body.start(L)
    rng = np.random.default_rng(1)
    q = body.data.qpos
    q[body.qx] += rng.normal(0, 0.05, 5)
    q[body.qz] += rng.normal(0, 0.05, 5)
    u = (0.5 - L) / 0.5
    beta0 = -1.5 * 0.5 * (u[:-1] + u[1:])

    def energy(x, z):
        psi = np.arctan2(np.diff(z), np.diff(x))
        return 0.5 * 7.0 * np.sum((np.diff(psi) - beta0) ** 2)

    x, z = q[body.qx].copy(), q[body.qz].copy()
    fx, fz = body.bending_forces()
    h = 1e-6
    for i in range(5):
        e = np.zeros(5)
        e[i] = h
        assert fx[i] == pytest.approx(-(energy(x + e, z) - energy(x - e, z)) / (2 * h), rel=1e-6, abs=1e-9)
        assert fz[i] == pytest.approx(-(energy(x, z + e) - energy(x, z - e)) / (2 * h), rel=1e-6, abs=1e-9)


def test_on_a_slope_a_body_that_does_not_grip_slides_down_at_g_sin_slope():
    p = BodyParams(alpha=(0.0,) * 4, slope=20.0)
    body = MujocoBody(p)
    L = np.full(3, 0.5)
    body.start(L)
    body.write(L)
    body.update(0.2)
    v = body.read().velocity
    np.testing.assert_allclose(v, -GRAVITY * np.sin(np.radians(20.0)) * 0.2, rtol=1e-3)  # downhill, all as one


def test_a_step_holds_the_modules_up_and_an_arched_light_body_lifts_its_contracted_segment():
    body = at_rest(BodyParams(alpha=(10.0,) * 6, step_height=0.05, step_at=1.2), 0.5)
    x, z = body.read().position, body.height()
    on_step = x > 1.2 + 0.1
    assert on_step.any() and np.all(z[on_step] > 0.05 + 0.09) and np.all(z[~on_step] < 0.11)
    # arched: a contracted segment 2 bends the body over it, and lifts modules 2 and 3 off the ground when
    # they are light (0.01 g, an inchworm's), not when they carry the paper's 0.3 g more
    for motor_mass, lifted in ((0.0, True), (0.3, False)):
        p = BodyParams(alpha=(10.0,) * 6, m=0.01, arch=4.0, motor_mass=motor_mass)
        body = MujocoBody(p)
        L = np.full(5, 0.5)
        body.start(L)
        L[2] = 0.2
        body.write(L)
        body.update(2.0)
        z = body.height()
        assert (z[2] > 0.11 and z[3] > 0.11) == lifted, (motor_mass, z)
        assert (body.share[2] < 0.01) == lifted, body.share


def test_a_body_the_engine_loses_stops_the_run_with_an_error_naming_what_to_change(tmp_path, monkeypatch, capfd):
    """A light body under a strong arch folds back on itself: the run stops at the fold, naming the
    arch. A spring too stiff for the physics step makes MuJoCo give up on the body (and reset it):
    the run stops there, never goes on from the reset state; MuJoCo's warning goes to stderr, not
    to a log file in the working directory."""
    from plant_sim.mujoco_body import BodyUnstable

    monkeypatch.chdir(tmp_path)
    cfg = body_config("model_iii", m=0.01, arch=2.0, motor_mass=0.03, belly_grip=1.0, duration=5.0, seed=0)
    with pytest.raises(BodyUnstable, match="folded at .*arch = 2, bending_stiffness = 10"):
        reference.simulate(cfg)
    body = MujocoBody(BodyParams(alpha=(10.0,) * 5, k=1e30))
    body.start(np.full(4, 0.5))
    body.write(np.full(4, 0.3))
    with pytest.raises(BodyUnstable, match=r"became unstable at t = 0.000 s .* dt = 0.001 s .*k = 1e\+30"):
        body.update(0.01)
    assert "mujoco: warning: Nan, Inf or huge value in QACC" in capfd.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_modules_too_heavy_for_their_springs_fold_the_body_and_are_refused_naming_why():
    """Above about 1.3 g a module, the RTS spring and damper of table 1 (k = 100, c = 1) are so
    underdamped that a segment overshoots its resting length through zero: the chain itself then
    passes its masses through each other (computed here on the chain, independently of MuJoCo).
    The body with weight stops at the first fold, naming the segment and the damping ratio,
    instead of going on from a body folded back on itself (at 3 g it was thrown 80 cm up)."""
    from plant_sim.mujoco_body import BodyUnstable

    chain = reference.simulate(config.load("robot_crawling", {"m": 2.01, "duration": 10.0}), record_dt=0.01)
    assert np.diff(chain.x[0], axis=-1).min() < 0  # the chain's segment went through zero length
    light = reference.simulate(config.load("robot_crawling", {"m": 1.01, "duration": 10.0}), record_dt=0.01)
    assert np.diff(light.x[0], axis=-1).min() > 0
    heavy = config.load("robot_body_crawling", {"motor_mass": 2.0, "duration": 10.0})
    zeta = heavy.c / (2 * np.sqrt(heavy.k * 2.01))
    with pytest.raises(BodyUnstable, match=rf"folded at t = .* segment \d's front module .* {zeta:.3f}"):
        reference.simulate(heavy)
    ok = reference.simulate(config.load("robot_body_crawling", {"motor_mass": 1.0, "duration": 10.0}))
    assert np.diff(ok.x[0], axis=-1).min() > 0


def test_the_sensed_shear_is_the_legs_tangential_force_by_eq_2_4_and_2_5():
    p = BodyParams(alpha=(10.0, 0.0, 10.0, 10.0, 0.0))
    body = at_rest(p, 0.2)
    body.write(np.array([0.35, 0.5, 0.45, 0.5]))  # contract segments 0 and 2
    body.update(0.05)
    r = body.read()
    lengths = r.length
    l_tilde = np.concatenate([[lengths[0]], 0.5 * (lengths[:-1] + lengths[1:]), [lengths[-1]]])
    mu = np.array(p.alpha) * l_tilde * body.share
    np.testing.assert_allclose(r.friction_coefficient, mu, rtol=1e-12)
    np.testing.assert_allclose(r.friction_force, mu * r.velocity, rtol=1e-12)  # eq. 2.4
    np.testing.assert_allclose(r.segment_shear, r.friction_force[:-1], rtol=0)  # segment k senses mass k (rear)
    assert np.any(np.abs(r.velocity) > 1e-3) and r.friction_force[1] == 0.0 and r.friction_force[4] == 0.0


def test_a_grip_set_while_running_changes_the_drag():
    p = BodyParams(alpha=(10.0,) * 5)
    body = at_rest(p, 0.2)
    assert body.set_alpha(2, 0.0) == 10.0
    body.write(np.array([0.4, 0.4, 0.4, 0.4]))
    body.update(0.05)
    assert body.read().friction_force[2] == 0.0 and body.read().friction_force[1] != 0.0
    with pytest.raises(ParameterError, match="alpha"):
        body.set_alpha(1, -1.0)
    with pytest.raises(ParameterError, match="mass"):
        body.set_alpha(7, 1.0)


def test_mujoco_repeats_a_run_bit_for_bit():
    cfg = body_config("model_iii", masses=6, duration=2.0, seed=4)
    a, b = reference.simulate(cfg), reference.simulate(cfg)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.z, b.z) and np.array_equal(a.theta, b.theta)


# ------------------------------------------------------------------ checked against the chain
@pytest.mark.slow  # 100 s of model time in all, about 3 s
@pytest.mark.parametrize("model", ["model_ii", "model_iii"])
def test_held_to_the_line_it_moves_as_the_reference_chain(model):
    """The tolerances and their reasons are in the module docstring."""
    for seed in (0, 1):
        chain_run = analysis.summarize_trajectory(reference.simulate(config.load(model, {"duration": 60, "seed": seed})))
        body_run = analysis.summarize_trajectory(reference.simulate(
            body_config(model, held_to_line=True, duration=60, seed=seed)))
        assert body_run["speed_cm_s"] == pytest.approx(chain_run["speed_cm_s"], rel=0.01), seed
        assert body_run["phase_lag_rad"] == pytest.approx(chain_run["phase_lag_rad"], abs=0.02), seed
        assert body_run["gait"] == chain_run["gait"]


@pytest.mark.slow  # 60 s of model time each, about 4 s
@pytest.mark.parametrize("model,gait", [("model_ii", "crawling"), ("model_iii", "inching")])
def test_with_weight_on_flat_ground_the_leg_layout_still_makes_the_gait(model, gait):
    traj = reference.simulate(body_config(model, duration=60, seed=2))
    s = analysis.summarize_trajectory(traj)
    assert s["speed_cm_s"] > 0 and s["gait"] == gait, s
    assert np.all(traj.z > 0)  # above the ground: nothing fell through it


# ------------------------------------------------------------------ the node graph on it
@pytest.mark.ros
@pytest.mark.parametrize("model,masses,extra", [("model_ii", 12, []), ("model_iii", 5, ["--set", "held_to_line=true"])])
def test_the_lockstep_graph_on_the_mujoco_body_equals_the_centralized_run(model, masses, extra, ros_domain, tmp_path):
    out = subprocess.run([EXE, "launch", "--config", model, "--masses", str(masses), "--duration", "3", "--seed", "3",
                          "--plant", "mujoco", *extra, "--domain", str(ros_domain), "--log-dir", str(tmp_path),
                          "--json"], capture_output=True, text=True, timeout=240)
    assert out.returncode == 0, out.stderr
    graph = json.loads(out.stdout)
    overrides = {"masses": masses, "duration": 3.0, "seed": 3, "plant": "mujoco"}
    if extra:
        overrides["held_to_line"] = True
    ref = reference.simulate(config.load(model, overrides))
    np.testing.assert_allclose(graph["final_positions"], ref.final_x[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(graph["final_phases"], ref.final_theta[0], rtol=0, atol=1e-9)
    chain_ref = reference.simulate(config.load(model, {k: v for k, v in overrides.items() if k != "plant"}))
    assert np.max(np.abs(ref.final_x[0] - chain_ref.final_x[0])) > 1e-6  # it ran on the MuJoCo body


@pytest.mark.ros
def test_a_recording_holds_the_body_in_its_plane_and_the_tools_draw_it(ros_domain, tmp_path):
    """A lockstep graph on a light arched body that lifts: every recorded BodyState carries each module's
    height (its lowest point above the ground) and pitch, equal to the centralized run's at the same tick;
    the markers sit at those heights, and `animate` reads them. A recording made before BodyState had
    them (bags/reference_model_ii.mcap) still reads, with both empty."""
    from rclpy.serialization import deserialize_message
    from visualization_msgs.msg import MarkerArray

    from caterpillar_bringup.bag import reader
    from caterpillar_bringup.science import animate, recording

    bag = tmp_path / "run.mcap"
    sets = {"motor_mass": 0.0, "duration": 3.0, "seed": 1}
    out = subprocess.run([EXE, "launch", "--config", "robot_body_crawling", "--duration", "3", "--seed", "1",
                          "--set", "motor_mass=0", "--record", str(bag), "--domain", str(ros_domain),
                          "--log-dir", str(tmp_path), "--json"], capture_output=True, text=True, timeout=240)
    assert out.returncode == 0, out.stderr
    cfg = config.load("robot_body_crawling", sets)
    ref = reference.simulate_body(cfg, record_dt=cfg.control_dt)
    states = recording.body_states(bag)
    assert len(states) == len(ref.t)
    for s in states:
        np.testing.assert_allclose(s.height, ref.z[0][s.tick] - cfg.module_radius, rtol=0, atol=1e-9)
        np.testing.assert_allclose(s.pitch, ref.pitch[0][s.tick], rtol=0, atol=1e-9)
    assert max(max(s.height) for s in states) > 0.01  # it lifted: the check above saw heights, not zeros
    by_tick = {s.tick: s for s in states}
    markers = [deserialize_message(m.data, MarkerArray) for _, _, m in reader.messages(bag, ["/caterpillar/body/markers"])]
    assert markers
    for ma in markers:
        tick = round((ma.markers[0].header.stamp.sec + 1e-9 * ma.markers[0].header.stamp.nanosec) / cfg.control_dt)
        assert [p.z for p in ma.markers[0].points] == pytest.approx([h / 100 for h in by_tick[tick].height], abs=1e-12)
    series = animate.from_bag(bag)
    np.testing.assert_allclose(series.z, [s.height for s in states], rtol=0, atol=0)
    assert animate.animate([series], tmp_path / "body.gif", fps=4, speed=2.0, end=2.0) >= 2

    old = Path(__file__).resolve().parents[1] / "bags" / "reference_model_ii.mcap"
    olds = recording.body_states(old)
    assert olds and all(len(s.height) == len(s.pitch) == 0 for s in olds) and len(olds[0].position) == 12
    assert animate.from_bag(old).z is None


@pytest.mark.ros
def test_a_graph_on_a_body_the_engine_loses_fails_naming_it(ros_domain, tmp_path):
    out = subprocess.run([EXE, "launch", "--config", "model_iii", "--plant", "mujoco", "--duration", "5", "--seed", "0",
                          "--set", "m=0.01", "--set", "arch=2", "--set", "motor_mass=0.03", "--set", "belly_grip=1",
                          "--domain", str(ros_domain), "--log-dir", str(tmp_path), "--json"],
                         capture_output=True, text=True, timeout=240)
    assert out.returncode != 0, out.stderr
    assert "the MuJoCo body folded" in out.stderr and "arch = 2" in out.stderr, out.stderr
