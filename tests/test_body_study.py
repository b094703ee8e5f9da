"""`caterpillar reproduce --study body`: the open question on the body with weight, its analysis
and the robot's body configs."""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from caterpillar_bringup.science import analysis, body_study, config, reference

pytest.importorskip("mujoco")


def test_the_robot_body_is_the_robot_with_weight():
    # The body configs are the robot of section 3 (robot_crawling/robot_inching) and only add what the body
    # with weight needs: every chain key but the soft body's mass is the robot's own.
    body_keys = {"name", "plant", "m", *config.BODY_PARAMETERS}
    for layout in ("crawling", "inching"):
        robot, body = config.load(f"robot_{layout}"), config.load(f"robot_body_{layout}")
        for key in set(vars(robot)) - body_keys:
            assert getattr(body, key) == getattr(robot, key), key
        assert body.plant == "mujoco" and body.alphas() == robot.alphas()
        # heavy enough that no segment lifts a module: its weight is many times what the bending of
        # a fully contracted segment holds up (B * arch * 2A over one segment's lever)
        assert body.m + body.motor_mass > 20 * body.bending_stiffness * body.arch * 2 * body.A / (body.gravity * body.L_bar)
        assert body.arch > 0 and body.belly_grip > 0


def test_ranking_flip_interpolates_in_log_mass():
    # crawl - inch: +1, -1, +0.5 -> one change half-way between 0.01 and 0.1 in log mass (10^-1.5), and one
    # two thirds of the way from 0.1 to 1 (10^(-1 + 2/3))
    flips = body_study.ranking_flip([0.01, 0.1, 1.0], [2.0, 1.0, 1.0], [1.0, 2.0, 0.5])
    assert flips == pytest.approx([10 ** -1.5, 10 ** (-1 + 2 / 3)])
    assert body_study.ranking_flip([0.01, 0.1], [1.0, 1.0], [0.5, 0.9]) == []
    assert body_study.ranking_flip([0.01, 0.1, 1.0], [1.0, 1.0, 1.0], [0.5, 1.0, 2.0]) == [0.1]


def _table(lift, masses, crawl, inch):
    return [{"lift": lift, "module_mass": m, "crawling_cm_s": c, "inching_cm_s": i, "ratio": i / c,
             "robot_ranking": i < c} for m, c, i in zip(masses, crawl, inch)]


def test_the_sentence_says_what_the_table_says():
    never = body_study.sentence("robot", _table(False, [0.01, 1.0], [1.0, 1.0], [1.2, 1.5]))
    assert "never appears" in never and "1.20 at 0.01 g" in never and "1.50 at 1 g" in never
    always = body_study.sentence("robot", _table(True, [0.01, 1.0], [1.0, 1.0], [0.5, 0.9]))
    assert "always holds" in always
    light = body_study.sentence("caterpillar", _table(True, [0.01, 0.1, 1.0], [2.0, 1.0, 1.0], [1.0, 2.0, 3.0]))
    assert "only for the light modules" in light and f"{10 ** -1.5:.3g} g" in light
    assert light.startswith("On the caterpillar's body")


def test_a_body_the_engine_loses_is_a_row_that_says_so(monkeypatch):
    from plant_sim.mujoco_body import BodyUnstable

    def lost(*args, **kwargs):
        raise BodyUnstable("the MuJoCo body became unstable at t = 1.000 s")

    monkeypatch.setattr(reference, "simulate_body", lost)
    point = body_study.points(body_study.QUICK)[0]
    row = body_study.run_point(point, body_study.QUICK)
    assert row["gait"] == "lost" and "unstable" in row["error"] and math.isnan(row["speed_cm_s"])
    assert body_study.mean_rows([row], "mass")[0]["lost"] == 1


