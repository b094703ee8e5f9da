"""The plant as a managed (lifecycle) node: driven through the standard lifecycle_msgs services and
topic that `ros2 lifecycle get/set/list` use, from this process, against a real plant process."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import pytest
import yaml

from tests.helpers import LifecycleCli

pytestmark = pytest.mark.ros

PLANT = "/caterpillar/plant"


def start_plant(tmp_path, domain: int, **params) -> subprocess.Popen:
    """A plant process alone (no segments): 4 masses of Model ii, its parameters from a file."""
    values = {"masses": 4, "alpha": [10.0, 0.0, 10.0, 10.0], "run_id": "lifecycle", **params}
    path = tmp_path / "plant.yaml"
    path.write_text(yaml.safe_dump({f"{PLANT}": {"ros__parameters": values}}))
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    return subprocess.Popen([sys.executable, "-m", "plant_sim.node", "--ros-args", "-r", "__ns:=/caterpillar",
                             "--params-file", str(path)], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def test_the_plant_is_a_managed_node_driven_through_the_standard_services_from_another_process(
        probe, ros_domain, tmp_path):
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    proc = start_plant(tmp_path, ros_domain)
    try:
        cli = LifecycleCli(probe)
        assert cli.state() == "unconfigured"
        assert cli.available() == {"configure", "shutdown"}
        count = probe.node.count_publishers
        assert count("/caterpillar/body/state") == 0  # unconfigured: nothing of the body on the graph yet

        assert cli.set("configure") and cli.state() == "inactive"
        assert cli.available() == {"activate", "cleanup", "shutdown"}
        probe.spin_until(lambda: count("/caterpillar/body/state") == 1 and count("/caterpillar/segment_2/shear") == 1)
        # an unknown transition id is refused (rclpy itself would raise inside the node's spin)
        assert not cli.set(transition_id=99) and not cli.set("jump")
        assert cli.state() == "inactive"

        assert cli.set("activate") and cli.state() == "active"
        assert not cli.set("cleanup")  # not a transition from active
        assert cli.set("deactivate") and cli.state() == "inactive"
        assert cli.set("cleanup") and cli.state() == "unconfigured"
        probe.spin_until(lambda: count("/caterpillar/body/state") == 0)

        # unconfigured, the parameters may change; a bad one fails configure, named, and the node stays
        params = probe.node.create_client(SetParameters, f"{PLANT}/set_parameters")
        probe.spin_until(params.service_is_ready, 20)
        res = probe.wait_future(params.call_async(SetParameters.Request(
            parameters=[Parameter("masses", value=1).to_parameter_msg()])))
        assert res.results[0].successful
        assert not cli.set("configure") and cli.state() == "unconfigured"
        assert cli.set("shutdown")
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    # the process ends once Finalized, with the status of its last fault: the bad parameter's
    assert proc.returncode == 2, err
    errors = [line for line in err.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "alpha" in errors[0] and "masses = 1" in errors[0], err
    probe.spin_until(lambda: ("inactive", "shuttingdown") in cli.events or ("unconfigured", "shuttingdown")
                     in cli.events, 10)
    expected = [("unconfigured", "configuring"), ("configuring", "inactive"), ("inactive", "activating"),
                ("activating", "active"), ("active", "deactivating"), ("deactivating", "inactive"),
                ("inactive", "cleaningup"), ("cleaningup", "unconfigured"), ("unconfigured", "configuring"),
                ("configuring", "unconfigured"), ("unconfigured", "shuttingdown")]
    assert cli.events[:len(expected)] == expected, cli.events


def test_a_plant_killed_by_sigterm_while_active_shuts_down_cleanly(probe, ros_domain, tmp_path):
    proc = start_plant(tmp_path, ros_domain)
    try:
        cli = LifecycleCli(probe)
        assert cli.set("configure") and cli.set("activate")
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "shutting down at tick 0" in err and "terminate called" not in err, err


@pytest.mark.slow
def test_a_killed_plant_is_respawned_from_its_last_state_and_the_lockstep_run_still_equals_the_reference(
        probe, ros_domain, tmp_path):
    """SIGKILL of the plant's process (with the first segments composed in it, the default layout)
    mid-run: with --respawn it starts again from the last body state the launcher heard, and the run
    ends equal to the reference integrator, as if never stopped."""
    import json

    import numpy as np

    from tests.helpers import BodyStates, plant_pid, reference_at_stop, wait_for_line

    states = BodyStates(probe)
    exe = os.path.join(os.path.dirname(sys.executable), "caterpillar")
    proc = subprocess.Popen([exe, "launch", "--config", "model_ii", "--masses", "6", "--duration", "20", "--respawn",
                             "--domain", str(ros_domain), "--log-dir", str(tmp_path), "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_for_line(tmp_path / "plant.log", "graph complete")
        probe.spin_until(lambda: states.tick >= 300, 60)
        os.kill(plant_pid(tmp_path), signal.SIGKILL)
        killed_at = states.tick
        probe.spin_until(lambda: states.tick > killed_at + 100 or proc.poll() is not None, 60)
        gap = states.longest_silence()  # the plant's outage
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "the plant exited with status -9; respawning it from tick" in err, err
    summary = json.loads(out)
    assert summary["final_tick"] == 2000
    np.testing.assert_allclose(summary["final_phases"], reference_at_stop("model_ii", summary, masses=6).final_theta[0],
                               rtol=0, atol=1e-9)
    np.testing.assert_allclose(summary["final_positions"],
                               reference_at_stop("model_ii", summary, masses=6).final_x[0], rtol=0, atol=1e-9)
    assert "resuming at tick" in (tmp_path / "plant.log").read_text()
    assert not summary["inputs"]["dropped"].get("/caterpillar/plant"), summary["inputs"]  # the history it heard again
    print(f"plant respawned: no body state for {gap:.2f} s (killed at tick {killed_at})")
