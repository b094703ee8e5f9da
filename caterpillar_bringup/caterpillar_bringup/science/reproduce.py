"""`caterpillar reproduce`: the paper's numerical experiments on the reference integrator.

Writes to OUT: fig4.png, fig5_<reading>.png, fig7.png, fig9.png, scale_scan.png,
results.json and results.md (each claim of the paper beside the measured
number, for both readings of the feedback scale), and a map the paper never drew
(map_sigma_epsilon.png, its table in map/: the gait over feedback and coupling,
run by explore.py on an embedded Dask cluster).

Nothing here tunes the model: the "printed" reading uses table 1 as printed;
the "rescaled" reading multiplies sigma by config.RESCALED_FEEDBACK_SCALE, and
the scale scan shows where that number comes from.
"""

from __future__ import annotations

import contextlib
import functools
import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from plant_sim.chain import friction_coefficient
from segment_controller.errors import ParameterError

from . import analysis, config, explore, figures, maps, reference

MODELS = ("model_i", "model_ii", "model_iii")
LABEL = {"model_i": "Model (i)", "model_ii": "Model (ii)", "model_iii": "Model (iii)",
         "robot_crawling": "robot, crawling", "robot_inching": "robot, inching"}
COLOR = {"model_i": "tab:blue", "model_ii": "tab:orange", "model_iii": "tab:green",
         "robot_crawling": "tab:red", "robot_inching": "tab:purple"}
TOLERANCE = 0.2  # "about X" holds when the measured value is within 20 % of X
IN_PHASE = analysis.IN_PHASE


@dataclass(frozen=True)
class Plan:
    """How long and how often `reproduce` runs: durations (s), seeds per config, the p values of
    the sweep and the feedback scales of the scan."""
    duration: float  # s, main runs of the three models
    sweep_duration: float  # s, each run of the p sweep and the scale scan
    robot_duration: float
    seeds: int
    p_values: tuple[float, ...]
    scales: tuple[float, ...]
    record_dt: float = 0.05
    # the map the paper never drew (`run_map`): gait and speed over sigma x epsilon for each model, at p = 10
    map_duration: float = 200.0
    map_sigma: tuple[float, ...] = (0.0, 0.05, 0.1, 0.2, 0.4, 0.8, 1.6)
    map_epsilon: tuple[float, ...] = (0.0, 0.05, 0.1, 0.2, 0.4, 0.8)
    # the readings of the feedback term that run (keys of `readings`)
    readings: tuple[str, ...] = ("printed", "rescaled")
    # the body every run is on: the chain of eq. 2.1-2.5, or the body with weight in MuJoCo (ROBOTS: its
    # robot is the robot's own body)
    plant: str = "chain"


FULL = Plan(duration=600.0, sweep_duration=400.0, robot_duration=300.0, seeds=3,
            p_values=(10.0, 5.0, 2.0, 1.0, 0.5, 0.2, 0.1, 0.05), scales=(1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 10.0))
QUICK = Plan(duration=60.0, sweep_duration=40.0, robot_duration=40.0, seeds=1,
             p_values=(10.0, 1.0, 0.1), scales=(1.0, 5.0, 10.0), record_dt=0.1,
             map_duration=40.0, map_sigma=(0.0, 0.1, 0.4, 1.6), map_epsilon=(0.0, 0.1, 0.4))
# On MuJoCo a run costs about 20x the chain's (bench/body.py): the runs keep the chain's lengths (the
# lags need them to converge) with two seeds, the default reading only, a coarser scale scan and map.
MUJOCO = Plan(duration=600.0, sweep_duration=400.0, robot_duration=300.0, seeds=2,
              p_values=FULL.p_values, scales=(1.0, 3.0, 5.0, 6.0, 7.0, 10.0), readings=("rescaled",),
              map_duration=200.0, map_sigma=(0.0, 0.1, 0.4, 1.6), map_epsilon=(0.0, 0.1, 0.4), plant="mujoco")
MUJOCO_QUICK = Plan(**{**asdict(QUICK), "readings": ("rescaled",), "map_sigma": (0.0, 0.4), "map_epsilon": (0.0, 0.4),
                       "plant": "mujoco"})
PLANS = {("chain", False): FULL, ("chain", True): QUICK, ("mujoco", False): MUJOCO, ("mujoco", True): MUJOCO_QUICK}
# the robot of fig. 7 on each plant, by its role in the results: on MuJoCo the robot's own body
ROBOTS = {"chain": {"robot_crawling": "robot_crawling", "robot_inching": "robot_inching"},
          "mujoco": {"robot_crawling": "robot_body_crawling", "robot_inching": "robot_body_inching"}}
