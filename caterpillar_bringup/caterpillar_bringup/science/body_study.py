"""`caterpillar reproduce --study body`: the paper's open question on the body with weight (MuJoCo).

The paper's model says inching is faster than crawling; its robot inched slower, and the paper
suggests why: the motors' weight keeps the robot from lifting the middle of its body as inching
caterpillars do. This study asks the body with weight (plant_sim.body):

- mass: the speed of the crawling and the inching layouts as each module's motor grows from
  nothing (a light, caterpillar-like body that lifts its contracted segments) to the robot's
  (too heavy for any segment to lift), with the ability to lift (`arch` > 0) and without
  (`arch` = 0), for the robot's 4-segment body and the caterpillar's 11; where the inching layout
  is slower than the crawling one, the robot's ranking holds; `ranking_flip` finds the mass at
  which it changes;
- terrain: the two layouts of the light body on slopes (up and down) and over a step, and
  whether each still forms its gait.

Writes OUT/body_mass.png, OUT/body_terrain.png, OUT/body.json and OUT/body.md. The runs go to
an embedded Dask cluster, one run per task (reference.simulate_body: the node graph's schedule).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import analysis, config, explore, figures, reference

LAYOUTS = ("crawling", "inching")
# each body: its crawling and its inching config, and the overrides that make it the body of the study
BODIES: dict[str, dict[str, Any]] = {
    "robot": {"label": "the robot's body (4 segments)",
              "configs": {"crawling": "robot_body_crawling", "inching": "robot_body_inching"}, "set": {}},
    "caterpillar": {"label": "the caterpillar's body (11 segments)",
                    "configs": {"crawling": "model_ii", "inching": "model_iii"},
                    # the robot body's own keys, on the paper's 12-mass layouts
                    "set": {"plant": "mujoco", "m": 0.01, "arch": 1.0, "belly_grip": 1.0}},
}
COLOR = {"crawling": "tab:orange", "inching": "tab:green"}


@dataclass(frozen=True)
class Plan:
    """How long, how often and over what the study runs."""

    duration: float  # s per run
    seeds: int  # initial phases per point
    motor_masses: tuple[float, ...]  # g added to every module (the robot body's motor_mass)
    bodies: tuple[str, ...]  # keys of BODIES
    slopes: tuple[float, ...]  # degrees, positive uphill
    steps: tuple[float, ...]  # cm, a step's height
    terrain_motor_mass: float = 0.01  # g: the terrain runs' body, light enough to lift
    lift_arch: float = 1.0  # the arch of a body that can lift (0: one that cannot)
    step_ahead: float = 0.5  # cm: the step starts this far ahead of the head
    record_dt: float = 0.1


FULL = Plan(duration=100.0, seeds=3, motor_masses=(0.0, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0),
            bodies=("robot", "caterpillar"), slopes=(-5.0, -2.0, -1.0, 1.0, 2.0, 5.0), steps=(0.01, 0.02, 0.03, 0.05))
QUICK = Plan(duration=20.0, seeds=1, motor_masses=(0.0, 0.05, 1.0), bodies=("robot",), slopes=(-2.0, 2.0),
             steps=(0.02,))


def points(plan: Plan) -> list[dict[str, Any]]:
    """Every run of the study: {study, body, layout, seed, set (the config overrides), ...}."""
    out = []
    for body in plan.bodies:
        b = BODIES[body]
        for layout in LAYOUTS:
            base = {**b["set"], "duration": plan.duration}
            for seed in range(plan.seeds):
                for motor in plan.motor_masses:
                    for lift in (True, False):
                        out.append({"study": "mass", "body": body, "layout": layout, "seed": seed,
                                    "motor_mass": motor, "lift": lift, "slope": 0.0, "step_height": 0.0,
                                    "set": {**base, "seed": seed, "motor_mass": motor,
                                            "arch": plan.lift_arch if lift else 0.0}})
                terrain = [("slope", s) for s in (0.0, *plan.slopes)] + [("step_height", h) for h in plan.steps]
                for key, value in terrain:
                    ov = {**base, "seed": seed, "motor_mass": plan.terrain_motor_mass, "arch": plan.lift_arch,
                          key: value}
                    out.append({"study": "terrain", "body": body, "layout": layout, "seed": seed,
                                "motor_mass": plan.terrain_motor_mass, "lift": True,
                                "slope": ov.get("slope", 0.0), "step_height": ov.get("step_height", 0.0),
                                "set": ov})
    return out


def point_config(point: dict[str, Any], plan: Plan) -> config.ModelConfig:
    """The config of one run: the body's config with the point's overrides; a step starts
    `step_ahead` in front of the head's starting place (the resting body's length)."""
    cfg = config.load(BODIES[point["body"]]["configs"][point["layout"]], point["set"])
    if point["step_height"] > 0:
        cfg = config.from_mapping({"step_at": (cfg.masses - 1) * cfg.L_bar + plan.step_ahead}, base=cfg)
    return cfg


def run_point(point: dict[str, Any], plan: Plan) -> dict[str, Any]:
    """Run one point on the body with weight: speed, gait, phase lag, the mid-body's highest lift
    over the run's second half, and (for a step) whether the whole body got onto it. A body the
    engine lost (plant_sim.mujoco_body.BodyUnstable) is a row with `error` and no speed."""
    from plant_sim.mujoco_body import BodyUnstable

    cfg = point_config(point, plan)
    row = {k: v for k, v in point.items() if k != "set"}
    t0 = time.perf_counter()
    try:
        traj = reference.simulate_body(cfg, record_dt=plan.record_dt)
    except BodyUnstable as exc:
        return {**row, "error": str(exc), "speed_cm_s": math.nan, "gait": "lost", "phase_lag_rad": math.nan,
                "lift_cm": math.nan, "on_step": False, "wall_s": time.perf_counter() - t0}
    s = analysis.summarize_trajectory(traj, 0)
    half = traj.t >= traj.t[-1] / 2
    ground = cfg.module_radius + np.where(traj.x[0][half] >= cfg.step_at, cfg.step_height, 0.0)
    inner = slice(1, cfg.masses - 1)
    lift = float((traj.z[0][half] - ground)[:, inner].max())
    return {**row, "error": None, "speed_cm_s": s["speed_cm_s"], "gait": s["gait"],
            "phase_lag_rad": s["phase_lag_rad"], "lift_cm": lift,
            "on_step": bool(point["step_height"] > 0 and traj.final_x[0][0] >= cfg.step_at),
            "wall_s": time.perf_counter() - t0}


def run(plan: Plan, workers: int | None = None, progress: bool = False) -> list[dict[str, Any]]:
    """Every point of `plan`, one Dask task each on an embedded LocalCluster; rows in points' order."""
    return explore.map_tasks(run_point, points(plan), desc="body study", progress=progress, workers=workers,
                             plan=plan)


