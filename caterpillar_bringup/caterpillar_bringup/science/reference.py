"""The centralized reference integrator: both cores in one process.

It runs the update schedule the node graph runs. At control tick n (time
t_n = n * control_dt):

1. the plant reads the shear s_i(t_n) = mu_i x'_i of every mass (eq. 2.4);
2. every oscillator k steps eq. 2.6 by explicit Euler over one tick, from its
   own phase, its neighbours' phases at tick n and the shear of mass k:
   theta_k(n+1) = theta_k(n) + control_dt * theta'_k;
3. the plant integrates eq. 2.1-2.5 over [t_n, t_{n+1}] in `substeps` physics
   steps with the resting lengths L(theta(n)) held.

Steps 2 and 3 use only tick-n inputs, so in the node graph they run in
parallel and one tick is one exchange (shears out, phases back). With
control_dt == dt the control tick is the physics step.

A batch of runs (same N and schedule, any leg layouts and parameters) steps
as one set of arrays: this is the fast path for sweeps. The ticks run in the
compiled loop of kernel.py (numba), which the tests hold to the literal cores
(plant_sim.chain.advance, segment_controller.oscillator.step_chain) to 1e-12;
the runs of a batch are shared out among threads, one block of runs each.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace
from typing import Sequence

import numpy as np

from plant_sim import chain
from segment_controller import laws, oscillator as osc
from segment_controller.laws import FeedbackLaw

from .config import ModelConfig

_SAME = ("masses", "dt", "control_dt", "integrator", "waveform", "shear_source", "plant")


@dataclass
class Trajectory:
    """Samples of one or more runs. Arrays have a leading run axis of length R."""

    configs: list[ModelConfig]
    t: np.ndarray  # (T,) sample times (s)
    x: np.ndarray  # (R, T, N) mass positions (cm)
    theta: np.ndarray  # (R, T, N-1) phases in [0, 2 pi)
    alpha: np.ndarray  # (R, N)
    final_x: np.ndarray  # (R, N) at the end of the run (not decimated)
    final_v: np.ndarray
    final_theta: np.ndarray  # (R, N-1)
    # the integral over the run of sum_k T_k^2 (T_k = k (L_k - l_k), the RTS tensions), (R,); runs with a
    # learned law (simulate_laws) only
    tension_sq: np.ndarray | None = None
    # the MuJoCo body's (simulate_body) only: every module's height above the ground (cm) and pitch (rad),
    # (R, T, N) as x
    z: np.ndarray | None = None
    pitch: np.ndarray | None = None

    def run(self, r: int) -> "Trajectory":
        """The r-th run alone (still with a run axis of length 1)."""
        return self.runs(r, r + 1)

    def runs(self, start: int, stop: int) -> "Trajectory":
        """Runs start..stop-1 alone."""
        s = slice(start, stop)
        pick = lambda a: None if a is None else a[s]  # noqa: E731
        return Trajectory(self.configs[s], self.t, self.x[s], self.theta[s], self.alpha[s],
                          self.final_x[s], self.final_v[s], self.final_theta[s], pick(self.tension_sq),
                          pick(self.z), pick(self.pitch))


def concat(trajs: Sequence[Trajectory]) -> Trajectory:
    """Trajectories of the same samples (the same t) as one, their runs one after the other."""
    if not trajs:
        raise ValueError("concat needs at least one trajectory")
    t = trajs[0].t
    if any(len(tr.t) != len(t) or not np.array_equal(tr.t, t) for tr in trajs):
        raise ValueError("concat: the trajectories are sampled at different times")

    def join(name: str) -> np.ndarray | None:
        parts = [getattr(tr, name) for tr in trajs]
        if all(p is None for p in parts):
            return None
        if any(p is None for p in parts):
            raise ValueError(f"concat: some trajectories have {name} and some do not")
        return np.concatenate(parts)

    return Trajectory([c for tr in trajs for c in tr.configs], t,
                      *(join(n) for n in ("x", "theta", "alpha", "final_x", "final_v", "final_theta", "tension_sq",
                                          "z", "pitch")))


def initial_phases(cfg: ModelConfig) -> np.ndarray:
    """Initial phases: uniform on [0, 2 pi) from the seed, or all zero."""
    if cfg.initial_phase == "zero":
        return np.zeros(cfg.n_oscillators)
    return np.random.default_rng(cfg.seed).uniform(0.0, osc.TWO_PI, size=cfg.n_oscillators)


def _stack(values: Sequence[float]) -> np.ndarray | float:
    arr = np.asarray(values, dtype=float)[:, None]
    return float(arr[0, 0]) if np.all(arr == arr[0, 0]) else arr


def simulate(configs: ModelConfig | Sequence[ModelConfig], duration: float | None = None,
             record_dt: float = 0.1, progress: bool = False, threads: int | None = None) -> Trajectory:
    """Run one config or a batch and return the sampled trajectory.

    duration defaults to each config's own (they must agree in a batch);
    samples are taken every record_dt (rounded to whole ticks) and at t = 0.
    threads: how many threads share the runs (default: CATERPILLAR_THREADS, else
    every core this process may use); a run's numbers do not depend on it.
    """
    from . import (
        kernel,  # here, not at the top: numba takes a while to import, and the launcher needs only initial_phases
    )

    cfgs, duration = _batch(configs, duration)
    if cfgs[0].plant == "mujoco":
        return simulate_body(cfgs, duration, record_dt, progress)
    if any(c.feedback_law for c in cfgs):
        if not all(c.feedback_law for c in cfgs):
            raise ValueError("a batch must share feedback_law: all runs a learned law, or none")
        return simulate_laws(cfgs, [c.law() for c in cfgs], duration, record_dt)
    c0 = cfgs[0]
    n_ticks = round(duration / c0.control_dt)
    every = max(1, round(record_dt / c0.control_dt))

    # Per-run parameters as (R, 1) columns (or scalars when all runs agree).
    op = SimpleNamespace(**{name: _stack([getattr(c.oscillator_params(), name) for c in cfgs])
                            for name in ("omega", "epsilon", "sigma", "L_bar", "A")},
                         waveform=c0.waveform)
    alpha = np.array([c.alphas() for c in cfgs])
    theta = np.array([initial_phases(c) for c in cfgs])
    state = chain.at_rest(osc.resting_length(theta, op))

    n_samples = n_ticks // every + 1
    R, N = alpha.shape
    xs = np.empty((R, n_samples, N))
    ths = np.empty((R, n_samples, N - 1))
    xs[:, 0], ths[:, 0] = state.x, theta

    # The ticks run in the compiled loop (kernel.py) on (N, R) arrays, in chunks for the progress bar.
    def column(values):
        return np.array([float(val) for val in values])

    m, k, c = (column(getattr(cf, name) for cf in cfgs) for name in ("m", "k", "c"))
    ops = [cf.oscillator_params() for cf in cfgs]
    par = [column(getattr(o, name) for o in ops) for name in ("omega", "epsilon", "sigma", "L_bar", "A")]
    x, v, th = (np.ascontiguousarray(a.T) for a in (state.x, state.v, theta))
    alpha_t = np.ascontiguousarray(alpha.T)
    args = (alpha_t, k / m, c / m, alpha_t / m, *par,
            kernel.WAVEFORM[c0.waveform], kernel.SHEAR_SOURCE[c0.shear_source], kernel.INTEGRATOR[c0.integrator],
            float(c0.dt), int(c0.substeps), float(c0.control_dt))
    threads = threads or kernel.default_threads()
    bounds = _blocks(R, threads)
    chunk = 1000 if progress else max(n_ticks, 1)
    bar = _progress(n_ticks, c0.control_dt, progress)
    for n0 in range(0, n_ticks, chunk):
        todo = min(chunk, n_ticks - n0)
        kernel.run_blocks(x, v, th, *args, todo, every, n0, xs, ths, bounds, threads)
        if bar is not None:
            bar.update(todo)
    if bar is not None:
        bar.close()
    t = np.arange(n_samples) * every * c0.control_dt
    return Trajectory(cfgs, t, xs, ths, alpha, np.ascontiguousarray(x.T), np.ascontiguousarray(v.T),
                      np.ascontiguousarray(th.T))


def simulate_body(configs: ModelConfig | Sequence[ModelConfig], duration: float | None = None,
                  record_dt: float = 0.1, progress: bool = False) -> Trajectory:
    """`simulate` on the body with weight in MuJoCo (plant_sim.mujoco_body), one run after the other.

    The schedule is the node graph's, in the graph's own arithmetic: at tick n the body is read,
    every oscillator steps as its segment node does (segment_controller.oscillator.step1, with
    the config's feedback law if it names one) from the tick-n phases and shears, and the body
    is given L(theta(n)) (oscillator.resting_length1, what a segment publishes) for one tick.
    So a lockstep graph on this body equals this to the last bit that MuJoCo repeats.
    """
    from plant_sim.mujoco_body import MujocoBody

    cfgs, duration = _batch(configs, duration)
    c0 = cfgs[0]
    n_ticks = round(duration / c0.control_dt)
    every = max(1, round(record_dt / c0.control_dt))
    n_samples = n_ticks // every + 1
    R, N, K = len(cfgs), c0.masses, c0.n_oscillators
    xs, zs, pitches = (np.empty((R, n_samples, N)) for _ in range(3))
    ths = np.empty((R, n_samples, K))
    final_x, final_v, final_theta = np.empty((R, N)), np.empty((R, N)), np.empty((R, K))
    bar = _progress(n_ticks * R, c0.control_dt, progress)
    for r, cfg in enumerate(cfgs):
        p = cfg.oscillator_params()
        law = cfg.law()
        coeffs = [None if law is None else law.segment(k) for k in range(K)]
        theta = [float(v) for v in initial_phases(cfg)]
        body = MujocoBody(cfg.body_params(), cfg.shear_source)
        body.start(np.array([osc.resting_length1(th, p) for th in theta]))

        def sample(j: int) -> None:
            # the reading's heights are the modules' lowest points: the centres are a radius up
            xs[r, j], zs[r, j], pitches[r, j], ths[r, j] = (reading.position, reading.height + cfg.module_radius,
                                                            reading.pitch, theta)

        reading = body.read()  # one reading a tick: the sample of tick n and the shears its oscillators step on
        sample(0)
        for n in range(n_ticks):
            shear = reading.segment_shear
            L = np.array([osc.resting_length1(th, p) for th in theta])
            theta = [osc.step1(theta[k], theta[k - 1] if k > 0 else None, theta[k + 1] if k < K - 1 else None,
                               float(shear[k]), cfg.control_dt, p, coeffs[k]) for k in range(K)]
            body.write(L)
            body.update(cfg.control_dt)
            reading = body.read()
            if (n + 1) % every == 0:
                sample((n + 1) // every)
            if bar is not None and (n + 1) % 100 == 0:
                bar.update(100)
        final_x[r], final_v[r], final_theta[r] = reading.position, reading.velocity, theta
    if bar is not None:
        bar.close()
    alpha = np.array([c.alphas() for c in cfgs])
    t = np.arange(n_samples) * every * c0.control_dt
    return Trajectory(cfgs, t, xs, ths, alpha, final_x, final_v, final_theta, z=zs, pitch=pitches)


def _batch(configs: ModelConfig | Sequence[ModelConfig], duration: float | None) -> tuple[list[ModelConfig], float]:
    cfgs = [configs] if isinstance(configs, ModelConfig) else list(configs)
    if not cfgs:
        raise ValueError("simulate needs at least one config")
    for key in _SAME:
        values = {getattr(c, key) for c in cfgs}
        if len(values) > 1:
            raise ValueError(f"a batch must share {key}; got {sorted(values)}")
    if duration is None:
        durations = {c.duration for c in cfgs}
        if len(durations) > 1:
            raise ValueError("a batch must share duration; pass duration=")
        duration = durations.pop()
    return cfgs, duration


def simulate_laws(configs: ModelConfig | Sequence[ModelConfig], law_per_run: Sequence[FeedbackLaw | None],
                  duration: float | None = None, record_dt: float = 0.1, engine: str = "compiled") -> Trajectory:
    """`simulate` with a feedback law per run (segment_controller.laws) in place of eq. 2.7's
    (every law None: eq. 2.7 itself, with any waveform, as `simulate` runs it).

    The same schedule as `simulate`: at tick n every oscillator steps eq. 2.6 by explicit Euler
    with the law's term computed from the tick-n shears (and, for the lab family, the tick-n
    tensions T_k = k (L_k(theta(n)) - l_k(n))), while the chain integrates eq. 2.1-2.5 with
    L(theta(n)) held; `tension_sq` integrates sum_k T_k^2 over the ticks. The laws of a batch
    share a family. A config's own `feedback_law` is ignored here.

    engine "compiled": kernel.run_laws (numba, one thread); "numpy": the same schedule written
    with the cores' numpy functions (laws.feedback, plant_sim.chain.ChainKernel), about 40 times
    slower: the tests hold the two together.
    """
    cfgs, duration = _batch(configs, duration)
    if len(law_per_run) != len(cfgs):
        raise ValueError(f"{len(cfgs)} runs but {len(law_per_run)} laws")
    K = cfgs[0].n_oscillators
    paper = all(law is None for law in law_per_run)
    for law in law_per_run:
        if not paper and (law is None or law.segments != K):
            raise ValueError(f"a batch of laws drives {K} oscillators each ({law and law.segments}): all laws or "
                             "all None")
    law = None if paper else laws.stack(list(law_per_run))
    if engine == "compiled":
        return _run_laws(cfgs, law, duration, record_dt)
    if engine != "numpy":
        raise ValueError(f"engine {engine!r}: compiled or numpy")
    st = _law_start(cfgs, duration, record_dt)
    c0, op, k, alpha, theta, state, xs, ths = st.c0, st.op, st.k, st.alpha, st.theta, st.state, st.xs, st.ths
    n_ticks, every, R = st.n_ticks, st.every, len(cfgs)
    body = chain.ChainKernel(c0.masses, st.m, k, st.c, c0.dt, c0.integrator)
    tension_sq = np.zeros(R)
    kLA = (k, op.L_bar, op.A)
    for n in range(n_ticks):
        L = osc.resting_length(theta, op)
        s = chain.shear(state.x, state.v, alpha)
        seg = chain.segment_shear(s, c0.shear_source)
        T = k * (L - chain.lengths(state.x))  # the spring's tension, positive when compressed
        tension_sq += c0.control_dt * np.sum(T * T, axis=-1)
        zero = np.zeros((R, 1))
        s_rear = np.concatenate([zero, np.sin(theta[:, :-1] - theta[:, 1:])], axis=-1)
        s_front = np.concatenate([np.sin(theta[:, 1:] - theta[:, :-1]), zero], axis=-1)
        term = osc.feedback(theta, seg, op) if law is None else laws.feedback(law, theta, seg, s, T, *kLA)
        rate = op.omega + op.epsilon * (s_rear + s_front) + term
        theta = np.mod(theta + c0.control_dt * rate, osc.TWO_PI)
        state = body.advance(state, L, alpha, c0.substeps)
        if (n + 1) % every == 0:
            j = (n + 1) // every
            xs[:, j], ths[:, j] = state.x, theta
    return Trajectory(cfgs, st.t, xs, ths, alpha, state.x.copy(), state.v.copy(), theta.copy(), tension_sq)


_OSC = ("omega", "epsilon", "sigma", "L_bar", "A")


def _law_start(cfgs: list[ModelConfig], duration: float, record_dt: float) -> SimpleNamespace:
    """What both forms of simulate_laws start from: the schedule, the per-run parameters as (R, 1)
    columns, the grips, the initial phases and the body at rest, and the sample arrays with t = 0."""
    c0 = cfgs[0]
    n_ticks = round(duration / c0.control_dt)
    every = max(1, round(record_dt / c0.control_dt))

    def col(values) -> np.ndarray:
        return np.array([float(v) for v in values])[:, None]

    ops = [cf.oscillator_params() for cf in cfgs]
    op = SimpleNamespace(**{n: col(getattr(o, n) for o in ops) for n in _OSC}, waveform=c0.waveform)
    alpha = np.array([cf.alphas() for cf in cfgs])
    theta = np.array([initial_phases(cf) for cf in cfgs])
    state = chain.at_rest(osc.resting_length(theta, op))
    n_samples = n_ticks // every + 1
    R, N = alpha.shape
    xs, ths = np.empty((R, n_samples, N)), np.empty((R, n_samples, N - 1))
    xs[:, 0], ths[:, 0] = state.x, theta
    return SimpleNamespace(c0=c0, n_ticks=n_ticks, every=every, op=op, alpha=alpha, theta=theta, state=state,
                           xs=xs, ths=ths, t=np.arange(n_samples) * every * c0.control_dt,
                           **{n: col(getattr(cf, n) for cf in cfgs) for n in ("m", "k", "c")})


def _run_laws(cfgs: list[ModelConfig], law: FeedbackLaw | None, duration: float, record_dt: float) -> Trajectory:
    """simulate_laws on the compiled loop (kernel.run_laws)."""
    from . import kernel

    st = _law_start(cfgs, duration, record_dt)
    c0, alpha, state, xs, ths = st.c0, st.alpha, st.state, st.xs, st.ths
    R, N = alpha.shape
    K = N - 1

    def flat(col):  # a per-run (R, 1) column as the kernel's (R,)
        return np.ascontiguousarray(col[:, 0])

    par = [flat(getattr(st.op, name)) for name in _OSC]
    m, k, c = flat(st.m), flat(st.k), flat(st.c)
    zk, zn = np.zeros((K, R)), np.zeros((1, K, R))

    def runs_last(a):  # a stacked law's (R, ...) coefficients as the kernel's (..., R)
        return np.ascontiguousarray(np.moveaxis(np.asarray(a, dtype=float), 0, -1))

    if law is None:
        family, vec, mat, disc = 0, (zk, zk, zk, zk), (zn, zn), zk
    elif law.family == "local":
        family, vec, mat, disc = 1, tuple(runs_last(getattr(law, n)) for n in ("w_sin", "b_sin", "w_cos", "b_cos")), \
            (zn, zn), zk
    else:
        family = 2
        vec = (zk, runs_last(law.b_sin), zk, runs_last(law.b_cos))
        mat = (runs_last(law.w_sin), runs_last(law.w_cos))
        disc = runs_last(law.discrepancy)
    x, v, th = (np.ascontiguousarray(a.T) for a in (state.x, state.v, st.theta))
    alpha_t = np.ascontiguousarray(alpha.T)
    tension_sq = np.zeros(R)
    kernel.run_laws(x, v, th, alpha_t, k / m, c / m, alpha_t / m, k, *par, kernel.WAVEFORM[c0.waveform],
                    kernel.SHEAR_SOURCE[c0.shear_source], kernel.INTEGRATOR[c0.integrator], float(c0.dt),
                    int(c0.substeps), float(c0.control_dt), st.n_ticks, st.every, family, *vec, *mat, disc, xs, ths,
                    tension_sq)
    return Trajectory(cfgs, st.t, xs, ths, alpha, np.ascontiguousarray(x.T), np.ascontiguousarray(v.T),
                      np.ascontiguousarray(th.T), tension_sq)


def _blocks(runs: int, threads: int) -> np.ndarray:
    """Cut R runs into contiguous blocks for the threads: one per thread, or two per thread
    when each still holds 16 runs or more (so a thread slowed by other processes takes
    fewer blocks, while a block stays long enough for the SIMD loops over runs)."""
    n = max(min(threads, runs), min(runs // 16, 2 * threads), 1)
    return np.linspace(0, runs, n + 1).round().astype(np.int64)


def _progress(n_ticks: int, control_dt: float, enabled: bool):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=n_ticks, unit="tick", desc="simulating", leave=False, mininterval=0.5)
