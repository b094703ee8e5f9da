"""Studies over the parameter space (science/explore.py, maps.py, `caterpillar explore`): the spec
and its design, the keys, the measures against the reference integrator's own summary, the
table on an embedded cluster and on a real `dask scheduler` with two `dask worker` processes,
a stopped study resumed, and a worker killed mid-study."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from caterpillar_bringup.science import analysis, config, explore, maps, reference

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
ISSUE_SPEC = """\
config: model_ii
duration: 60
grid:
  sigma: [0.0, 0.2, 0.4, 0.6]
  p: [0.5, 1.0]
"""


def spec_of(text: str, tmp_path: Path, name: str = "spec.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def cli(*args, cwd: Path, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / "caterpillar"), *map(str, args)], cwd=cwd, capture_output=True, text=True,
                          timeout=kw.pop("timeout", 240), **kw)


# --------------------------------------------------------------------------- the spec and its design

@pytest.mark.parametrize("text, names", [
    ("duration: 5\ngrid: {p: [1]}\n", "config: missing"),
    ("config: model_ii\ngrid: {p: [1]}\n", "duration: missing"),
    ("config: model_ii\nduration: 5\n", "grid: a spec needs a design"),
    ("config: model_ii\nduration: 5\ngrid: {p: [1]}\nsweep: 1\n", "sweep: unknown key"),
    ("config: model_ii\nduration: 5\ngrid: {sigmaa: [1]}\n", "grid.sigmaa"),
    ("config: model_ii\nduration: 5\ngrid: {p: []}\n", "grid.p: must be a non-empty list"),
    ("config: model_ii\nduration: 5\ngrid: {seed: [1, 2]}\n", "grid.seed"),
    ("config: model_ii\nduration: -1\ngrid: {p: [1]}\n", "duration: must be"),
    ("config: model_ii\nduration: 5\nrandom: {n: 4, ranges: {p: [2, 1]}}\n", "random.ranges.p: high (1) must be above"),
    ("config: model_ii\nduration: 5\nlhs: {n: 4, ranges: {p: {low: 0, high: 1, log: true}}}\n", "log range"),
    ("config: model_ii\nduration: 5\nlhs: {n: 0, ranges: {p: [0, 1]}}\n", "lhs.n"),
    ("config: model_ii\nduration: 5\nrandom: {n: 2, ranges: {p: [0, 1]}}\nlhs: {n: 2, ranges: {p: [0, 1]}}\n",
     "lhs: give one of"),
    ("config: model_ii\nduration: 5\ngrid: {p: [1]}\nmaps: [[p, sigma]]\n", "maps[0]: sigma is not varied"),
    ("config: model_ii\nduration: 5\ngrid: {p: [1]}\nseeds: 0\n", "seeds: must be an integer >= 1"),
])
def test_a_bad_spec_is_refused_naming_the_key(tmp_path, text, names):
    with pytest.raises(explore.SpecError, match=None) as info:
        explore.load_spec(spec_of(text, tmp_path))
    assert names in str(info.value) and "spec.yaml" in str(info.value)


def test_a_bad_value_is_refused_naming_the_point_before_any_work(tmp_path):
    spec = explore.load_spec(spec_of("config: model_ii\nduration: 5\ngrid: {p: [1.0, -2.0]}\n", tmp_path))
    with pytest.raises(explore.SpecError, match=r"the point \{'p': -2.0\}: invalid parameter p"):
        explore.design(spec)
    with pytest.raises(explore.SpecError, match=r"the point \{'sigma': -1.0\}"):
        explore.explore(explore.load_spec(spec_of("config: model_ii\nduration: 5\nlhs: {n: 3, ranges: {sigma: [-1, 1]}}\n",
                                                  tmp_path)), tmp_path / "out", scheduler="tcp://unused:1")


def test_the_grid_is_every_combination_in_the_specs_order_with_every_seed(tmp_path):
    spec = explore.load_spec(spec_of(ISSUE_SPEC + "seeds: [3, 5]\nset: {epsilon: 0.3}\n", tmp_path))
    cfgs = explore.design(spec)
    got = [(c.sigma, c.p, c.seed) for c in cfgs]
    assert got == [(s, p, seed) for s in (0.0, 0.2, 0.4, 0.6) for p in (0.5, 1.0) for seed in (3, 5)]
    assert all(c.duration == 60.0 and c.epsilon == 0.3 and c.layout == "model_ii" for c in cfgs)


def test_a_latin_hypercube_has_one_point_in_every_stratum_of_every_parameter(tmp_path):
    text = ("config: model_ii\nduration: 5\nlhs:\n  n: 20\n  seed: 4\n  ranges:\n    sigma: [0.0, 1.0]\n"
            "    p: {low: 0.05, high: 10.0, log: true}\n    masses: [5, 8]\n    layout: {choices: [model_i, model_iii]}\n")
    cfgs = explore.design(explore.load_spec(spec_of(text, tmp_path)))
    assert len(cfgs) == 20
    sigma_strata = sorted(int(c.sigma * 20) for c in cfgs)
    p_strata = sorted(int((math.log(c.p) - math.log(0.05)) / (math.log(10.0) - math.log(0.05)) * 20) for c in cfgs)
    assert sigma_strata == list(range(20)) and p_strata == list(range(20))
    assert {c.masses for c in cfgs} == {5, 6, 7, 8} and {c.layout for c in cfgs} == {"model_i", "model_iii"}
    again = explore.design(explore.load_spec(spec_of(text, tmp_path)))
    assert [c.sigma for c in again] == [c.sigma for c in cfgs]  # the design's seed fixes it
    other = explore.design(explore.load_spec(spec_of(text.replace("seed: 4", "seed: 5"), tmp_path)))
    assert [c.sigma for c in other] != [c.sigma for c in cfgs]


def test_random_points_lie_in_their_ranges_crossed_with_the_grid(tmp_path):
    text = ("config: model_iii\nduration: 5\ngrid: {epsilon: [0.1, 0.3]}\n"
            "random: {n: 50, ranges: {sigma: [0.2, 0.4]}}\n")
    cfgs = explore.design(explore.load_spec(spec_of(text, tmp_path)))
    assert len(cfgs) == 100 and [c.epsilon for c in cfgs] == [0.1] * 50 + [0.3] * 50
    assert all(0.2 <= c.sigma <= 0.4 for c in cfgs) and len({c.sigma for c in cfgs}) == 50


def test_a_key_changes_with_every_parameter_and_nothing_else():
    base = config.load("model_ii")
    k = explore.point_key(base, 0.1)
    assert explore.point_key(base.replace(name="renamed"), 0.1) == k
    assert explore.point_key(config.load("model_ii"), 0.1) == k
    changed = {explore.point_key(base.replace(**{name: value}), 0.1) for name, value in
               (("sigma", 0.21), ("p", 9.0), ("masses", 11), ("seed", 1), ("duration", 61.0), ("layout", "model_i"),
                ("feedback", "printed"), ("alpha", (1.0,) * 12))}
    changed |= {explore.point_key(base, 0.05), explore.point_key(base, 0.1, code="other")}
    assert len(changed) == 10 and k not in changed


# --------------------------------------------------------------------------- the measures

def test_convergence_time_on_lags_that_settle_at_a_known_time():
    t = np.arange(0, 40.0, 0.1)
    final = np.array([0.5, 0.7])
    # three oscillators; pair lags theta_k - theta_k+1 are `final` from t = 10 s on, 1 rad off before
    lags = np.where(t[:, None] < 10.0 - 1e-9, final + 1.0, final)
    theta = np.stack([np.zeros_like(t), -lags[:, 0], -lags[:, 0] - lags[:, 1]], axis=1) + 0.3 * t[:, None]
    # the mean over the 20 samples ending at sample j is (119 - j) / 20 off for j in 100..118: < 0.1 from j = 118
    assert explore.convergence_time(t, theta, period=2.0) == pytest.approx(11.8)
    wobbly = theta.copy()
    wobbly[:, 1] += np.where(np.arange(len(t)) % 40 < 20, 0.5, -0.5)  # a lag that swings 1 rad every 4 s, to the end
    assert explore.convergence_time(t, wobbly, period=2.0) == math.inf


def test_a_row_is_the_reference_integrators_own_summary_whatever_the_batch():
    base = config.load("model_iii", {"duration": 20.0})
    cfgs = [base.replace(sigma=s, seed=i) for i, s in enumerate((0.0, 0.1, 0.3, 0.5, 0.8))]
    pts = [(explore.point_key(c, 0.1), explore.parameters(c)) for c in cfgs]
    together = explore.run_batch(pts, 0.1)
    alone = explore.run_batch(pts[3:4], 0.1)
    assert alone[0] == together[3]  # the same numbers, to the bit, in a batch of one or of five
    for c, row in zip(cfgs, together):
        s = analysis.summarize_trajectory(reference.simulate(c, record_dt=0.1, threads=1))
        assert (row["speed_cm_s"], row["distance_cm"], row["phase_lag_rad"], row["gait"]) == \
               (s["speed_cm_s"], s["distance_cm"], s["phase_lag_rad"], s["gait"])
        assert row["sigma"] == c.sigma and row["seed"] == c.seed and row["layout"] == "model_iii"
        assert row["converged"] == (row["converge_time_s"] is not None)


def test_batches_keep_apart_what_cannot_share_a_batch_and_respect_the_size():
    base = config.load("model_ii", {"duration": 5.0})
    todo = [(str(i), base.replace(masses=5 + i % 2, sigma=0.01 * i)) for i in range(21)]
    work = list(explore.batches(todo, 4))
    assert sorted(k for b in work for k, _ in b) == sorted(k for k, _ in todo)
    assert all(len(b) <= 4 and len({p["masses"] for _, p in b}) == 1 for b in work)
    assert sorted(len(b) for b in work) == [2, 3, 4, 4, 4, 4]  # 11 points of 5 masses: 4 + 4 + 3; 10 of 6: 4 + 4 + 2
    assert explore.auto_batch(10_000, 2) == explore.MAX_BATCH and explore.auto_batch(8, 2) == 1


def test_cells_take_the_most_frequent_gait_and_the_mean_speed(tmp_path):
    rows = [{"sigma": 0.1, "p": 1.0, "gait": g, "speed_cm_s": v, "layout": "model_ii"}
            for g, v in (("inching", 0.1), ("crawling", 0.2), ("inching", 0.6))]
    rows += [{"sigma": 0.2, "p": 1.0, "gait": g, "speed_cm_s": 0.0, "layout": "model_ii"} for g in ("stalled", "retrograde")]
    c = maps.cells(rows, "sigma", "p")
    assert c[(0.1, 1.0)] == {"gait": "inching", "speed_cm_s": pytest.approx(0.3), "n": 3}
    assert c[(0.2, 1.0)]["gait"] == "retrograde"  # a tie goes to the first in GAITS
    png = maps.draw(rows, "sigma", "p", tmp_path / "map.png", facet="layout")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match="no column 'omega'"):
        maps.draw(rows, "omega", "p", tmp_path / "x.png")


# --------------------------------------------------------------------------- on a cluster

def test_the_issue_spec_runs_as_written_and_its_table_is_the_reference_integrators(tmp_path):
    spec = spec_of(ISSUE_SPEC, tmp_path)
    r = cli("explore", spec, "--out", "out", "--workers", "2", "--csv", "--map", "sigma,p", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "8 points (0 already computed, 8 computed" in r.stdout
    table = pq.read_table(tmp_path / "out" / "explore.parquet")
    rows = table.to_pylist()
    assert [(row["point"], row["sigma"], row["p"]) for row in rows] == \
           [(i, s, p) for i, (s, p) in enumerate((s, p) for s in (0.0, 0.2, 0.4, 0.6) for p in (0.5, 1.0))]
    for row in rows:  # each row against the reference integrator run here, one config at a time
        cfg = config.load("model_ii", {"sigma": row["sigma"], "p": row["p"], "duration": 60.0})
        s = analysis.summarize_trajectory(reference.simulate(cfg, record_dt=0.1, threads=1))
        assert (row["speed_cm_s"], row["phase_lag_rad"], row["gait"]) == (s["speed_cm_s"], s["phase_lag_rad"], s["gait"])
        assert row["duration"] == 60.0 and row["config"] == "model_ii"
    assert (tmp_path / "out" / "explore.csv").read_text().count("\n") == 9
    assert (tmp_path / "out" / "map_sigma_p.png").stat().st_size > 10_000
    again = cli("explore", spec, "--out", "out", "--workers", "1", cwd=tmp_path)
    assert again.returncode == 0 and "8 points (8 already computed, 0 computed in 0 tasks" in again.stdout
    assert pq.read_table(tmp_path / "out" / "explore.parquet").equals(table)


def _parts(out: Path) -> int:
    return len(list((out / "parts").glob("part-*.parquet")))


def _wait(predicate, what: str, proc: subprocess.Popen | None = None, timeout: float = 120.0) -> None:
    end = time.monotonic() + timeout
    while not predicate():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"ended ({proc.returncode}) before {what}: {proc.stderr.read() if proc.stderr else ''}")
        if time.monotonic() > end:
            raise AssertionError(f"no {what} within {timeout:g} s")
        time.sleep(0.05)


STUDY = """\
config: model_iii
duration: 20
batch: 2
grid:
  sigma: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7]
  epsilon: [0.1, 0.2, 0.3]
