"""Benchmark: the figure 9 sweep on the reference integrator vs a plain per-step loop.

The sweep is 3 models x 8 values of p x DURATION s simulated at a 1 ms physics
step (10 ms control tick), run as one batch (`reference.simulate`, the matrix
form `ChainKernel`, all runs as one set of arrays). The plain loop runs the
same model one run at a time with the literal transcription of eq. 2.1-2.5
(`plant_sim.chain.advance`) and the oscillator core: one numpy step per
physics step. Both are timed in the same process, one after the other.

By default the plain loop is timed on one run per model (p does not change the
cost of a step) and scaled to the sweep's run count; `--plain-all` times all
runs. Before timing, both paths are checked to compute the same run.

Prints a table, then one JSON object as the last line.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from caterpillar_bringup import config, reference
from plant_sim import chain
from segment_controller import oscillator as osc

MODELS = ("model_i", "model_ii", "model_iii")
P_VALUES = (10.0, 5.0, 2.0, 1.0, 0.5, 0.2, 0.1, 0.05)


def plain_run(cfg: config.ModelConfig, duration: float) -> tuple[np.ndarray, np.ndarray]:
    """One run, one numpy step at a time, literal physics."""
    p, op = cfg.chain_params(), cfg.oscillator_params()
    theta = reference.initial_phases(cfg)
    state = chain.at_rest(osc.resting_length(theta, op))
    for _ in range(round(duration / cfg.control_dt)):
        L = osc.resting_length(theta, op)
        s = chain.segment_shear(chain.shear(state.x, state.v, p.alpha), cfg.shear_source)
        theta_next = osc.step_chain(theta, s, cfg.control_dt, op)
        state = chain.advance(state, L, p, cfg.substeps)
        theta = theta_next
    return state.x, theta


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=100.0, help="simulated seconds per run (default 100)")
    ap.add_argument("--plain-all", action="store_true", help="time the plain loop on every run of the sweep")
    args = ap.parse_args()

    cfgs = [config.load(m, {"p": p, "duration": args.duration}) for m in MODELS for p in P_VALUES]

    # Same model: both paths agree on a short run.
    check = cfgs[1].replace(duration=2.0)
    x_plain, th_plain = plain_run(check, 2.0)
    fast = reference.simulate(check)
    agree = float(max(np.max(np.abs(x_plain - fast.final_x[0])), np.max(np.abs(th_plain - fast.final_theta[0]))))
    assert agree < 1e-9, f"the plain loop and the sweep disagree by {agree}"

    t0 = time.perf_counter()
    reference.simulate(cfgs, record_dt=1.0)
    t_sweep = time.perf_counter() - t0

    timed = cfgs if args.plain_all else [cfgs[i * len(P_VALUES)] for i in range(len(MODELS))]
    t0 = time.perf_counter()
    for cfg in timed:
        plain_run(cfg, args.duration)
    t_plain_timed = time.perf_counter() - t0
    t_plain = t_plain_timed * len(cfgs) / len(timed)

    ratio = t_plain / t_sweep
    print(f"sweep: {len(cfgs)} runs x {args.duration:g} s at dt = 1 ms, control 10 ms")
    print(f"  batched reference integrator  {t_sweep:8.2f} s")
    print(f"  plain per-step numpy loop     {t_plain:8.2f} s  ({len(timed)} of {len(cfgs)} runs timed"
          f"{'' if args.plain_all else ', scaled'})")
    print(f"  ratio                         {ratio:8.1f} x   (goal >= 20 x)")
    print(json.dumps({"benchmark": "fig9_sweep", "runs": len(cfgs), "duration_s": args.duration,
                      "sweep_s": round(t_sweep, 3), "plain_loop_s": round(t_plain, 3),
                      "plain_runs_timed": len(timed), "ratio": round(ratio, 2),
                      "max_disagreement": agree}))


if __name__ == "__main__":
    main()
