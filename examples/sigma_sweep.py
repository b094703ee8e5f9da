"""A live parameter sweep on one running graph: sigma (eq. 2.7) stepped every STEP
seconds on every segment, the rear-to-front phase lag printed per step.

    scripts/env.sh python examples/sigma_sweep.py [--step 60] [--sigma 0.2 0.6 1.2] [--domain ID]
"""

import argparse

import numpy as np

from caterpillar_bringup.api import Run

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--step", type=float, default=60.0, help="seconds per value (simulated time)")
ap.add_argument("--sigma", type=float, nargs="+", default=[0.2, 0.6, 1.2])
ap.add_argument("--domain", type=int)
args = ap.parse_args()

N = 12
with Run("model_ii", segments=N, duration=args.step * len(args.sigma), domain=args.domain,
         set={"sigma": args.sigma[0]}) as run:
    step, lags, changed = 0, [], -1
    for s in run.follow(every=0.1):
        if s.time >= (step + 1) * args.step or s.time >= args.step * len(args.sigma) - 1e-9:
            # the lag of this step: its last third, after the body has settled
            lag = f"{np.mean(lags[-len(lags) // 3:]):.3f} rad" if lags else "not measured (the change came too late)"
            print(f"sigma {args.sigma[step]:.3f}: rear-to-front lag {lag}", flush=True)
            step, lags = step + 1, []
            if step >= len(args.sigma):
                break
            run.set_parameters(range(N - 1), sigma=args.sigma[step])  # each segment at its next tick
            # lockstep runs ahead of what follow() has yielded: the new value holds from the
            # graph's tick as of now on (printed, so that a reader sees how late it came)
            changed = run.tick
            print(f"  sigma {args.sigma[step]:.3f} from tick {changed} (t = {changed * run.spec.control_dt:.2f} s)", flush=True)
        if s.tick > changed:
            lags.append(s.phase_lag_rad)