ROBOT_TITLE = {"chain": "the 4-segment robot model (eq. 3.1)", "mujoco": "the robot's body in MuJoCo"}  # fig. 7's


@functools.cache
def _base(name: str) -> config.ModelConfig:
    return config.load(name)


def _load(name: str, overrides: dict[str, Any]) -> config.ModelConfig:
    """config.load(name, overrides), reading each config file once (a run needs about 200 configs)."""
    return config.from_mapping(overrides, base=_base(name))


def readings() -> dict[str, dict[str, Any]]:
    """The two readings of the feedback term as config overrides: printed and rescaled."""
    return {"printed": {"feedback": "printed"},
            "rescaled": {"feedback": "rescaled", "feedback_scale": config.RESCALED_FEEDBACK_SCALE}}


# --------------------------------------------------------------------------- runs

def _summaries(traj) -> list[dict[str, Any]]:
    out = []
    for r in range(len(traj.configs)):
        s = analysis.summarize_trajectory(traj, r)
        # convergence: the lag averaged over the third quarter vs over the last quarter
        t = traj.t
        q3 = (t >= 0.5 * t[-1]) & (t < 0.75 * t[-1])
        lag_q3 = float(analysis.phase_lag_series(traj.theta[r][q3]).mean())
        s["phase_lag_q3_rad"] = lag_q3
        s["drift_rad"] = abs(s["phase_lag_rad"] - lag_q3)
        out.append(s)
    return out


def _aggregate(runs: list[dict[str, Any]]) -> dict[str, Any]:
    lags = np.array([r["phase_lag_rad"] for r in runs])
    speeds = np.array([r["speed_cm_s"] for r in runs])
    pairs = np.array([r["pair_lags_rad"] for r in runs])
    return {
        "phase_lag_rad": float(lags.mean()), "phase_lag_spread_rad": float(np.ptp(lags)),
        "speed_cm_s": float(speeds.mean()), "speed_spread_cm_s": float(np.ptp(speeds)),
        "drift_rad": float(max(r["drift_rad"] for r in runs)),
        "pair_lags_rad": [float(v) for v in pairs.mean(axis=0)],
        "gaits": sorted({r["gait"] for r in runs}),
        "distance_cm": float(np.mean([r["distance_cm"] for r in runs])),
        "seeds": len(runs),
    }


def simulate_runs(cfgs: list[config.ModelConfig], record_dt: float, progress: bool,
                  client: Any = None) -> reference.Trajectory:
    """Run configs of the same N and duration: on the chain as one batch of the reference
    integrator; on MuJoCo one run per Dask task (reference.simulate_body, the graph's schedule), on
    `client` or else an embedded LocalCluster of this machine's cores."""
    if cfgs[0].plant != "mujoco":
        return reference.simulate(cfgs, record_dt=record_dt, progress=progress)
    return reference.concat(explore.map_tasks(reference.simulate_body, cfgs, desc="MuJoCo runs", progress=progress,
                                              client=client, record_dt=record_dt))


def simulate_groups(groups: dict[str, list[config.ModelConfig]], record_dt: float,
                    progress: bool, client: Any = None) -> dict[str, reference.Trajectory]:
    """Run groups of configs (same N and duration) as one batch and hand each group its runs.

    A run's numbers do not depend on the batch it is in (the tests check this), so one
    large batch only saves time: fewer, longer loops over runs.
    """
    traj = simulate_runs([c for group in groups.values() for c in group], record_dt, progress, client)
    out, r0 = {}, 0
    for key, group in groups.items():
        out[key] = traj.runs(r0, r0 + len(group))
        r0 += len(group)
    return out


def _run_configs(plan: Plan, rds: dict[str, dict[str, Any]], names: dict[str, str], duration: float, progress: bool,
                 client: Any = None):
    """Configs `names` ({key in the results: config}) on the plan's plant, every seed, every reading in
    one batch: {reading: (trajectory, per key)}."""
    groups = {rd: [_load(n, {**reading, "plant": plan.plant, "seed": s, "duration": duration})
                   for n in names.values() for s in range(plan.seeds)] for rd, reading in rds.items()}
    out = {}
    for rd, traj in simulate_groups(groups, plan.record_dt, progress, client).items():
        runs = _summaries(traj)
        out[rd] = traj, {n: _aggregate(runs[i * plan.seeds:(i + 1) * plan.seeds]) for i, n in enumerate(names)}
    return out


