"""`caterpillar reproduce --quick`: every figure, results.json and the claims table."""

import json
import math
import os
import subprocess
import sys
from dataclasses import asdict

import pytest

from caterpillar_bringup.science import analysis, config, reference

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_reproduce_quick_writes_figures_json_and_table(tmp_path):
    exe = os.path.join(os.path.dirname(sys.executable), "caterpillar")
    out = subprocess.run([exe, "reproduce", "--quick", "--no-progress", "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=240)
    assert out.returncode == 0, out.stderr
    for name in ("fig4.png", "fig5_printed.png", "fig5_rescaled.png", "fig7.png", "fig9.png", "scale_scan.png"):
        data = (tmp_path / name).read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 20_000, name
    from PIL import Image

    gif = Image.open(tmp_path / "crawl_vs_inch.gif")  # Models (ii) and (iii) side by side
    assert gif.format == "GIF" and gif.n_frames == 17 and gif.size[0] > 2 * gif.size[1]  # 4 s at 2x, 8 fps
    res = json.loads((tmp_path / "results.json").read_text())
    assert set(res["readings"]) == {"printed", "rescaled"}
    claims = res["claims"]
    assert len(claims) == 2 * 10 and all(isinstance(c["holds"], bool) for c in claims)
    table = (tmp_path / "results.md").read_text()
    assert table.count("| printed |") >= 10 and table.count("| rescaled |") >= 10
    # The reported number is the reference integrator's, recomputed here independently of reproduce.
    plan = res["plan"]
    cfg = config.load("model_iii", {"duration": plan["duration"], "seed": 0, "feedback": "printed"})
    direct = analysis.summarize_trajectory(reference.simulate(cfg, record_dt=plan["record_dt"]))
    reported = res["readings"]["printed"]["models"]["model_iii"]
    assert reported["speed_cm_s"] == pytest.approx(direct["speed_cm_s"], rel=1e-9)
    assert reported["phase_lag_rad"] == pytest.approx(direct["phase_lag_rad"], rel=1e-9)
    # rescaled reading really is sigma x the documented scale
    assert res["rescaled_feedback_scale"] == config.RESCALED_FEEDBACK_SCALE
    assert 0 < reported["phase_lag_rad"] < 2 * math.pi
    # the map the paper never drew: its figure, its sentence in results.md, and its table's rows are the
    # reference integrator's (one recomputed here)
    assert (tmp_path / "map_sigma_epsilon.png").read_bytes().startswith(PNG_MAGIC)
    assert res["map"]["points"] == 3 * len(plan["map_sigma"]) * len(plan["map_epsilon"]) * plan["seeds"]
    assert res["map"]["sentence"] in table and "no wave" in res["map"]["sentence"]
    import pyarrow.parquet as pq

    rows = pq.read_table(tmp_path / "map" / "explore.parquet").to_pylist()
    row = next(r for r in rows if (r["layout"], r["sigma"], r["epsilon"]) == ("model_iii", 0.4, 0.1))
    cfg = config.load("model_ii", {"layout": "model_iii", "sigma": 0.4, "epsilon": 0.1, "duration": plan["map_duration"]})
    direct = analysis.summarize_trajectory(reference.simulate(cfg, record_dt=plan["record_dt"]))
    assert (row["speed_cm_s"], row["gait"]) == (direct["speed_cm_s"], direct["gait"])


def test_reproduce_loads_the_same_configs_as_config_load():
    # reproduce reads each config file once and applies the overrides itself: the result must be
    # the ModelConfig that config.load builds from the file and the overrides.
    from caterpillar_bringup.science import reproduce

    for name, overrides in (("model_ii", {"feedback": "rescaled", "feedback_scale": 6.0, "seed": 2, "duration": 40.0}),
                            ("model_iii", {"p": 0.05, "seed": 1, "duration": 400.0}),
                            ("robot_inching", {"feedback": "printed", "seed": 0, "duration": 300.0})):
        assert reproduce._load(name, overrides) == config.load(name, overrides)
    assert reproduce._load("model_iii", {"p": 0.05}) != config.load("model_iii", {"p": 0.1})


@pytest.mark.slow
def test_reproduce_on_mujoco_runs_every_experiment_on_the_body_with_weight(tmp_path):
    # A plan of a few seconds per run: what is checked is where the runs go, not what they show. In a
    # process of its own, as the command runs (its Dask cluster's helpers end with it).
    from caterpillar_bringup.science import reproduce

    plan = reproduce.Plan(duration=4.0, sweep_duration=2.0, robot_duration=2.0, seeds=1, p_values=(10.0, 0.1),
                          scales=(1.0, 5.0), readings=("rescaled",), map_duration=2.0, map_sigma=(0.0, 0.4),
                          map_epsilon=(0.1,), plant="mujoco")
    script = ("import sys; from caterpillar_bringup.science import reproduce as r; "
              f"r.main(sys.argv[1], progress=False, plant='mujoco', plan=r.Plan(**{asdict(plan)!r}))")
    out = subprocess.run([sys.executable, "-c", script, str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    res = json.loads((tmp_path / "results.json").read_text())
    assert res["plan"]["plant"] == "mujoco" and set(res["readings"]) == {"rescaled"}
    assert len(res["claims"]) == 10 and all(isinstance(c["holds"], bool) for c in res["claims"])
    for name in ("fig4.png", "fig5_rescaled.png", "fig7.png", "fig9.png", "scale_scan.png", "map_sigma_epsilon.png"):
        assert (tmp_path / name).read_bytes().startswith(PNG_MAGIC), name
    assert not (tmp_path / "fig5_printed.png").exists()
    assert "body with weight in MuJoCo" in (tmp_path / "results.md").read_text()
    # The reported numbers are the MuJoCo body's, run here directly; the robot is the robot's own body.
    rescaled = reproduce.readings()["rescaled"]
    for key, name, duration in (("models", "model_ii", plan.duration),
                                ("robot", "robot_body_crawling", plan.robot_duration)):
        cfg = config.load(name, {**rescaled, "plant": "mujoco", "seed": 0, "duration": duration})
        direct = analysis.summarize_trajectory(reference.simulate_body(cfg, record_dt=plan.record_dt))
        reported = res["readings"]["rescaled"][key]["robot_crawling" if key == "robot" else name]
        assert reported["speed_cm_s"] == pytest.approx(direct["speed_cm_s"], rel=1e-9), name
        assert reported["phase_lag_rad"] == pytest.approx(direct["phase_lag_rad"], rel=1e-9), name
    chain = analysis.summarize_trajectory(reference.simulate(config.load("robot_crawling", {**rescaled, "duration": 2.0})))
    assert res["readings"]["rescaled"]["robot"]["robot_crawling"]["speed_cm_s"] != chain["speed_cm_s"]
    import pyarrow.parquet as pq

    rows = pq.read_table(tmp_path / "map" / "explore.parquet").to_pylist()
    assert len(rows) == 3 * 2 and {r["plant"] for r in rows} == {"mujoco"}


def test_reproduce_refuses_an_unknown_plant(tmp_path):
    from caterpillar_bringup.science import reproduce
    from segment_controller.errors import ParameterError

    with pytest.raises(ParameterError, match="plant"):
        reproduce.main(str(tmp_path), plant="gazebo")
    assert not list(tmp_path.iterdir())


def test_concat_of_a_batch_s_runs_is_the_batch():
    cfgs = [config.load("model_ii", {"seed": s, "duration": 2.0}) for s in (0, 1, 2)]
    traj = reference.simulate(cfgs, record_dt=0.5)
    joined = reference.concat([traj.run(2), traj.run(0), traj.run(1)])
    assert [c.seed for c in joined.configs] == [2, 0, 1]
    for name in ("x", "theta", "alpha", "final_x", "final_v", "final_theta"):
        assert (getattr(joined, name) == getattr(traj, name)[[2, 0, 1]]).all(), name
    assert joined.z is None
    with pytest.raises(ValueError, match="different times"):
        reference.concat([traj, reference.simulate(cfgs[0], record_dt=1.0)])
