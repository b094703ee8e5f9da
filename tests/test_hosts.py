"""Runs across hosts: the run file and its parts, and simulated hosts with faults.

The parts tests run on this host (several `caterpillar launch --part` processes, one
run file). The simulated-host tests make network namespaces joined by veth links
(root, iproute2, iptables for loss) and inject loss, cut links and kill nodes there.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from caterpillar_bringup.bag import reader
from caterpillar_bringup.net import hosts as nethosts
from caterpillar_bringup.run import launch
from caterpillar_bringup.run.runfile import Part, RunFileError, RunSpec, parse_part, split_segments
from caterpillar_bringup.science import config, reference
from tests.conftest import UNTIL_STOPPED
from tests.helpers import needs_hosts, reference_at_stop, run_on_hosts, wait_running

EXE = os.path.join(os.path.dirname(sys.executable), "caterpillar")
# the short soak: its length and warm-up, and the growth it resolves (MB/h). Bounded growth still
# settling after the warm-up (DDS histories of depth 1000 filling, the allocator's steps) read as
# up to 3.3 MB/h (least squares) in the recorder over such a window on a loaded machine here; the
# median of slopes the bench reports leaves single steps out, and the leaks this test is for grew
# 10-20 MB/h: 5 MB/h sits between the two. The 1-MB/h goal is the long run's
SOAK_MINUTES, SOAK_WARMUP, SOAK_RESOLUTION = 6, 150, 5.0
# N = 6 in the short form: at N = 12 with the bridge two cores run behind (a third to a half of the
# ticks missed here), the readers' queues fill to their depth, and each new high-water mark is
# a step of about 1 MB in the plant's memory, bounded, but as steep as a leak over minutes
SOAK_MASSES = 6


# ---------------------------------------------------------------------- pure
def test_parts_parse_and_bad_parts_name_themselves():
    assert parse_part("plant") == Part("plant")
    assert parse_part("segments=2-5", 11) == Part("segments", 2, 5)
    assert parse_part("segments=4") == Part("segments", 4, 4)
    assert parse_part("recorder=/tmp/x.mcap") == Part("recorder", path="/tmp/x.mcap")
    for bad in ("segments=5-2", "segments=0-11", "segment=1", "recorder", "plant=1", "monitor=x"):
        with pytest.raises(RunFileError, match=re.escape(bad)):
            parse_part(bad, 11)


def test_segments_split_evenly_and_cover_every_index_once():
    for k, h in ((11, 2), (11, 3), (47, 5), (3, 7)):
        ranges = split_segments(k, h)
        covered = [i for a, b in ranges for i in range(a, b + 1)]
        assert covered == list(range(k))
        sizes = [b - a + 1 for a, b in ranges]
        assert max(sizes) - min(sizes) <= 1 and len(ranges) == min(k, h)


def test_a_run_file_round_trips_and_bad_files_are_one_clear_error(tmp_path):
    cfg = config.load("model_iii", {"masses": 6, "duration": 2.0})
    spec = launch.describe(cfg, domain=17, subnet=True, record=True)
    path = spec.write(tmp_path / "run.yaml")
    back = RunSpec.load(path)
    assert back == spec and back.run_id == spec.run_id and back.discovery.range == "SUBNET"
    assert back.parameters["/caterpillar/plant"]["ros__parameters"]["expect_nodes"] == [
        *(f"/caterpillar/segment_{k}" for k in range(5)), "/caterpillar/monitor", "/caterpillar/recorder"]
    for k in range(5):  # every node of the run carries its id
        assert back.parameters[f"/caterpillar/segment_{k}"]["ros__parameters"]["run_id"] == spec.run_id
    (tmp_path / "bad.yaml").write_text("caterpillar_run: 1\nrun_id: x\n")
    (tmp_path / "other.yaml").write_text("a: 1\n")
    text = path.read_text().replace(f"domain: {spec.domain}", "domain: 400")
    (tmp_path / "domain.yaml").write_text(text)
    for name, needle in (("bad.yaml", "bad.yaml"), ("other.yaml", "not a caterpillar run file"),
                         ("domain.yaml", "invalid domain 400"), ("missing.yaml", "cannot read run file")):
        with pytest.raises(RunFileError, match=needle):
            RunSpec.load(tmp_path / name)
    out = subprocess.run([EXE, "launch", "--run-file", str(path), "--masses", "9"], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 2 and "already describes the run: drop --masses" in out.stderr, out.stderr
    assert len(out.stderr.strip().splitlines()) == 1


# ---------------------------------------------------------------------- parts on one host
def _start(*args, log: Path) -> subprocess.Popen:
    return subprocess.Popen([EXE, "launch", *args], stdout=subprocess.PIPE, stderr=open(log, "wb"), text=True)


def _wait_for(path: Path, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists():
        assert time.monotonic() < deadline, f"{path} never appeared"
        time.sleep(0.05)


def _reap(*procs: subprocess.Popen) -> None:
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in procs:
        try:
            p.wait(timeout=15)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


@pytest.mark.ros
def test_a_run_split_into_parts_equals_the_reference(ros_domain, tmp_path):
    run = tmp_path / "run.yaml"
    model = ["--config", "model_ii", "--masses", "12", "--duration", "3", "--seed", "3",
             "--domain", str(ros_domain)]
    # the first host describes the run and starts the plant and the monitor; two others take the file
    first = _start(*model, "--run-file", str(run), "--part", "plant", "--part", "monitor", "--json",
                   "--log-dir", str(tmp_path / "a"), log=tmp_path / "a.log")
    try:
        _wait_for(run)
        others = [_start("--run-file", str(run), "--part", part, "--log-dir", str(tmp_path / name), "--json",
                         log=tmp_path / f"{name}.log")
                  for part, name in (("segments=0-4", "b"), ("segments=5-10", "c"))]
        out, _ = first.communicate(timeout=180)
        assert first.returncode == 0, (tmp_path / "a.log").read_text()
        for p, name in zip(others, "bc"):
            p.wait(timeout=30)
            assert p.returncode == 0, (tmp_path / f"{name}.log").read_text()
            assert json.loads(p.stdout.read())["state"] == "complete"
    finally:
        _reap(first, *others)
    graph = json.loads(out)
    ref = reference.simulate(config.load("model_ii", {"masses": 12, "duration": 3.0, "seed": 3}))
    np.testing.assert_allclose(graph["final_positions"], ref.final_x[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(graph["final_phases"], ref.final_theta[0], rtol=0, atol=1e-9)
    assert graph["run_id"] == RunSpec.load(run).run_id


@pytest.mark.ros
def test_a_node_of_another_run_is_never_integrated_and_fails_naming_the_run(ros_domain, tmp_path):
    """A segment started from an old run file, on the same domain, next to a whole run."""
    from caterpillar_bringup import api
    from tests.helpers import wait_for_line

    old = tmp_path / "old.yaml"
    stray = _start("--config", "model_iii", "--masses", "6", "--domain", str(ros_domain), "--duration", "30",
                   "--run-file", str(old), "--part", "segments=2", "--discovery-timeout", "12",
                   "--log-dir", str(tmp_path / "old"), log=tmp_path / "old.log")
    try:
        _wait_for(old)
        old_id = RunSpec.load(old).run_id
        # The run goes on until the stray has given up on its own plant (its discovery timeout, having
        # heard this run's instead) and this run's plant has refused the stray's phase, however fast the
        # graph goes; it is stopped then and held to the reference at the tick where it stopped.
        with api.Run("model_iii", masses=6, duration=UNTIL_STOPPED, domain=ros_domain,
                     log_dir=tmp_path / "run") as run:
            stray.wait(timeout=120)
            wait_for_line(tmp_path / "run" / "plant.log", f"foreign, from run '{old_id}'", 60)
            run.stop()
            graph = run.wait(timeout=120)
    finally:
        _reap(stray)
    assert graph["stopped"] is True and graph["final_tick"] > 0, graph
    np.testing.assert_allclose(graph["final_phases"], reference_at_stop("model_iii", graph, masses=6).final_theta[0],
                               rtol=0, atol=1e-9)
    err = (tmp_path / "old.log").read_text()
    assert stray.returncode != 0
    assert f"never heard the plant /caterpillar/plant of run '{old_id}'" in err, err
    assert f"heard the plant of run '{graph['run_id']}' instead" in err, err


@pytest.mark.ros
def test_the_plant_is_never_activated_without_every_node_and_the_launcher_names_those_it_never_saw(
        ros_domain, tmp_path):
    run = tmp_path / "run.yaml"
    out = subprocess.run([EXE, "launch", "--config", "model_ii", "--masses", "6", "--duration", "2",
                          "--domain", str(ros_domain), "--run-file", str(run), "--part", "plant", "--part", "monitor",
                          "--part", "segments=0-2", "--discovery-timeout", "6", "--log-dir", str(tmp_path / "a")],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    line = out.stderr.strip().splitlines()[-1]
    assert "never saw nodes /caterpillar/segment_3, /caterpillar/segment_4" in line, out.stderr
    assert "after 6 s" in line and "segment_2," not in line.split("never saw")[1]
    plant = (tmp_path / "a" / "plant.log").read_text()
    assert "configured: 6 masses" in plant and "active at tick" not in plant, plant  # configured, never driven


# ---------------------------------------------------------------------- simulated hosts
@pytest.mark.ros
@needs_hosts(loss=True)
@pytest.mark.parametrize("model,loss", [("model_ii", 0.0), ("model_iii", 0.0), ("model_ii", 0.1), ("model_iii", 0.1)])
def test_lockstep_across_three_hosts_equals_the_reference(model, loss, ros_domain, tmp_path, leaves_nothing):
    cfg, s = run_on_hosts(tmp_path, ros_domain, model, 12, 3.0, 3, loss=loss, seed=3)
    ref = reference.simulate(cfg)
    np.testing.assert_allclose(s["final_positions"], ref.final_x[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(s["final_phases"], ref.final_theta[0], rtol=0, atol=1e-9)
    assert [h["parts"] for h in s["hosts"]] == [["plant"], ["segments=0-5"], ["segments=6-10", "monitor"]]


@pytest.mark.ros
@needs_hosts()
def test_the_cli_runs_on_simulated_hosts_and_refuses_bad_values(ros_domain, tmp_path, leaves_nothing):
    out = subprocess.run([EXE, "launch", "--config", "model_ii", "--masses", "5", "--duration", "2",
                          "--hosts", "2", "--domain", str(ros_domain), "--log-dir", str(tmp_path), "--json"],
                         capture_output=True, text=True, timeout=180)
    assert out.returncode == 0, out.stderr
    s = json.loads(out.stdout)
    ref = reference.simulate(config.load("model_ii", {"masses": 5, "duration": 2.0}))
    np.testing.assert_allclose(s["final_phases"], ref.final_theta[0], rtol=0, atol=1e-9)
    assert s["hosts"][1]["address"] == "10.77.0.2"
    for args, needle in ((["--hosts", "2", "--loss", "1.0"], "invalid --loss 1.0"),
                         (["--hosts", "0"], "invalid --hosts 0"), (["--loss", "0.1"], "--loss needs --hosts")):
        bad = subprocess.run([EXE, "launch", "--duration", "1", "--domain", str(ros_domain), *args],
                             capture_output=True, text=True, timeout=60)
        assert bad.returncode == 2 and needle in bad.stderr and len(bad.stderr.strip().splitlines()) == 1, bad.stderr


@pytest.mark.ros
@needs_hosts()
def test_realtime_across_three_hosts_moves_forward_rear_leading(ros_domain, tmp_path, leaves_nothing):
    _, s = run_on_hosts(tmp_path, ros_domain, "model_ii", 12, 20.0, 3, realtime=True,
                        sets={"feedback": "rescaled"})
    rt = s["realtime"]
    assert rt["ticks"] >= 2000, rt  # it went on to its end
    if _kept_up(rt):  # a gait, of a run that kept up by its own count (see _kept_up)
        assert s["distance_cm"] > 0.3, s
        assert s["phase_lag_rad"] > 1.0 and np.mean(s["pair_lags_rad"]) > 0, s


def _kill_segment(index: int, run_dir: Path) -> int:
    """SIGKILL the process hosting segment `index` of the run in `run_dir`."""
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        text = [c.decode(errors="replace") for c in cmd]
        if "segment_controller.node" in text and str(index) in text and any(str(run_dir) in c for c in text):
            os.kill(int(pid), signal.SIGKILL)
            return int(pid)
    raise AssertionError(f"no process hosts segment {index}")


def _kept_up(realtime: dict, fault_ticks: int = 0) -> bool:
    """Whether a real-time run kept up, by its own count: at most a quarter of its ticks had a
    stale input beyond the ticks its fault took away. A starved real-time graph (beside a
    2-core CPU hog nearly every tick is stale) cannot hold a gait, and says so in this count:
    what it shows about the gait is then the machine's, not the controller's."""
    return realtime["stale_input_ticks"] - fault_ticks <= 0.25 * realtime["ticks"]


@pytest.mark.ros
@pytest.mark.slow
@needs_hosts()
def test_a_killed_segment_respawns_and_the_body_reentrains(ros_domain, tmp_path, leaves_nothing):
    def faults(net, procs):
        wait_running(tmp_path)
        time.sleep(8.0)
        _kill_segment(5, tmp_path)

    _, s = run_on_hosts(tmp_path, ros_domain, "model_ii", 12, 30.0, 3, realtime=True, respawn=True,
                        sets={"feedback": "rescaled"}, faults=faults)
    log = (tmp_path / "host1.log").read_text()
    assert "segment_5 on host 1 (10.77.0.2) exited with status -9; respawning" in log, log
    assert "resumed at tick" in (tmp_path / "host1" / "segment_5.log").read_text()
    rt = s["realtime"]
    assert rt["ticks"] >= 3000, rt  # it went on to its end
    # re-entrained: the last quarter is the converged anterograde wave again; asked of a run
    # that kept up (quiet: 460 of 3,000 ticks stale; beside a 2-core CPU hog up to 1,600)
    if _kept_up(rt):
        assert s["distance_cm"] > 0.3 and s["phase_lag_rad"] > 1.0 and np.mean(s["pair_lags_rad"]) > 0, s


@pytest.mark.ros
@needs_hosts()
def test_without_respawn_a_killed_segment_fails_the_run_naming_node_and_host(ros_domain, tmp_path, leaves_nothing):
    def faults(net, procs):
        wait_running(tmp_path)
        time.sleep(1.0)
        _kill_segment(3, tmp_path)

    with pytest.raises(launch.NodeFailed) as err:
        run_on_hosts(tmp_path, ros_domain, "model_ii", 12, 60.0, 3, faults=faults, input_timeout=5.0)
    assert "host 1 (10.77.0.2; segments=0-5): node /caterpillar/segment_3 exited with status -9" in str(err.value)
    assert (err.value.node, err.value.host, err.value.status) == ("/caterpillar/segment_3", "host 1 (10.77.0.2)", -9)


@pytest.mark.ros
@pytest.mark.slow
@needs_hosts()
@pytest.mark.parametrize("realtime", [False, True], ids=["lockstep", "realtime"])
def test_a_host_cut_off_and_restored(realtime, ros_domain, tmp_path, leaves_nothing):
    cut = {}

    def faults(net, procs):
        wait_running(tmp_path)
        time.sleep(1.0)
        net.cut(1)
        cut["t"] = time.monotonic()
        time.sleep(3.0)
        net.restore(1)

    duration = 15.0 if realtime else 6.0
    cfg, s = run_on_hosts(tmp_path, ros_domain, "model_ii", 12, duration, 3, realtime=realtime, faults=faults,
                          sets={"feedback": "rescaled"} if realtime else None)
    assert "t" in cut
    if realtime:  # it went on to its end, and counted the ticks it lost (3 s at 100 Hz)
        rt = s["realtime"]
        assert rt["ticks"] >= round(duration / cfg.control_dt), rt
        assert rt["stale_input_ticks"] >= 200, rt
        # after the cut it goes forward, if it kept up outside the cut: over the run's second half
        # (7.5-15 s; the cut ends about 5 s in). Not the distance from the start: the cut's 3 s of
        # stale phases fall in the wave's first forming, and runs here went -0.06 to 0.7 cm in all
        # (the reference, without a cut, 1.35 cm) as the cut fell early or late in that forming
        if _kept_up(rt, fault_ticks=300):
            assert s["speed_cm_s"] > 0.0, s
    else:  # it paused and resumed where it was
        ref = reference.simulate(cfg)
        np.testing.assert_allclose(s["final_positions"], ref.final_x[0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(s["final_phases"], ref.final_theta[0], rtol=0, atol=1e-9)
        assert s["timing"]["run_wall_s"] > 3.0


@pytest.mark.ros
@needs_hosts(loss=True)
def test_a_recorder_on_its_own_host_under_loss_holds_every_message(ros_domain, tmp_path, leaves_nothing):
    bag = tmp_path / "run.mcap"

    def layout(spec):
        return [[Part("plant")], [Part("segments", 0, spec.n_oscillators - 1)],
                [Part("recorder", path=str(bag))], [Part("monitor")]]

    run_on_hosts(tmp_path, ros_domain, "model_ii", 5, 3.0, 4, loss=0.05, layout=layout, record=str(bag))
    counts = {name: t.count for name, t in reader.info(bag).topics.items()}
    n = 300  # by the schedule (as on one host): states, shears, clocks 0..n; phases 0..n+1; markers every 10
    expected = {"/caterpillar/body/state": n + 1, "/clock": n + 1, "/caterpillar/body/markers": n // 10 + 1}
    for k in range(4):
        expected[f"/caterpillar/segment_{k}/shear"] = n + 1
        expected[f"/caterpillar/segment_{k}/phase"] = n + 2
    assert counts == expected


@pytest.mark.ros
@needs_hosts()
@pytest.mark.parametrize("realtime", [False, True], ids=["lockstep", "realtime"])
def test_losing_the_plant_host_stops_every_other_host_within_the_input_timeout(realtime, ros_domain, tmp_path,
                                                                              leaves_nothing):
    timeout = 4.0
    said: dict[int, float] = {}  # cut -> the host's launcher says why it stops
    ended: dict[int, float] = {}  # cut -> the host's processes are gone

    def faults(net, procs):
        wait_running(tmp_path)
        time.sleep(1.5)
        net.cut(0)
        t_cut = time.monotonic()
        while len(ended) < 2 and time.monotonic() - t_cut < 60:
            for i in (1, 2):  # the host's launcher, or one of its nodes, says why it stops
                logs = [tmp_path / f"host{i}.log", *(tmp_path / f"host{i}").glob("*.log")]
                if i not in said and any("error" in log.read_text(errors="replace").lower() for log in logs):
                    said[i] = time.monotonic() - t_cut
                if procs[i].poll() is not None and i not in ended:
                    ended[i] = time.monotonic() - t_cut
            time.sleep(0.05)

    with pytest.raises((launch.PlantLost, launch.InputMissing)):
        run_on_hosts(tmp_path, ros_domain, "model_ii", 12, 120.0, 3, realtime=realtime, input_timeout=timeout,
                     faults=faults)
    for i in (1, 2):
        assert i in said and i in ended, (f"host {i} never said why it stopped", said, ended,
                                          (tmp_path / f"host{i}.log").read_text()[-2000:])
        # each host stops on its own input timeout (its error says which limit it applied: the one
        # given), soon after the plant's last word; the wall-clock bound only catches a host that
        # never gives up (under the suite's load the first error has come 7.4 s, once 10.5 s, after the cut)
        assert said[i] <= timeout + 10.0, (said, ended)
        assert ended[i] <= said[i] + 10.0, (said, ended)  # then every process stops (no hang)
        err = (tmp_path / f"host{i}.log").read_text()
        assert re.search(r"lost the plant [^\n]*\(input timeout 4 s|"
                         r"no input on [^\n]*/caterpillar/segment_\d+/shear[^\n]* (within 4 s|\(limit 4 s\))", err), err


def _namespaces_of(pid: int) -> list[str]:
    return [ns for ns in nethosts.namespaces() if ns.startswith(f"cat{pid}_")]


def _wait_for_a_tick(pid: int, domain: int, timeout: float = 60.0) -> None:
    """Until a body state past tick 0 is heard on host 0 of the run of launcher `pid` (with
    `caterpillar echo` in that host's namespace)."""
    ns = next(ns for ns in _namespaces_of(pid) if ns.endswith("h0"))
    deadline = time.monotonic() + timeout
    while True:
        out = subprocess.run(["ip", "netns", "exec", ns, EXE, "echo", "/caterpillar/body/state", "--once", "--json",
                              "--domain", str(domain)], capture_output=True, text=True, timeout=timeout)
        lines = out.stdout.splitlines()
        if lines and json.loads(lines[0])["tick"] > 0:
            return
        assert time.monotonic() < deadline, f"no body state past tick 0 within {timeout:g} s: {out.stderr[-300:]}"


@pytest.mark.ros
@needs_hosts()
def test_ctrl_c_and_a_crashed_launcher_leave_no_hosts_behind(ros_domain, tmp_path):
    args = [EXE, "launch", "--config", "model_ii", "--masses", "5", "--duration", str(UNTIL_STOPPED), "--hosts", "2",
            "--domain", str(ros_domain), "--json"]
    procs = []
    for sig, name in ((signal.SIGINT, "int"), (signal.SIGKILL, "kill")):
        log_dir = tmp_path / name
        proc = subprocess.Popen([*args, "--log-dir", str(log_dir)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
        procs.append(proc)
        wait_running(log_dir)
        assert len(_namespaces_of(proc.pid)) == 3  # two hosts and the switch
        if sig == signal.SIGINT:  # stopped once the run is under way, so it has ticks to summarize
            _wait_for_a_tick(proc.pid, ros_domain)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=60)
        if sig == signal.SIGINT:
            assert proc.returncode == 130, err
            assert _namespaces_of(proc.pid) == []
            s = json.loads(out.strip().splitlines()[-1])  # where it stopped, from the monitor's host
            assert s["stopped"] is True and s["final_tick"] > 0 and len(s["hosts"]) == 2, s
        else:  # a crash: the hosts' launchers die with it; its namespaces wait for the next launcher
            assert proc.returncode == -9 and len(_namespaces_of(proc.pid)) == 3
            assert proc.pid in [int(m.group(1)) for ns in nethosts.cleanup_stale()
                                if (m := re.match(r"cat(\d+)_", ns))]
            assert _namespaces_of(proc.pid) == []
        deadline = time.monotonic() + 15
        while subprocess.run(["pgrep", "-f", str(log_dir)], capture_output=True).returncode == 0:
            assert time.monotonic() < deadline, "processes left behind"
            time.sleep(0.2)


@pytest.mark.ros
@needs_hosts()
def test_a_run_through_the_discovery_server_equals_the_reference(ros_domain, tmp_path, leaves_nothing):
    cfg, s = run_on_hosts(tmp_path, ros_domain, "model_iii", 6, 2.0, 3, discovery_server="auto")
    ref = reference.simulate(cfg)
    np.testing.assert_allclose(s["final_phases"], ref.final_theta[0], rtol=0, atol=1e-9)
    assert s["hosts"][0]["parts"] == ["discovery-server", "plant"]
    run = RunSpec.load(tmp_path / "run.yaml")
    assert run.discovery.server == "10.77.0.1:11811"
    assert "Server is running" in (tmp_path / "host0" / "discovery_server.log").read_text()


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.alone  # a real-time run on 3 hosts with the bridge takes both cores: nothing beside it
@pytest.mark.timeout(SOAK_MINUTES * 60 + 300)
@needs_hosts()
def test_the_short_soak_sees_a_leak_and_nothing_of_the_run_grows_like_it(tmp_path, leaves_nothing):
    """bench/soak.py for a few minutes (N = 6 on 3 hosts, real time, recorder, Foxglove bridge and
    client): every process of the run is sampled; a control process leaking SOAK_RESOLUTION MB an
    hour is seen growing at about that, and no process of the run grows as fast; the recording
    holds every message published and reads through; /dev/shm has no Fast DDS file left. A
    monitor that kept every body sample, or a recorder that kept every chunk index in memory,
    grew 10-20 MB an hour and fails here."""
    bench = Path(__file__).resolve().parents[1] / "bench" / "soak.py"
    report_path = tmp_path / "soak.json"
    proc = subprocess.Popen([sys.executable, str(bench), "--minutes", str(SOAK_MINUTES), "--warmup", str(SOAK_WARMUP),
                             "--masses", str(SOAK_MASSES),
                             "--control-leak", str(SOAK_RESOLUTION), "--work-dir", str(tmp_path / "run"),
                             "--json", str(report_path)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        _, err = proc.communicate(timeout=SOAK_MINUTES * 60 + 240)
    finally:
        _reap(proc)  # on any way out: SIGINT first (the bench removes its hosts), then SIGKILL
    assert proc.returncode == 0, err[-3000:]
    report = json.loads(report_path.read_text())
    procs = {p["name"]: p for p in report["processes"]}
    run = [p for p in report["processes"] if not p["observer"]]
    names = {p["name"].split(" (")[0] for p in run}
    assert {"plant", "recorder", "foxglove bridge", "host0 launcher", "host1 launcher", "host2 launcher"} <= names
    assert {f"segment_{k}" for k in range(SOAK_MASSES - 1)} <= names, names
    control = procs[f"control leak ({SOAK_RESOLUTION:g} MB/h)"]
    assert 0.7 * SOAK_RESOLUTION < control["rss_growth_mb_per_h"] < 1.3 * SOAK_RESOLUTION, control
    growing = {p["name"]: (round(p["rss_growth_mb_per_h"], 2), round(p["rss_growth_ls_mb_per_h"], 2)) for p in run
               if p["rss_growth_mb_per_h"] > SOAK_RESOLUTION}
    series = {k: v["rss_mb"] for k, v in report["series"].items() if k.split(" [")[0] in growing}
    assert not growing, f"growing like a leak (MB/h, median of slopes and least squares): {growing}; RSS: {series}"
    assert all(p["fds_end"] <= p["fds_start"] and p["threads_end"] <= p["threads_start"] for p in run), run
    rec = report["recording"]
    assert rec["messages"] > 100_000 and not rec["missing"], rec
    assert rec["mcap_read"] == rec["messages"] == rec["rosbags_read"], rec
    assert report["shm"]["after"]["fastdds_files"] == 0 and report["shm"]["max_during"] > 0, report["shm"]
    assert report["foxglove_received"] > 10_000 and report["missed"]["ticks"] > 0