def run_models(plan: Plan, rds: dict[str, dict[str, Any]], progress: bool, client: Any = None):
    """Models (i)-(iii), every seed, every reading in one batch: {reading: (trajectory, per model)}."""
    return _run_configs(plan, rds, {m: m for m in MODELS}, plan.duration, progress, client)


def run_sweeps_and_scan(plan: Plan, rds: dict[str, dict[str, Any]], progress: bool, client: Any = None):
    """The p sweep of every reading and the feedback scale scan, in one batch: ({reading: sweep}, scan)."""
    on = {"plant": plan.plant, "duration": plan.sweep_duration}
    groups = {rd: [_load(m, {**reading, **on, "p": p, "seed": s})
                   for m in MODELS for p in plan.p_values for s in range(plan.seeds)] for rd, reading in rds.items()}
    groups["scale_scan"] = [_load(m, {**on, "feedback": "rescaled", "feedback_scale": sc})
                            for m in MODELS for sc in plan.scales]
    trajs = simulate_groups(groups, 1.0, progress, client)
    sweeps: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for rd in rds:
        runs = _summaries(trajs[rd])
        sweeps[rd], i = {}, 0
        for m in MODELS:
            sweeps[rd][m] = []
            for p in plan.p_values:
                agg = _aggregate(runs[i:i + plan.seeds])
                agg["p"] = p
                sweeps[rd][m].append(agg)
                i += plan.seeds
    runs = _summaries(trajs["scale_scan"])
    scan = {m: [{"scale": sc, **_aggregate([runs[i * len(plan.scales) + j]])} for j, sc in enumerate(plan.scales)]
            for i, m in enumerate(MODELS)}
    return sweeps, scan


def run_robot(plan: Plan, rds: dict[str, dict[str, Any]], progress: bool, client: Any = None):
    """The robot, crawling and inching (ROBOTS: on MuJoCo the robot's own body), every seed, every reading
    in one batch: {reading: (trajectory, per config)}."""
    return _run_configs(plan, rds, ROBOTS[plan.plant], plan.robot_duration, progress, client)


def run_map(plan: Plan, outdir: Path, progress: bool, client: Any = None) -> dict[str, Any]:
    """The map the paper never drew: gait and speed over sigma x epsilon for Models (i)-(iii) at
    p = 10 (every seed), run by `explore` on an embedded Dask cluster into OUT/map/, drawn to
    OUT/map_sigma_epsilon.png; returns its sentence (`map_sentence`) and its cells."""
    spec = explore.Spec(config="model_ii", duration=plan.map_duration, seeds=tuple(range(plan.seeds)),
                        fixed={"plant": plan.plant},
                        grid={"layout": list(MODELS), "epsilon": list(plan.map_epsilon), "sigma": list(plan.map_sigma)},
                        record_dt=plan.record_dt, source="reproduce")
    res = explore.explore(spec, outdir / "map", progress=progress, client=client)
    rows = res.table.to_pylist()
    maps.draw(rows, "sigma", "epsilon", outdir / "map_sigma_epsilon.png", facet="layout",
              title=f"gait over feedback (sigma) and coupling (epsilon), p = 10, {plan.map_duration:g} s, "
                    f"{plan.seeds} seed(s){on_plant(plan)}")
    per_model = {m: maps.cells([r for r in rows if r["layout"] == m], "sigma", "epsilon") for m in MODELS}
    return {"sentence": map_sentence(per_model), "points": res.points,
            "cells": {m: [{"sigma": k[0], "epsilon": k[1], **v} for k, v in sorted(c.items())]
                      for m, c in per_model.items()}}


def crawl_boundary(cells: dict[tuple, dict[str, Any]]) -> dict[float, float | None]:
    """Per epsilon > 0: the smallest sigma from which on every cell crawls (None: never)."""
    out = {}
    for eps in sorted({e for _, e in cells if e > 0}):
        row = sorted((s, v["gait"]) for (s, e), v in cells.items() if e == eps)
        out[eps] = next((s for i, (s, _) in enumerate(row) if all(g == "crawling" for _, g in row[i:])), None)
    return out


_VERB = {"crawling": "crawls", "inching": "inches", "retrograde": "goes retrograde", "stalled": "stalls",
         "no wave": "forms no wave"}