def test_a_point_s_mean_leaves_out_the_runs_the_engine_lost_and_counts_them():
    def row(seed, speed, error=None):
        return {"study": "mass", "body": "robot", "layout": "crawling", "motor_mass": 0.0, "lift": True, "slope": 0.0,
                "step_height": 0.0, "seed": seed, "speed_cm_s": math.nan if error else speed,
                "gait": "lost" if error else "crawling", "lift_cm": math.nan if error else 0.1, "on_step": False,
                "error": error}

    some = body_study.mean_rows([row(0, 0.1), row(1, 0.3), row(2, 0, "the MuJoCo body folded")], "mass")[0]
    assert (some["speed_cm_s"], some["spread_cm_s"], some["gait"]) == (pytest.approx(0.2), pytest.approx(0.2), "crawling")
    assert (some["seeds"], some["lost"], some["lift_cm"]) == (3, 1, 0.1)
    every = body_study.mean_rows([row(0, 0, "folded"), row(1, 0, "folded")], "mass")[0]
    assert math.isnan(every["speed_cm_s"]) and every["gait"] == "lost" and every["lost"] == 2
    # a mass where every run was lost says nothing about the ranking: the sentence reads the others
    table = _table(True, [0.01, 0.1, 1.0], [2.0, 1.0, 1.0], [1.0, 2.0, 3.0])
    table[1].update(crawling_cm_s=math.nan, ratio=math.nan, robot_ranking=False)
    assert "only for the light modules" in body_study.sentence("robot", table)


def test_a_step_starts_ahead_of_the_head():
    plan = body_study.QUICK
    step = next(p for p in body_study.points(plan) if p["step_height"] > 0)
    cfg = body_study.point_config(step, plan)
    assert cfg.step_height == step["step_height"] == plan.steps[0]
    assert cfg.step_at == pytest.approx((cfg.masses - 1) * cfg.L_bar + plan.step_ahead)
    flat = next(p for p in body_study.points(plan) if p["study"] == "mass" and not p["lift"])
    assert body_study.point_config(flat, plan).arch == 0.0


@pytest.mark.slow  # about 20 s: 28 short runs on a 2-worker cluster
def test_reproduce_body_study_quick_writes_figures_table_and_rows(tmp_path):
    exe = str(Path(sys.executable).with_name("caterpillar"))
    out = subprocess.run([exe, "reproduce", "--quick", "--study", "body", "--no-progress", "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    for name in ("body_mass.png", "body_terrain.png", "body.json", "body.md"):
        assert (tmp_path / name).stat().st_size > 0, name
    res = json.loads((tmp_path / "body.json").read_text())
    rows = res["rows"]
    plan = body_study.QUICK
    assert len(rows) == len(body_study.points(plan))
    assert not [r for r in rows if r["error"]]
    # a row's speed is the reference's own, recomputed here from the config and the row's parameters
    row = next(r for r in rows if r["study"] == "mass" and r["layout"] == "inching" and r["lift"])
    cfg = config.load("robot_body_inching", {"motor_mass": row["motor_mass"], "arch": plan.lift_arch,
                                             "seed": row["seed"], "duration": plan.duration})
    s = analysis.summarize_trajectory(reference.simulate_body(cfg, record_dt=plan.record_dt), 0)
    assert row["speed_cm_s"] == pytest.approx(s["speed_cm_s"], abs=1e-12) and row["gait"] == s["gait"]
    # the table's ranking is the rows' (one seed: the mean is the row)
    by = {(r["layout"], r["motor_mass"], r["lift"]): r["speed_cm_s"] for r in rows if r["study"] == "mass"}
    for t in res["bodies"]["robot"]["mass"]:
        inch, crawl = by[("inching", t["motor_mass"], t["lift"])], by[("crawling", t["motor_mass"], t["lift"])]
        assert t["robot_ranking"] == (inch < crawl)
    md = (tmp_path / "body.md").read_text()
    assert res["bodies"]["robot"]["sentence"] in md and res["bodies"]["robot"]["sentence"] in out.stdout


def test_a_body_that_cannot_lift_crawls_on_flat_ground_as_the_chain_of_its_mass():
    # On flat ground, unable to lift and with no legless module to drag, every leg carries its module's
    # weight and grips as eq. 2.4 says: the body is the paper's chain with the module's mass (what the mass
    # study's rows without lift rest on), to the validation's 1 % of the speed.
    motor = 0.3
    body = config.load("robot_body_crawling", {"motor_mass": motor, "arch": 0.0, "duration": 30.0})
    chain = config.load("robot_crawling", {"m": body.m + motor, "duration": 30.0})
    s_body = analysis.summarize_trajectory(reference.simulate_body(body), 0)
    s_chain = analysis.summarize_trajectory(reference.simulate(chain), 0)
    assert s_body["speed_cm_s"] == pytest.approx(s_chain["speed_cm_s"], rel=0.01)
    assert s_body["gait"] == s_chain["gait"]
