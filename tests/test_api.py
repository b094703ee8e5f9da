"""The launcher's Python API (caterpillar_bringup.api) and the examples that document it.

Each example runs as a user would run it (a script, short durations, its own domain);
what it prints is checked against the reference integrator where one applies.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from caterpillar_bringup import api
from caterpillar_bringup.science import analysis, config, reference
from tests.conftest import UNTIL_STOPPED

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.ros


def example(name: str, *args: str, timeout: float = 240) -> str:
    out = subprocess.run([sys.executable, str(ROOT / "examples" / name), *args], capture_output=True, text=True,
                         timeout=timeout)
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_crawl12_prints_progress_and_the_reference_distance(ros_domain):
    out = example("crawl12.py", "--duration", "10", "--domain", str(ros_domain))
    ref = analysis.summarize_trajectory(reference.simulate(config.load("model_ii", {"duration": 10.0})))
    progress = re.findall(r"t = +([\d.]+) s +distance +(-?[\d.]+) cm", out)
    assert [float(t) for t, _ in progress] == [0.0, 5.0, 10.0], out
    distance = float(re.search(r"distance_cm (\S+)", out).group(1))
    assert distance == pytest.approx(ref["distance_cm"], abs=1e-9)
    assert float(progress[-1][1]) == pytest.approx(ref["distance_cm"], abs=1e-3)  # printed to 3 decimals
    assert f"gait {ref['gait']}" in out


def test_two_runs_at_once_each_equal_the_reference(domains):
    out = example("two_runs.py", "--duration", "3", "--domains", str(domains()), str(domains()))
    got = [json.loads(line[5:]) for line in out.splitlines() if line.startswith("json ")]
    assert [g["config"] for g in got] == ["model_ii", "model_iii"]
    for g in got:
        ref = reference.simulate(config.load(g["config"], {"duration": 3.0, "feedback": "rescaled"}))
        np.testing.assert_allclose(g["final_positions"], ref.final_x[0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(g["final_phases"], ref.final_theta[0], rtol=0, atol=1e-9)


def test_a_live_sigma_sweep_changes_the_lag_per_step(ros_domain):
    # each step lasts 30 s of model time from the tick its change had landed by
    out = example("sigma_sweep.py", "--step", "30", "--sigma", "0.2", "1.2", "--domain", str(ros_domain))
    lags = [float(v) for v in re.findall(r"sigma [\d.]+: rear-to-front lag (-?[\d.]+) rad", out)]
    assert len(lags) == 2, out
    # the scale scan of `reproduce` (README): Model (ii)'s lag grows with sigma (3.30 at x1, 5.23 at x6)
    assert lags[1] > lags[0] + 0.5, out


@pytest.mark.slow
def test_the_gait_switch_example_switches_crawling_inching_crawling(ros_domain):
    out = example("gait_switch.py", "--phase", "40", "--domain", str(ros_domain), timeout=300)
    gaits = re.findall(r": (crawling|inching) \(lag", out)
    assert gaits == ["crawling", "inching", "crawling"], out


def test_the_api_follows_steers_stops_and_refuses(ros_domain, tmp_path):
    run = api.Run("model_iii", masses=6, duration=UNTIL_STOPPED, domain=ros_domain, log_dir=tmp_path,
                  segment_params={2: {"omega": 3.0}})
    with run:
        samples = []
        for s in run.follow(every=0.5):
            samples.append(s)
            if s.time >= 2.0:
                break
        assert [round(s.time, 2) for s in samples] == [0.0, 0.5, 1.0, 1.5, 2.0]
        assert samples[0].distance_cm == 0.0 and samples[-1].positions.shape == (6,)
        with pytest.raises(api.Refused) as bad:
            run.set_parameters(3, epsilon=-1.0)
        assert "epsilon" in bad.value.reason
        with pytest.raises(api.Refused, match="mass"):
            run.set_grip(40, 1.0)
        assert run.set_grip(0, 5.0) == 10.0  # the previous alpha of mass 0 (Model iii: legged)
        run.set_parameters(2, sigma=0.5)
        run.stop()
        summary = run.wait(timeout=60)
    assert summary["stopped"] is True and summary["config"] == "model_iii"
    assert summary["timing"]["ticks_per_s"] > 0 and len(summary["final_phases"]) == 5
    params = (tmp_path / "params.yaml").read_text()
    assert "omega: 3.0" in params  # the per-segment override reached segment 2's parameters
    time.sleep(0.5)
    left = subprocess.run(["pgrep", "-f", str(tmp_path)], capture_output=True, text=True).stdout.split()
    assert left == [], f"processes left behind: {left}"


def test_leaving_the_block_by_an_exception_stops_everything(ros_domain, tmp_path):
    with pytest.raises(ZeroDivisionError):
        with api.Run("model_ii", masses=5, duration=UNTIL_STOPPED, domain=ros_domain, log_dir=tmp_path) as run:
            next(iter(run.follow()))
            1 / 0
    assert not run.running
    time.sleep(0.5)
    assert subprocess.run(["pgrep", "-f", str(tmp_path)], capture_output=True).returncode == 1


@pytest.mark.parametrize("compose", [False, True])  # composed, the plant's timeout on segment 1 is its symptom
def test_a_failed_run_raises_what_the_cli_prints(compose, ros_domain, tmp_path):
    run = api.Run("model_ii", masses=5, duration=5, domain=ros_domain, log_dir=tmp_path, input_timeout=2,
                  startup_timeout=3, remaps=["segment_1:front/phase:=/nowhere/phase"], compose=compose)
    with pytest.raises(api.InputMissing) as err:
        with run:
            run.wait(timeout=120)
    e = err.value
    assert e.node == "/caterpillar/segment_1" and e.topic == "/nowhere/phase" and e.tick == 0, str(e)
    assert isinstance(e, api.NodeFailed) and isinstance(e, api.RunFailed) and e.status == 3


def test_bad_descriptions_are_refused_before_anything_starts(tmp_path):
    for kwargs, error, needle in (({"segment_params": {9: {"sigma": 1.0}}}, api.LaunchError, "segments 0-3"),
                                  ({"segment_params": {1: {"p": 1.0}}}, api.LaunchError, "p (per-segment"),
                                  ({"segment_params": {1: {"epsilon": -1.0}}}, Exception, "epsilon"),
                                  ({"domain": 300}, api.LaunchError, "--domain 300"),
                                  ({"set": {"A": 2.0}}, Exception, "A")):
        with pytest.raises(error, match=re.escape(needle)):
            api.Run("model_ii", masses=5, log_dir=tmp_path, **kwargs)
    assert not (tmp_path / "params.yaml").exists()


def test_the_public_api_is_documented_and_typed():
    for obj in (api.Run, api.Run.start, api.Run.follow, api.Run.wait, api.Run.stop, api.Run.set_parameters,
                api.Run.set_grip, api.Run.from_run_file, api.BodySample, api.Refused, api.RunFailed):
        assert obj.__doc__ and len(obj.__doc__.strip()) > 20, obj
    hints = api.Run.follow.__annotations__
    assert "every" in hints and "return" in hints
    assert "LaunchError" in api.__doc__ and "InputMissing" in api.__doc__


def test_the_api_deactivates_and_activates_the_plant_and_the_paused_lockstep_run_still_equals_the_reference(
        ros_domain, tmp_path):
    from tests.helpers import reference_at_stop

    with api.Run("model_ii", masses=5, duration=UNTIL_STOPPED, domain=ros_domain, log_dir=tmp_path) as run:
        next(iter(run.follow()))
        _poll_until(lambda: run.tick >= 100)
        run.deactivate_plant()
        paused = run.tick
        time.sleep(1.0)
        assert run.tick <= paused + 2, (paused, run.tick)  # stopped (but for states already on their way)
        with pytest.raises(api.Refused, match="deactivate"):
            run.deactivate_plant()  # not a transition from inactive
        run.activate_plant()
        _poll_until(lambda: run.tick >= paused + 100)
        run.stop()
        s = run.wait(timeout=60)
    assert s["stopped"] is True and s["final_tick"] >= paused + 100
    # a pause is no part of a lockstep run: it ends where it would have without one
    np.testing.assert_allclose(s["final_phases"], reference_at_stop("model_ii", s, masses=5).final_theta[0],
                               rtol=0, atol=1e-9)
    log = (tmp_path / "plant.log").read_text()
    assert "inactive at tick" in log and log.count("]: active at tick") == 2, log  # activated twice


def _poll_until(predicate, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, "condition not met in time"
        time.sleep(0.02)