def map_sentence(per_model: dict[str, dict[tuple, dict[str, Any]]]) -> str:
    """What the sigma x epsilon map shows, in numbers read from its cells."""
    unfed = [v for c in per_model.values() for (s, e), v in c.items() if s == 0 and e > 0]
    no_wave = sum(v["gait"] == "no wave" for v in unfed)
    fed = {m: [v["gait"] for (s, _), v in c.items() if s > 0] for m, c in per_model.items()}
    share = {m: {g: sum(x == g for x in gs) for g in set(gs)} for m, gs in fed.items()}
    boundary = crawl_boundary(per_model["model_ii"])
    known = [(e, s) for e, s in boundary.items() if s is not None]
    rises = len(known) >= 2 and all(b[1] >= a[1] for a, b in zip(known, known[1:])) and known[-1][1] > known[0][1]
    parts = [f"Without feedback (sigma = 0) but with coupling (epsilon > 0), {no_wave} of {len(unfed)} cells end "
             "with no wave (the segments in step, the body going nowhere)."]
    for m in MODELS:
        n = len(fed[m])
        top = sorted(share[m].items(), key=lambda kv: -kv[1])
        parts.append(f"With feedback, {LABEL[m]} " + ", ".join(f"{_VERB[g]} in {k}" for g, k in top) + f" of {n} cells.")
    if known:
        parts.append("Model (ii) crawls from " + "; ".join(f"sigma = {s:g} at epsilon = {e:g}" for e, s in known)
                     + (" on: the feedback has to outweigh a stronger coupling, so where crawling and inching separate "
                        "moves to larger sigma as epsilon grows." if rises else " on."))
    return " ".join(parts)


# --------------------------------------------------------------------------- claims

def _about(value: float, target: float) -> bool:
    return abs(value - target) <= TOLERANCE * abs(target)


def _legless_pairs(name: str) -> list[int]:
    alpha = config.load(name).alphas()
    return [k for k in range(len(alpha) - 2) if alpha[k] == 0 and alpha[k + 1] == 0]


def claims(res: dict[str, Any]) -> list[dict[str, Any]]:
    """Each claim of the paper beside the measured value, per reading, and whether it holds."""
    rows = []
    for rd, r in res["readings"].items():
        m = r["models"]
        v = {k: m[k]["speed_cm_s"] for k in MODELS}
        rows.append({
            "reading": rd, "claim": "Model (iii) fastest, Model (i) slowest (fig. 4a)",
            "paper": "v(iii) > v(ii) > v(i)",
            "measured": "v = " + ", ".join(f"{v[k]:.3f}" for k in MODELS) + " cm/s (i, ii, iii)",
            "holds": v["model_iii"] > v["model_ii"] > v["model_i"]})
        for k, target, txt in (("model_i", 2 * math.pi, "about 2 pi"), ("model_ii", 2 * math.pi, "about 2 pi"),
                               ("model_iii", math.pi, "about pi")):
            lag = m[k]["phase_lag_rad"]
            rows.append({
                "reading": rd, "claim": f"{LABEL[k]}: rear-to-front phase shift {txt} (sec. 2.5)",
                "paper": f"{target:.2f} rad", "measured": f"{lag:.2f} rad ({lag / math.pi:.2f} pi)",
                "holds": _about(lag, target)})
        for k in ("model_ii", "model_iii"):
            pairs = _legless_pairs(k)
            worst = max(abs(m[k]["pair_lags_rad"][j]) for j in pairs)
            legged = [j for j in range(len(m[k]["pair_lags_rad"])) if j not in pairs]
            mean_legged = float(np.mean([abs(m[k]["pair_lags_rad"][j]) for j in legged]))
            rows.append({
                "reading": rd, "claim": f"{LABEL[k]}: neighbours without legs nearly in phase (fig. 5)",
                "paper": f"abs. lag small (< {IN_PHASE} rad)",
                "measured": f"max abs. lag {worst:.2f} rad over pairs {pairs}; mean abs. lag elsewhere {mean_legged:.2f}",
                "holds": worst < IN_PHASE})
        g = {k: "/".join(m[k]["gaits"]) for k in MODELS}
        rows.append({
            "reading": rd, "claim": "the leg layout switches the gait: (ii) crawls, (iii) inches (sec. 2.5)",
            "paper": "(ii) crawling, (iii) inching",
            "measured": f"(i) {g['model_i']}, (ii) {g['model_ii']}, (iii) {g['model_iii']}",
            "holds": g["model_ii"] == "crawling" and g["model_iii"] == "inching"})
        sw = r["sweep"]
        gaps = [sw["model_ii"][i]["phase_lag_rad"] - sw["model_iii"][i]["phase_lag_rad"] for i in range(len(sw["model_ii"]))]
        ps = [row["p"] for row in sw["model_ii"]]
        rows.append({
            "reading": rd, "claim": "(ii)/(iii) difference disappears as p decreases (fig. 9)",
            "paper": "gap(p small) ~ 0",
            "measured": "gap " + ", ".join(f"{g:.2f}@p={p:g}" for g, p in zip(gaps, ps)) + " rad",
            "holds": abs(gaps[-1]) < 0.25 * abs(gaps[0]) and abs(gaps[0]) > 0.3})
        rob = r["robot"]
        both = all(rob[n]["speed_cm_s"] > 0 and rob[n]["phase_lag_rad"] > 0 for n in rob)
        rows.append({
            "reading": rd, "claim": "robot crawls and inches forward with an anterograde wave (fig. 7)",
            "paper": "both move forward, rear leads",
            "measured": "; ".join(f"{n.split('_')[1]} v={rob[n]['speed_cm_s']:.3f} cm/s lag={rob[n]['phase_lag_rad']:.2f} rad"
                                  for n in rob),
            "holds": both})
        rows.append({
            "reading": rd, "claim": "robot: crawling faster than inching (sec. 3.2, a hardware effect per sec. 4)",
            "paper": "v(crawl) > v(inch)",
            "measured": f"{rob['robot_crawling']['speed_cm_s']:.3f} vs {rob['robot_inching']['speed_cm_s']:.3f} cm/s",
            "holds": rob["robot_crawling"]["speed_cm_s"] > rob["robot_inching"]["speed_cm_s"]})
    return rows


