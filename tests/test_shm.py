"""What Fast DDS leaves in /dev/shm is removed once its owners are gone, and nothing a live run
uses is touched (caterpillar_bringup/net/shm.py), with real runs: killed, ended, and one going on."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from caterpillar_bringup.net import shm
from caterpillar_bringup.science import config, reference
from tests.conftest import UNTIL_STOPPED
from tests.helpers import wait_for_line

pytestmark = [pytest.mark.ros, pytest.mark.skipif(not shm.SHM.is_dir(), reason="no /dev/shm")]
EXE = os.path.join(os.path.dirname(sys.executable), "caterpillar")


def ports_of(domain: int) -> set[str]:
    """The Fast DDS port files of `domain` in /dev/shm (its participants' ports: 7400 + 250 domain + 0..249)."""
    first = 7400 + 250 * domain
    out = set()
    for name in os.listdir(shm.SHM):
        stem = name.removeprefix("sem.").removesuffix("_mutex").removesuffix("_el").removesuffix("_sl")
        if stem.startswith("fastrtps_port") and stem[13:].isdigit() and first <= int(stem[13:]) < first + 250:
            out.add(name)
    return out


def unlocked_segment_locks() -> set[str]:
    """The lock files of participants' data segments that nobody holds: their owners are gone."""
    return {n for n in os.listdir(shm.SHM) if re.match(r"^fastrtps_[0-9a-z]{16}_el$", n) and not shm.locked(shm.SHM / n)}


def launch(domain: int, log_dir: Path, *args: str) -> subprocess.Popen:
    return subprocess.Popen([EXE, "launch", "--config", "model_ii", "--domain", str(domain), "--log-dir", str(log_dir),
                             "--json", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_the_next_launch_removes_what_a_killed_run_left_and_cleaning_spares_a_live_run(domains, tmp_path):
    killed, ended, live = domains(), domains(), domains()
    # a run whose processes are all SIGKILLed: their lock files stay behind, unlocked
    proc = launch(killed, tmp_path / "killed", "--masses", "4", "--duration", str(UNTIL_STOPPED))
    try:
        wait_for_line(tmp_path / "killed" / "plant.log", "graph complete")
        pids = subprocess.run(["pgrep", "-f", str(tmp_path / "killed")], capture_output=True, text=True).stdout.split()
        for pid in [*pids, str(proc.pid)]:
            try:
                os.kill(int(pid), signal.SIGKILL)
            except ProcessLookupError:
                pass
    finally:
        proc.kill()
        proc.communicate()
    assert ports_of(killed), "the killed run left no port files: nothing to test"
    orphans = unlocked_segment_locks()
    assert orphans, "the killed run left no segment behind"
    # the next run's launcher removes them as it starts; a run that ends on its own leaves nothing
    done = launch(ended, tmp_path / "ended", "--masses", "4", "--duration", "2")
    assert done.wait(timeout=120) == 0, done.communicate()[1]
    assert ports_of(killed) == set(), ports_of(killed)
    assert not (orphans & unlocked_segment_locks()), "a dead participant's segment is still there"
    assert ports_of(ended) == set(), ports_of(ended)

    # a lockstep run going on while /dev/shm is cleaned, again and again
    # long enough in ticks that the cleaner goes round many times while it runs, on a fast machine too
    cfg = config.load("model_ii", {"masses": 6, "duration": 120.0, "seed": 4})
    run = launch(live, tmp_path / "live", "--masses", "6", "--duration", "120", "--seed", "4")
    wait_for_line(tmp_path / "live" / "plant.log", "graph complete")
    live_ports = ports_of(live)
    assert live_ports, "the live run has no port files"
    stop, results = threading.Event(), []
    plant_log = tmp_path / "live" / "plant.log"

    def clean_again():
        # while the run runs: once it is complete its processes end one by one, and a port that an ended
        # process left (Fast DDS keeps the segment and its mutex) is nobody's and rightly removed
        while not stop.is_set() and "run complete" not in plant_log.read_text():
            results.append(shm.clean())
            time.sleep(0.05)

    cleaner = threading.Thread(target=clean_again)
    cleaner.start()
    try:
        out, err = run.communicate(timeout=240)
    finally:
        stop.set()
        cleaner.join()
    assert run.returncode == 0, err
    assert len(results) >= 3, len(results)
    # the live run's ports were kept while it ran
    removed = set().union(*(set(r.ports) for r in results))
    assert not (removed & live_ports), f"a port of the live run was removed: {sorted(removed & live_ports)}"
    # and the live run was not disturbed: it equals the reference integrator
    ref = reference.simulate(cfg)
    np.testing.assert_allclose(json.loads(out)["final_phases"], ref.final_theta[0], rtol=0, atol=1e-9)


def test_a_port_nobody_holds_open_goes_but_not_while_its_mutex_is_held(tmp_path):
    """A port file with no lock file and no participant mapping it is what a participant leaves that was
    killed between removing its lock and its port (hundreds of them after a few suites). It is removed,
    but not while its mutex is held: a participant opening a port holds it."""
    port = 7400 + 250 * 231 + 249  # the last port of domain 231, of a participant id no run reaches
    base = shm.SHM / f"fastrtps_port{port}"
    base.write_bytes(b"\0" * 64)
    sem = shm.Semaphores()
    handle = sem.take(f"fastrtps_port{port}_mutex")
    assert handle is not None
    try:
        result = shm.clean()
        assert base.exists() and base.name not in result.ports
    finally:
        sem.give_back(handle, f"fastrtps_port{port}_mutex", unlink=False)
    result = shm.clean()  # given back: a port file with no lock and nobody mapping it goes
    assert not base.exists() and base.name in result.ports
    assert not (shm.SHM / f"sem.fastrtps_port{port}_mutex").exists()


def test_a_respawned_process_gets_the_highest_participant_id_whose_port_nobody_left_behind(tmp_path):
    import xml.etree.ElementTree as ET

    from caterpillar_bringup.net import dds

    def user_port(domain, participant):  # RTPS 9.6.1.1: PB + DG d + d3 + PG id, with 7400, 250, 11, 2
        return 7400 + 250 * domain + 11 + 2 * participant

    assert dds.unused_participant_id(7, tmp_path) == 119  # the highest whose ports stay in domain 7's band
    for participant in (119, 118):
        (tmp_path / f"fastrtps_port{user_port(7, participant)}").touch()
    (tmp_path / f"fastrtps_port{user_port(8, 117)}").touch()  # another domain's port
    (tmp_path / f"fastrtps_port{user_port(7, 117) - 1}").touch()  # id 117's discovery port: not where user data goes
    assert dds.unused_participant_id(7, tmp_path) == 117
    for participant in range(64, 118):
        (tmp_path / f"fastrtps_port{user_port(7, participant)}").touch()
    assert dds.unused_participant_id(7, tmp_path) is None  # none left: Fast DDS picks one as it would

    ns = {"d": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    profile = ET.fromstring(dds.profile_xml(20.0, participant_id=117))
    assert profile.find("d:profiles/d:participant/d:rtps/d:participantID", ns).text == "117"
    assert profile.find("d:profiles/d:participant", ns).get("is_default_profile") == "true"
    assert profile.find("d:profiles/d:data_writer/d:times/d:heartbeatPeriod", ns) is not None  # the lossy links' too
    plain = ET.fromstring(dds.profile_xml(0.0))
    assert plain.find("d:profiles/d:participant", ns) is None and plain.find("d:profiles/d:data_writer", ns) is None
