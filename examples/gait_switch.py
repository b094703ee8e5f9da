"""The mid-run gait switch: Model (ii) crawls; its mid-body prolegs off (Model iii's
layout) it inches; back on, it crawls again (rescaled feedback reading).

    scripts/env.sh python examples/gait_switch.py [--phase 40] [--domain ID]
"""

import argparse

import numpy as np

from caterpillar_bringup import analysis
from caterpillar_bringup.api import Run

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--phase", type=float, default=40.0, help="seconds (simulated) per phase: on, off, on")
ap.add_argument("--domain", type=int)
args = ap.parse_args()

MID_PROLEGS = (4, 5, 6)  # Model (ii) without these is Model (iii)
with Run("model_ii", segments=12, duration=3 * args.phase, domain=args.domain, set={"feedback": "rescaled"}) as run:
    phases, plan = [], [(args.phase, 0.0, "off"), (2 * args.phase, 10.0, "on"), (None, None, None)]
    for s in run.follow(every=0.1):
        phases.append(s.phases)
        at, alpha, word = plan[0]
        if at is not None and s.time >= at:
            lags = analysis.pair_lags(np.array(phases[-len(phases) // 2:])).mean(axis=0)
            print(f"t = {s.time:5.1f} s: {analysis.classify(1.0, lags)} (lag {lags.sum():.2f} rad); "
                  f"mid-body prolegs {word}", flush=True)
            for mass in MID_PROLEGS:
                run.set_grip(mass, alpha)
            phases, plan = [], plan[1:]
summary = run.summary()
print(f"t = {3 * args.phase:5.1f} s: {summary['gait']} (lag {summary['phase_lag_rad']:.2f} rad); end")