# --------------------------------------------------------------------------- analysis

def mean_rows(rows: list[dict[str, Any]], study: str, **match: Any) -> list[dict[str, Any]]:
    """The rows of `study` that match, averaged over seeds: one per (body, layout, motor_mass,
    lift, slope, step_height), with the mean speed, its spread over seeds, the gaits and the lift
    of the runs the engine did not lose, and how many it lost (all lost: NaN, gait "lost")."""
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for r in rows:
        if r["study"] == study and all(r[k] == v for k, v in match.items()):
            key = (r["body"], r["layout"], r["motor_mass"], r["lift"], r["slope"], r["step_height"])
            groups.setdefault(key, []).append(r)
    out = []
    for (body, layout, motor, lift, slope, step), every in groups.items():
        rs = [r for r in every if r["error"] is None]
        # every run lost: a row of one lost run (NaN speed and lift, gait "lost") stands for the point
        rs = rs or every[:1]
        speeds = np.array([r["speed_cm_s"] for r in rs])
        gaits = [r["gait"] for r in rs]
        out.append({"body": body, "layout": layout, "motor_mass": motor, "lift": lift, "slope": slope,
                    "step_height": step, "speed_cm_s": float(speeds.mean()), "spread_cm_s": float(np.ptp(speeds)),
                    "gait": max(set(gaits), key=gaits.count), "gaits": sorted(set(gaits)),
                    "lift_cm": float(np.max([r["lift_cm"] for r in rs])), "seeds": len(every),
                    "on_step": sum(bool(r["on_step"]) for r in every),
                    "lost": sum(r["error"] is not None for r in every)})
    return out