seeds: 2
"""  # 48 points in 24 tasks


@pytest.mark.slow
def test_a_study_stopped_with_ctrl_c_resumes_computing_only_what_is_missing(tmp_path):
    spec = spec_of(STUDY, tmp_path)
    whole = cli("explore", spec, "--out", "whole", "--workers", "1", cwd=tmp_path)
    assert whole.returncode == 0, whole.stderr
    proc = subprocess.Popen([str(BIN / "caterpillar"), "explore", str(spec), "--out", "cut", "--workers", "1"],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait(lambda: _parts(tmp_path / "cut") >= 3, "3 finished tasks", proc)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == 130, err
    done = _parts(tmp_path / "cut")
    assert 3 <= done < 24 and not (tmp_path / "cut" / "explore.parquet").exists()
    resumed = cli("explore", spec, "--out", "cut", "--workers", "1", cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr
    assert f"48 points ({2 * done} already computed, {48 - 2 * done} computed" in resumed.stdout
    assert pq.read_table(tmp_path / "cut" / "explore.parquet").equals(pq.read_table(tmp_path / "whole" / "explore.parquet"))


def _address(sched_file: Path) -> str | None:
    """The address in a scheduler file, once it is there and whole."""
    try:
        return json.loads(sched_file.read_text())["address"]
    except (OSError, ValueError, KeyError):
        return None


@pytest.fixture
def dask_cluster(tmp_path):
    """A real cluster: `dask scheduler` and two `dask worker` processes (one thread each), torn down
    on every exit path. Yields (address, [worker processes])."""
    sched_file = tmp_path / "scheduler.json"
    logs = tmp_path / "dask"
    logs.mkdir()
    procs = []

    def start(*args, name):
        log = open(logs / f"{name}.log", "w")
        p = subprocess.Popen([str(BIN / "dask"), *args], cwd=logs, stdout=log, stderr=subprocess.STDOUT,
                             start_new_session=True)
        log.close()
        procs.append(p)
        return p

    try:
        start("scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard", "--scheduler-file",
              str(sched_file), name="scheduler")
        _wait(lambda: _address(sched_file) is not None, "the scheduler's address", procs[0], timeout=60)
        address = _address(sched_file)
        workers = [start("worker", address, "--nthreads", "1", "--nworkers", "1", "--no-dashboard",
                         "--name", f"w{i}", name=f"worker{i}") for i in range(2)]
        from distributed import Client

        with Client(address, timeout="30s") as c:
            c.wait_for_workers(2, timeout=60)
        yield address, workers
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


@pytest.mark.slow
def test_a_real_cluster_gives_the_local_clusters_table_and_loses_nothing_to_a_killed_worker(tmp_path, dask_cluster):
    address, workers = dask_cluster
    spec = spec_of(STUDY, tmp_path)
    # locally on one worker in tasks of its own size (6 points), on the cluster in tasks of 2
    unbatched = spec_of(STUDY.replace("batch: 2\n", ""), tmp_path, "unbatched.yaml")
    local = cli("explore", unbatched, "--out", "local", "--workers", "1", cwd=tmp_path)
    assert "in 8 tasks" in local.stdout
    assert local.returncode == 0, local.stderr
    remote = cli("explore", spec, "--out", "remote", "--scheduler", address, cwd=tmp_path)
    assert remote.returncode == 0, remote.stderr
    reference_table = pq.read_table(tmp_path / "local" / "explore.parquet")
    assert pq.read_table(tmp_path / "remote" / "explore.parquet").equals(reference_table)

    # again into a fresh folder; one worker is killed once the study is under way
    proc = subprocess.Popen([str(BIN / "caterpillar"), "explore", str(spec), "--out", "killed", "--scheduler", address],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    from distributed import Client

    try:
        with Client(address, timeout="30s") as watcher:
            w0 = next(a for a, w in watcher.scheduler_info(n_workers=-1)["workers"].items() if w["name"] == "w0")

            def w0_busy() -> bool:
                return any(str(k).startswith("explore-") for k in watcher.processing().get(w0, ()))

            _wait(lambda: _parts(tmp_path / "killed") >= 1 and w0_busy(), "a finished task and w0 at work", proc)
            os.killpg(workers[0].pid, signal.SIGKILL)  # it dies with a task of the study in hand
        out, err = proc.communicate(timeout=180)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == 0, err
    assert workers[0].wait(timeout=10) != 0
    assert "48 points (0 already computed, 48 computed" in out
    assert pq.read_table(tmp_path / "killed" / "explore.parquet").equals(reference_table)


def test_an_unreachable_scheduler_is_named(tmp_path):
    spec = spec_of(ISSUE_SPEC.replace("duration: 60", "duration: 1"), tmp_path)
    r = cli("explore", spec, "--out", "o", "--scheduler", "localhost:8786", cwd=tmp_path)
    assert r.returncode == 2 and "--scheduler 'localhost:8786': give the scheduler's address as tcp://" in r.stderr


def test_diffusion_alone_synchronises_the_segments_so_no_wave_forms():
    """Identical oscillators coupled by diffusion alone (sigma = 0) fall into step (eq. 2.6 with the
    feedback term off): no wave; with the feedback on, Model (ii)'s wave forms."""
    base = config.load("model_ii", {"duration": 60.0, "epsilon": 0.8})
    cfgs = [base.replace(sigma=0.0), base.replace(sigma=0.4)]
    rows = explore.run_batch([(explore.point_key(c, 0.1), explore.parameters(c)) for c in cfgs], 0.1)
    assert [r["wave"] for r in rows] == [False, True]
    assert maps.gait_of(rows[0]) == "no wave" and maps.gait_of(rows[1]) == rows[1]["gait"]
