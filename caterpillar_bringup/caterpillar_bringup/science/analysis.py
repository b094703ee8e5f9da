"""Summaries of a run, from sampled positions and phases alone.

Pure numpy: the same functions summarise a reference-integrator trajectory
and (later) a recording, so `simulate`, `launch` and `analyze` print the
same keys.

Definitions
-----------
distance_cm    centre of mass at the end minus at the start.
speed_cm_s     centre-of-mass displacement over the second half / its duration.
pair_lags_rad  per neighbouring pair (k, k+1), wrap(theta_k - theta_{k+1}) to
               (-pi, pi], averaged over the last quarter; positive when the
               rear oscillator leads (an anterograde wave; mass N-1 is the head).
phase_lag_rad  the sum of pair_lags_rad: the accumulated rear-to-front lag.
gait           "stalled"    if |speed| < STALL_SPEED;
               "retrograde" if the accumulated lag is negative (front leads);
               "crawling"   if the lag is spread along the body: a mean lag per
                            neighbouring pair of at least CRAWL_LAG_PER_PAIR
                            (0.15 pi, i.e. 1.5 pi over the 10 pairs of the
                            12-mass model, half-way between the paper's
                            "approx. 2 pi" for crawling and "approx. pi" for
                            inching, section 2.5);
               "inching"    otherwise (a shorter, steeper wave).
               The paper's other mark of inching, legless middle segments
               nearly in phase, is reported separately (`reproduce`): in this
               model those segments keep a lag gradient, so it cannot tell
               the gaits apart.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

STALL_SPEED = 1e-3  # cm/s
CRAWL_LAG_PER_PAIR = 0.15 * math.pi  # rad
IN_PHASE = 0.35  # rad: a pair this close counts as "nearly in phase"


def wrap(angle: np.ndarray) -> np.ndarray:
    """Angles wrapped to (-pi, pi]."""
    return math.pi - np.mod(math.pi - np.asarray(angle, dtype=float), 2.0 * math.pi)


def pair_lags(theta: np.ndarray) -> np.ndarray:
    """wrap(theta_k - theta_{k+1}) over the last axis: shape (..., K-1)."""
    return wrap(theta[..., :-1] - theta[..., 1:])


def phase_lag_series(theta: np.ndarray) -> np.ndarray:
    """The accumulated rear-to-front lag at every sample: shape (...,)."""
    return pair_lags(theta).sum(axis=-1)


def last_quarter(t: np.ndarray) -> np.ndarray:
    """A mask of the samples of `t` in the last quarter of its span."""
    return t >= t[0] + 0.75 * (t[-1] - t[0])


def classify(speed: float, lags: np.ndarray) -> str:
    """Gait class from the speed and the per-pair lags (see the module docstring)."""
    if abs(speed) < STALL_SPEED:
        return "stalled"
    total = float(np.sum(lags))
    if total < 0:
        return "retrograde"
    return "crawling" if total >= CRAWL_LAG_PER_PAIR * len(lags) else "inching"


def summarize(t: np.ndarray, x: np.ndarray, theta: np.ndarray,
              final_x: np.ndarray | None = None, final_theta: np.ndarray | None = None) -> dict[str, Any]:
    """Summary of one run: t (T,), x (T, N), theta (T, K)."""
    t = np.asarray(t, dtype=float)
    com = x.mean(axis=-1)
    half = t >= t[0] + 0.5 * (t[-1] - t[0])
    t_half = t[half]
    span = t_half[-1] - t_half[0]
    speed = float((com[half][-1] - com[half][0]) / span) if span > 0 else 0.0
    lags = pair_lags(theta[last_quarter(t)]).mean(axis=0)
    fx = x[-1] if final_x is None else final_x
    fth = theta[-1] if final_theta is None else final_theta
    return {
        "distance_cm": float(com[-1] - com[0]),
        "speed_cm_s": speed,
        "phase_lag_rad": float(lags.sum()),
        "gait": classify(speed, lags),
        "pair_lags_rad": [float(v) for v in lags],
        "duration_s": float(t[-1] - t[0]),
        "final_positions": [float(v) for v in fx],
        "final_phases": [float(v) for v in fth],
    }


def summarize_trajectory(traj, r: int = 0) -> dict[str, Any]:
    """The summary (summarize) of run `r` of a reference-integrator trajectory."""
    return summarize(traj.t, traj.x[r], traj.theta[r], traj.final_x[r], traj.final_theta[r])


def order_percentile(values, q: float) -> float:
    """The q-th percentile (numpy's default, linear between the two nearest ranks) of `values`, in
    which inf stands for an event that never ended (a body that never re-entrained): such values
    sort last, and a percentile is inf only when its rank reaches them. A median of eight recovery
    times of which one is inf is finite; their 95th percentile is not. NaN for no values."""
    s = np.sort(np.asarray(values, dtype=float))
    if s.size == 0:
        return math.nan
    if np.isnan(s).any():
        raise ValueError("order_percentile: a value is NaN (use inf for an event that never ended)")
    pos = q / 100.0 * (s.size - 1)
    lo, hi = math.floor(pos), math.ceil(pos)
    frac = pos - lo
    if frac == 0.0 or s[hi] == s[lo]:
        return float(s[lo])
    if math.isinf(s[hi]):
        return math.inf
    return float(s[lo] + frac * (s[hi] - s[lo]))


def recovery_stats(times) -> dict[str, float]:
    """Recovery times (s; inf: never recovered) as `n`, `never` (how many never recovered), `p50_s`,
    `p95_s` and `max_s` (inf as soon as one never recovered), by `order_percentile`."""
    t = [float(v) for v in times]
    return {"n": len(t), "never": sum(1 for v in t if math.isinf(v)),
            "p50_s": order_percentile(t, 50), "p95_s": order_percentile(t, 95),
            "max_s": max(t) if t else math.nan}