def smallest_passing_scale(scan: dict[str, list[dict[str, Any]]]) -> float | None:
    """The smallest scanned feedback scale at which all three phase-shift claims hold (None if none)."""
    targets = {"model_i": 2 * math.pi, "model_ii": 2 * math.pi, "model_iii": math.pi}
    for j, row in enumerate(scan["model_i"]):
        if all(_about(scan[m][j]["phase_lag_rad"], targets[m]) for m in MODELS):
            return row["scale"]
    return None


# --------------------------------------------------------------------------- figures


def fig4(trajs: dict[str, Any], seeds: int, path: Path, suffix: str = "") -> None:
    """Figure 4 to `path`: distance travelled and rear-to-front phase difference of Models (i)-(iii),
    per reading (seed 0)."""
    plt = figures.pyplot()
    fig, ax = plt.subplots(2, len(trajs), figsize=(5.5 * len(trajs), 7), squeeze=False, sharex=True)
    for col, (rd, traj) in enumerate(trajs.items()):
        for i, m in enumerate(MODELS):
            r = i * seeds
            com = traj.x[r].mean(axis=-1)
            ax[0, col].plot(traj.t, com - com[0], color=COLOR[m], label=LABEL[m])
            ax[1, col].plot(traj.t, analysis.phase_lag_series(traj.theta[r]), color=COLOR[m], lw=0.8, label=LABEL[m])
        ax[0, col].set_title(f"({'ab'[col]}) {rd} reading: cumulative distance")
        ax[0, col].set_ylabel("distance travelled (cm)")
        ax[1, col].set_ylabel("rear-to-front phase difference (rad)")
        ax[1, col].set_xlabel("time (s)")
        for target, txt in ((2 * math.pi, "2π"), (math.pi, "π")):
            ax[1, col].axhline(target, color="grey", ls=":", lw=0.8)
            ax[1, col].text(traj.t[-1], target, txt, va="bottom", ha="right", color="grey")
        ax[0, col].legend(loc="upper left")
    fig.suptitle(f"Figure 4: distance travelled and front-rear phase difference (seed 0){suffix}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig5(traj, seeds: int, reading: str, path: Path, suffix: str = "") -> None:
    """Figure 5 to `path` for one reading: each model's phase raster over the last 10 s and the body
    over its last cycle."""
    plt = figures.pyplot()
    fig, ax = plt.subplots(len(MODELS), 2, figsize=(12, 3.4 * len(MODELS)), squeeze=False,
                           gridspec_kw={"width_ratios": [1.2, 1]})
    t = traj.t
    window = t >= t[-1] - 10.0
    for i, m in enumerate(MODELS):
        r = i * seeds
        figures.phase_raster(fig, ax[i, 0], t[window], traj.theta[r][window])
        ax[i, 0].set_title(f"{LABEL[m]}: phase of every oscillator, last 10 s")
        if i == len(MODELS) - 1:
            ax[i, 0].set_xlabel("time (s)")
        cfg, x = traj.configs[r], traj.x[r]
        mu = friction_coefficient(x, traj.alpha[r])  # eq. 2.5
        grip = figures.gripping(traj.alpha[r], mu, cfg.L_bar * (1 - cfg.A))
        figures.cycle_snapshots(ax[i, 1], t, x, grip, figures.last_cycle(t, traj.theta[r][:, 0]))
        ax[i, 1].set_title(f"{LABEL[m]}: one cycle (red: gripping legs, > head)")
    fig.suptitle(f"Figure 5 ({reading} reading, seed 0){suffix}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def crawl_vs_inch(path: Path, quick: bool = False, progress: bool = False, duration: float = 40.0,
                  plant: str = "chain", client: Any = None) -> Path:
    """Models (ii) and (iii) side by side (rescaled reading, seed 0) on `plant`: crawling against
    inching. Its own short runs, sampled every 50 ms (the main runs are sampled too coarsely to animate)."""
    from . import animate

    reading = readings()["rescaled"]
    cfgs = [config.load(m, {**reading, "plant": plant, "seed": 0, "duration": duration})
            for m in ("model_ii", "model_iii")]
    traj = simulate_runs(cfgs, 0.05, False, client)
    panels = [animate.from_trajectory(traj, i, f"{LABEL[m]}: {g} (rescaled feedback)")
              for i, (m, g) in enumerate((("model_ii", "crawling"), ("model_iii", "inching")))]
    shown = 4.0 if quick else 8.0
    animate.animate(panels, path, fps=8.0, speed=2.0, start=duration - shown, dpi=64, progress=progress,
                    width=5.0)
    return path


def fig7(trajs: dict[str, Any], seeds: int, path: Path, title: str = ROBOT_TITLE["chain"]) -> None:
    """Figure 7 to `path`: the robot model crawling and inching, distance and phase differences, per reading."""
    plt = figures.pyplot()
    fig, ax = plt.subplots(3, len(trajs), figsize=(5.5 * len(trajs), 9), squeeze=False, sharex=True)
    names = ("robot_crawling", "robot_inching")
    for col, (rd, traj) in enumerate(trajs.items()):
        for i, n in enumerate(names):
            r = i * seeds
            com = traj.x[r].mean(axis=-1)
            ax[0, col].plot(traj.t, com - com[0], color=COLOR[n], label=LABEL[n])
            th = traj.theta[r]
            for k in range(1, th.shape[1]):
                ax[1 + i, col].plot(traj.t, analysis.wrap(th[:, k] - th[:, 0]), lw=0.8, label=f"θ{k} − θ0")
            ax[1 + i, col].set_ylabel(f"{n.split('_')[1]}: phase difference (rad)")
            ax[1 + i, col].set_ylim(-math.pi, math.pi)
            ax[1 + i, col].legend(loc="lower left", fontsize=8)
        ax[0, col].set_title(f"{rd} reading")
        ax[0, col].set_ylabel("distance travelled (cm)")
        ax[0, col].legend(loc="upper left")
        ax[2, col].set_xlabel("time (s)")
    fig.suptitle(f"Figure 7: {title}, crawling vs inching (seed 0)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig9(sweeps: dict[str, Any], path: Path, suffix: str = "") -> None:
    """Figure 9 to `path`: each model's rear-to-front phase difference against p, per reading."""
    plt = figures.pyplot()
    fig, ax = plt.subplots(1, len(sweeps), figsize=(5.5 * len(sweeps), 4), squeeze=False, sharey=True)
    for col, (rd, sw) in enumerate(sweeps.items()):
        a = ax[0, col]
        for m in MODELS:
            p = [row["p"] for row in sw[m]]
            lag = np.array([row["phase_lag_rad"] for row in sw[m]])
            spread = np.array([row["phase_lag_spread_rad"] for row in sw[m]])
            a.errorbar(p, lag, yerr=spread / 2, marker="o", color=COLOR[m], label=LABEL[m], capsize=3)
        a.set_xscale("log")
        a.invert_xaxis()
        a.set_xlabel("p (grip coefficient of legged masses)")
        a.set_title(f"{rd} reading")
        a.axhline(2 * math.pi, color="grey", ls=":", lw=0.8)
        a.axhline(math.pi, color="grey", ls=":", lw=0.8)
    ax[0, 0].set_ylabel("rear-to-front phase difference (rad)")
    ax[0, 0].legend()
    fig.suptitle(f"Figure 9: phase difference against p{suffix}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_scale(scan: dict[str, Any], chosen: float, path: Path) -> None:
    """The scale scan to `path`: each model's phase difference against the feedback scale, with
    the claims' tolerance bands and the chosen scale."""
    plt = figures.pyplot()
    fig, a = plt.subplots(figsize=(6, 4))
    for m in MODELS:
        sc = [row["scale"] for row in scan[m]]
        a.plot(sc, [row["phase_lag_rad"] for row in scan[m]], "o-", color=COLOR[m], label=LABEL[m])
    for target in (2 * math.pi, math.pi):
        a.axhspan(target * (1 - TOLERANCE), target * (1 + TOLERANCE), color="grey", alpha=0.15)
    a.axvline(chosen, color="k", ls="--", lw=0.8, label=f"rescaled reading (x{chosen:g})")
    a.set_xlabel("feedback scale (sigma multiplied by)")
    a.set_ylabel("rear-to-front phase difference (rad)")
    a.set_title("Which feedback scale reproduces the reported phase shifts")
    a.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --------------------------------------------------------------------------- report

def on_plant(plan: Plan) -> str:
    """What a figure's title adds for the plan's plant: nothing on the chain."""
    return "" if plan.plant == "chain" else ", on the body with weight (MuJoCo)"


def _runs_on(plant: str) -> str:
    if plant == "chain":
        return "Every run is on the chain of masses of eq. 2.1-2.5 (the reference integrator)."
    robots = ROBOTS[plant]
    return ("Every run is on the body with weight in MuJoCo (`--plant mujoco`, docs/guides/mujoco.md): the paper's "
            "models with their table-1 masses in the sagittal plane on flat ground, on the graph's schedule; the robot "
            f"is the robot's own body ({robots['robot_crawling']}, {robots['robot_inching']}: motor modules of 1 g "
            "that the body cannot lift).")


def markdown(res: dict[str, Any]) -> str:
    """results.md: the claims beside the measurements, convergence per run and the scale scan."""
    plan = res["plan"]
    lines = [
        "# Reproduction of Umedachi et al. (2016): claims beside measurements",
        "",
        f"Runs: {plan['duration']:g} s for the models, {plan['sweep_duration']:g} s per sweep point, "
        f"{plan['robot_duration']:g} s for the robot; {plan['seeds']} seed(s) each; figures are from seed 0. "
        f"Phase lags are averaged over the last quarter of a run. \"About X\" holds within {TOLERANCE:.0%} of X.",
        "",
        _runs_on(plan["plant"]),
        "",
        "Readings: **printed** = table 1 as printed (sigma = 0.2, `--set feedback=printed`); "
        f"**rescaled** = sigma x {config.RESCALED_FEEDBACK_SCALE:g} (the default), see docs/guides/design.md. "
        "Run here: " + ", ".join(plan["readings"]) + ".",
        "",
        "| reading | claim | paper | measured | reproduced |",
        "| --- | --- | --- | --- | --- |",
    ]
    for row in res["claims"]:
        lines.append(f"| {row['reading']} | {row['claim']} | {row['paper']} | {row['measured']} | "
                     f"{'yes' if row['holds'] else '**no**'} |")
    lines += ["", "## Convergence", "",
              "| reading | model | lag (rad) | spread over seeds | drift Q3->Q4 | speed (cm/s) | gaits |",
              "| --- | --- | --- | --- | --- | --- | --- |"]
    for rd, r in res["readings"].items():
        for m, a in {**r["models"], **r["robot"]}.items():
            lines.append(f"| {rd} | {m} | {a['phase_lag_rad']:.3f} | {a['phase_lag_spread_rad']:.3f} | "
                         f"{a['drift_rad']:.3f} | {a['speed_cm_s']:.4f} | {', '.join(a['gaits'])} |")
    lines += ["", f"Converged (drift < 0.05 rad and seed spread < 0.1 rad everywhere): "
              f"**{'yes' if res['converged'] else 'no'}**.", "",
              "## Feedback scale scan", "",
              "| scale | " + " | ".join(LABEL[m] for m in MODELS) + " |",
              "| --- | " + " | ".join("---" for _ in MODELS) + " |"]
    scan = res["scale_scan"]
    for j, row in enumerate(scan["model_i"]):
        lines.append(f"| {row['scale']:g} | " + " | ".join(f"{scan[m][j]['phase_lag_rad']:.2f}" for m in MODELS) + " |")
    sps = res["smallest_passing_scale"]
    lines += ["", "Smallest scanned scale at which all three phase-shift claims hold: "
              f"{'none' if sps is None else f'{sps:g}'}.", "",
              "## A map the paper never drew", "",
              f"map_sigma_epsilon.png: the gait and the speed over sigma (feedback) and epsilon (coupling) for each "
              f"model at p = 10, {plan['map_duration']:g} s per point, {res['map']['points']} points (table: map/explore.parquet). "
              + res["map"]["sentence"], "",
              "Figures: fig4.png, " + ", ".join(f"fig5_{rd}.png" for rd in plan["readings"])
              + ", fig7.png, fig9.png, scale_scan.png, map_sigma_epsilon.png.", ""]
    return "\n".join(lines)


def main(out: str, quick: bool = False, seeds: int | None = None, progress: bool = True, plant: str = "chain",
         plan: Plan | None = None) -> dict[str, Any]:
    """Run every experiment of `caterpillar reproduce` on `plant` (the chain, or the body with weight
    in MuJoCo: PLANS) and write the figures, crawl_vs_inch.gif, results.json and results.md to `out`;
    return the results. `plan` replaces the plant's own plan."""
    if plant not in ROBOTS:
        raise ParameterError("plant", plant, f"choose one of {', '.join(ROBOTS)}")
    plan = plan or PLANS[plant, quick]
    if seeds:
        plan = Plan(**{**asdict(plan), "seeds": seeds})
    outdir = Path(out)
    outdir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    res: dict[str, Any] = {"plan": asdict(plan), "readings": {},
                           "rescaled_feedback_scale": config.RESCALED_FEEDBACK_SCALE}
    rds = {rd: reading for rd, reading in readings().items() if rd in plan.readings}
    with contextlib.ExitStack() as stack:
        # on MuJoCo every run is a Dask task: one embedded cluster serves them all
        client = stack.enter_context(explore.dask_client()) if plan.plant == "mujoco" else None
        _experiments(plan, rds, outdir, res, progress, client)
        res["wall_time_s"] = time.perf_counter() - t0  # simulations, summaries and figures
        # not in wall_time_s: the animation
        crawl_vs_inch(outdir / "crawl_vs_inch.gif", quick=plan.duration < FULL.duration, progress=progress,
                      duration=min(40.0, plan.duration), plant=plan.plant, client=client)
    (outdir / "results.json").write_text(json.dumps(res, indent=1))
    text = markdown(res)
    (outdir / "results.md").write_text(text)
    print(text)
    print(f"wrote {outdir}/ in {res['wall_time_s']:.1f} s")
    return res


def _experiments(plan: Plan, rds: dict[str, dict[str, Any]], outdir: Path, res: dict[str, Any], progress: bool,
                 client: Any) -> None:
    suffix = on_plant(plan)
    models = run_models(plan, rds, progress, client)
    robot = run_robot(plan, rds, progress, client)
    sweeps, scan = run_sweeps_and_scan(plan, rds, progress, client)
    model_trajs = {rd: models[rd][0] for rd in rds}
    robot_trajs = {rd: robot[rd][0] for rd in rds}
    for rd in rds:
        res["readings"][rd] = {"models": models[rd][1], "robot": robot[rd][1], "sweep": sweeps[rd]}
        fig5(model_trajs[rd], plan.seeds, rd, outdir / f"fig5_{rd}.png", suffix)
    res["scale_scan"] = scan
    res["smallest_passing_scale"] = smallest_passing_scale(scan)
    res["claims"] = claims(res)
    res["converged"] = all(a["drift_rad"] < 0.05 and a["phase_lag_spread_rad"] < 0.1
                           for r in res["readings"].values() for a in {**r["models"], **r["robot"]}.values())
    fig4(model_trajs, plan.seeds, outdir / "fig4.png", suffix)
    fig7(robot_trajs, plan.seeds, outdir / "fig7.png", ROBOT_TITLE[plan.plant])
    fig9(sweeps, outdir / "fig9.png", suffix)
    fig_scale(scan, config.RESCALED_FEEDBACK_SCALE, outdir / "scale_scan.png")
    res["map"] = run_map(plan, outdir, progress, client)