def ranking_flip(masses, crawl, inch) -> list[float]:
    """Where inching stops or starts being slower than crawling along a mass sweep: every module
    mass (g) at which crawl - inch changes sign, interpolated linearly in log mass between the two
    masses around the change (an exact tie is its own mass)."""
    m = np.asarray(masses, dtype=float)
    d = np.asarray(crawl, dtype=float) - np.asarray(inch, dtype=float)
    out = []
    for i in range(len(m) - 1):
        if d[i] == 0:
            out.append(float(m[i]))
        elif d[i] * d[i + 1] < 0:
            a, b = math.log(m[i]), math.log(m[i + 1])
            out.append(float(math.exp(a + (b - a) * d[i] / (d[i] - d[i + 1]))))
    if len(d) and d[-1] == 0:
        out.append(float(m[-1]))
    return out


def mass_table(rows: list[dict[str, Any]], body: str, m: float) -> list[dict[str, Any]]:
    """Per motor mass and lift: each layout's speed and gait, the ratio inching/crawling and whether
    the robot's ranking (inching slower) holds."""
    means = {(r["layout"], r["motor_mass"], r["lift"]): r for r in mean_rows(rows, "mass", body=body)}
    out = []
    for lift in (True, False):
        for motor in sorted({k[1] for k in means}):
            c, i = means.get(("crawling", motor, lift)), means.get(("inching", motor, lift))
            if c is None or i is None:
                continue
            out.append({"lift": lift, "motor_mass": motor, "module_mass": m + motor,
                        "crawling_cm_s": c["speed_cm_s"], "crawling_gait": c["gait"],
                        "inching_cm_s": i["speed_cm_s"], "inching_gait": i["gait"],
                        "ratio": i["speed_cm_s"] / c["speed_cm_s"] if c["speed_cm_s"] else math.nan,
                        "robot_ranking": i["speed_cm_s"] < c["speed_cm_s"],
                        "lift_cm": max(c["lift_cm"], i["lift_cm"]), "spread_cm_s": max(c["spread_cm_s"], i["spread_cm_s"]),
                        "lost": c["lost"] + i["lost"]})
    return out


def sentence(body: str, table: list[dict[str, Any]]) -> str:
    """Whether the body reproduces the robot's ranking (inching slower), with lift and without, and
    at which module mass it flips: from the table, never assumed."""
    parts = []
    for lift in (True, False):
        # not where every run of a layout was lost (its speed NaN)
        t = [r for r in table if r["lift"] == lift and math.isfinite(r["crawling_cm_s"] + r["inching_cm_s"])]
        if not t:
            continue
        holds = [r for r in t if r["robot_ranking"]]
        what = "able to lift (arch > 0)" if lift else "unable to lift (arch = 0)"
        if not holds:
            parts.append(f"{what}, inching is faster at every mass ({_ratios(t)}): the robot's ranking never appears")
        elif len(holds) == len(t):
            parts.append(f"{what}, inching is slower at every mass ({_ratios(t)}): the robot's ranking always holds")
        else:
            flips = ranking_flip([r["module_mass"] for r in t], [r["crawling_cm_s"] for r in t],
                                 [r["inching_cm_s"] for r in t])
            where = ", ".join(f"{f:.3g} g" for f in flips)
            light = "light" if t[0]["robot_ranking"] else "heavy"
            parts.append(f"{what}, inching is slower (the robot's ranking) only for the {light} modules, "
                         f"and the ranking flips at a module mass of {where} ({_ratios(t)})")
    return f"On {BODIES[body]['label']}: " + "; ".join(parts) + "."


def _ratios(t: list[dict[str, Any]]) -> str:
    return "inching/crawling " + ", ".join(f"{r['ratio']:.2f} at {r['module_mass']:.3g} g" for r in (t[0], t[-1]))


# --------------------------------------------------------------------------- figures and report

def fig_mass(rows: list[dict[str, Any]], plan: Plan, masses: dict[str, float], path: Path) -> None:
    """Speed against module mass, crawling and inching, with lift (solid) and without (dashed), a panel
    per body; a hollow marker where the layout's majority gait is not its own."""
    plt = figures.pyplot()
    fig, axes = plt.subplots(1, len(plan.bodies), figsize=(6 * len(plan.bodies), 4.5), squeeze=False)
    for ax, body in zip(axes[0], plan.bodies):
        means = mean_rows(rows, "mass", body=body)
        for layout in LAYOUTS:
            for lift in (True, False):
                rs = sorted((r for r in means if r["layout"] == layout and r["lift"] == lift),
                            key=lambda r: r["motor_mass"])
                mm = [masses[body] + r["motor_mass"] for r in rs]
                ax.plot(mm, [r["speed_cm_s"] for r in rs], "-" if lift else "--", color=COLOR[layout],
                        label=f"{layout} layout, {'can lift' if lift else 'cannot lift'}")
                for x, r in zip(mm, rs):
                    own = r["gait"] == layout
                    ax.plot(x, r["speed_cm_s"], "o", mec=COLOR[layout], mfc=COLOR[layout] if own else "white")
        ax.set_xscale("log")
        ax.set_xlabel("module mass m + motor_mass (g)")
        ax.set_ylabel("speed (cm/s)")
        ax.set_title(BODIES[body]["label"])
        ax.legend(fontsize=8)
    fig.suptitle("Speed against the motor modules' mass\n(hollow: the layout's gait is not its own)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_terrain(rows: list[dict[str, Any]], plan: Plan, path: Path) -> None:
    """Speed on slopes and over steps for the two layouts of the light body, a row per body."""
    plt = figures.pyplot()
    fig, axes = plt.subplots(len(plan.bodies), 2, figsize=(11, 4 * len(plan.bodies)), squeeze=False)
    for row, body in enumerate(plan.bodies):
        means = mean_rows(rows, "terrain", body=body)
        for layout in LAYOUTS:
            slope = sorted((r for r in means if r["layout"] == layout and r["step_height"] == 0),
                           key=lambda r: r["slope"])
            step = sorted((r for r in means if r["layout"] == layout and r["slope"] == 0),
                          key=lambda r: r["step_height"])
            for ax, rs, key in ((axes[row, 0], slope, "slope"), (axes[row, 1], step, "step_height")):
                ax.plot([r[key] for r in rs], [r["speed_cm_s"] for r in rs], "-", color=COLOR[layout],
                        label=f"{layout} layout")
                for r in rs:
                    ax.plot(r[key], r["speed_cm_s"], "o", mec=COLOR[layout],
                            mfc=COLOR[layout] if r["gait"] == layout else "white")
        axes[row, 0].set_xlabel("slope (degrees, positive uphill)")
        axes[row, 1].set_xlabel("step height (cm; a module's radius is 0.1)")
        for ax in axes[row]:
            ax.axhline(0, color="grey", lw=0.8)
            ax.set_ylabel("speed (cm/s)")
            ax.set_title(BODIES[body]["label"])
            ax.legend(fontsize=8)
    fig.suptitle(f"Terrain: the light body ({plan.terrain_motor_mass:g} g motors, able to lift); "
                 "hollow: the layout's gait is not its own")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def markdown(res: dict[str, Any]) -> str:
    """body.md: the sentence, the mass table and the terrain table of each body."""
    plan = res["plan"]
    lines = ["# The paper's open question on the body with weight", "",
             f"Runs: {plan['duration']:g} s each, {plan['seeds']} seed(s) per point; speeds are means over the seeds. "
             f"\"Can lift\": arch = {plan['lift_arch']:g}; \"cannot\": arch = 0. Figures: body_mass.png, body_terrain.png. "
             "A run the engine lost (the body folded or could not be integrated) is left out of its point's mean "
             "and counted as lost.",
             ""]
    for body, b in res["bodies"].items():
        lines += [f"## {BODIES[body]['label'].capitalize()}", "", b["sentence"], "",
                  "| lift | module mass (g) | crawling (cm/s) | gait | inching (cm/s) | gait | inching/crawling "
                  "| robot's ranking | mid-body lift (cm) | runs lost |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for r in b["mass"]:
            lines.append(f"| {'yes' if r['lift'] else 'no'} | {r['module_mass']:.3g} | {r['crawling_cm_s']:.4f} | "
                         f"{r['crawling_gait']} | {r['inching_cm_s']:.4f} | {r['inching_gait']} | {r['ratio']:.2f} | "
                         f"{'yes' if r['robot_ranking'] else 'no'} | {r['lift_cm']:.3f} | {r['lost']} |")
        lines += ["", "| layout | slope (deg) | step (cm) | speed (cm/s) | gait | whole body on the step | runs lost |",
                  "| --- | --- | --- | --- | --- | --- | --- |"]
        for r in b["terrain"]:
            on = f"{r['on_step']}/{r['seeds']}" if r["step_height"] > 0 else ""
            lines.append(f"| {r['layout']} | {r['slope']:g} | {r['step_height']:g} | {r['speed_cm_s']:.4f} | "
                         f"{r['gait']} | {on} | {r['lost']} |")
        lines.append("")
    return "\n".join(lines)


def main(out: str, quick: bool = False, seeds: int | None = None, progress: bool = True,
         workers: int | None = None) -> dict[str, Any]:
    """Run the study into `out` (figures, body.json, body.md) and return its results."""
    plan = QUICK if quick else FULL
    if seeds:
        plan = Plan(**{**asdict(plan), "seeds": seeds})
    t0 = time.perf_counter()
    rows = run(plan, workers=workers, progress=progress)
    return report(rows, plan, out, t0)


def report(rows: list[dict[str, Any]], plan: Plan, out: str | Path, t0: float | None = None) -> dict[str, Any]:
    """The study's outputs in `out` (figures, body.json, body.md) from its rows (`run`, or the rows
    of a body.json), and its results; `t0` (perf_counter) is when the runs began."""
    outdir = Path(out)
    outdir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter() if t0 is None else t0
    masses = {body: config.load(BODIES[body]["configs"]["crawling"], BODIES[body]["set"]).m for body in plan.bodies}
    res: dict[str, Any] = {"plan": asdict(plan), "rows": rows, "bodies": {}}
    for body in plan.bodies:
        table = mass_table(rows, body, masses[body])
        terrain = sorted(mean_rows(rows, "terrain", body=body),
                         key=lambda r: (r["layout"], r["step_height"], r["slope"]))
        res["bodies"][body] = {"module_m": masses[body], "mass": table, "terrain": terrain,
                               "sentence": sentence(body, table)}
    fig_mass(rows, plan, masses, outdir / "body_mass.png")
    fig_terrain(rows, plan, outdir / "body_terrain.png")
    res["wall_time_s"] = time.perf_counter() - t0
    (outdir / "body.json").write_text(json.dumps(res, indent=1))
    text = markdown(res)
    (outdir / "body.md").write_text(text)
    print(text)
    print(f"wrote {outdir}/ in {res['wall_time_s']:.1f} s")
    return res
