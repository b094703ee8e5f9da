"""The reference integrator's compiled loop: every control tick of a batch of runs in one call.

This is `reference.simulate`'s schedule (see there) written out element by
element and compiled with numba, so that a tick costs arithmetic rather than
numpy's per-call overhead. Per control tick, for every run and segment:

    L_k     = L(theta_k)                                   eq. 2.2 / 3.1
    s_i     = alpha_i l~_i x'_i, fed to segment k by source eq. 2.4, 2.5, 2.7
    theta_k <- theta_k + control_dt theta'_k  (mod 2 pi)    eq. 2.6, explicit Euler
    x, x'   <- `substeps` RK4 (or semi-implicit Euler) steps of eq. 2.1-2.5 with L held

The chain is a path graph, so the forces are neighbour differences: per mass
and per RK4 stage, l = x_{k+1} - x_k, F_k = (k/m)(l_k - L_k) + (c/m) l'_k,
x''_i = F_i - F_{i-1} - (alpha_i/m) l~_i x'_i: 12 floating-point operations per
mass and force evaluation, about 70 per mass and RK4 step with the stage updates.

Layout: state arrays are (N, R), the run axis innermost, so each loop over runs
is a contiguous loop that the compiler turns into SIMD instructions over runs.
Runs are independent, so a batch is cut into blocks of runs that run on
threads of their own (`run_blocks`); a run's numbers do not depend on the cut.

The operations and their order are those of `plant_sim.chain.advance` and
`segment_controller.oscillator.step_chain`, except that k, c and alpha are
divided by m once instead of dividing the net force by m at every stage, so
the results differ from the literal transcription in the last bits (the tests
hold the two to 1e-12). sin and cos are the C library's, as numpy's float64 ones
are here (the same bits on 2 million arguments). No fast-math: the compiler may
not reorder the arithmetic.

Pure numerics (numpy + numba), no ROS. The first call compiles the loop (about
15-25 s here); numba caches the machine code in __pycache__ next to this file,
so later processes load it in well under a second.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor

import numba
import numpy as np

TWO_PI = 2.0 * math.pi
WAVEFORM = {"cosine": 0, "robot": 1}
SHEAR_SOURCE = {"rear": 0, "front": 1, "mean": 2}
INTEGRATOR = {"rk4": 0, "semi_implicit_euler": 1}

_jit = numba.njit(cache=True, nogil=True, error_model="numpy")


@_jit
def _acceleration(x, v, L, km, cm, g, l, F, a):
    """a = x'' of eq. 2.1 for state (x, v) of shape (N, R); l, F are (N-1, R) scratch."""
    N, R = x.shape
    for k in range(N - 1):
        x0, x1, v0, v1, Lk, lk, Fk = x[k], x[k + 1], v[k], v[k + 1], L[k], l[k], F[k]
        for r in range(R):
            d = x1[r] - x0[r]
            lk[r] = d
            Fk[r] = km[r] * (d - Lk[r]) + cm[r] * (v1[r] - v0[r])
    a0, F0, l0, v0, g0 = a[0], F[0], l[0], v[0], g[0]
    for r in range(R):
        a0[r] = F0[r] - g0[r] * l0[r] * v0[r]
    for i in range(1, N - 1):
        ai, Fi, Fp, li, lp, vi, gi = a[i], F[i], F[i - 1], l[i], l[i - 1], v[i], g[i]
        for r in range(R):
            ai[r] = (Fi[r] - Fp[r]) - gi[r] * (0.5 * (lp[r] + li[r])) * vi[r]
    an, Fn, ln, vn, gn = a[N - 1], F[N - 2], l[N - 2], v[N - 1], g[N - 1]
    for r in range(R):
        an[r] = -Fn[r] - gn[r] * ln[r] * vn[r]


@_jit
def _rk4(x, v, L, km, cm, g, h, steps, xs, vs, sx, sv, l, F, a):
    """`steps` classical RK4 steps, in place on x, v (same sums, in the same order, as chain.advance)."""
    N, R = x.shape
    hh, h6 = 0.5 * h, h / 6.0
    for _ in range(steps):
        _acceleration(x, v, L, km, cm, g, l, F, a)  # a1 at (x, v)
        for i in range(N):
            xi, vi, ai, xsi, vsi, sxi, svi = x[i], v[i], a[i], xs[i], vs[i], sx[i], sv[i]
            for r in range(R):
                xsi[r] = xi[r] + hh * vi[r]  # x2
                vsi[r] = vi[r] + hh * ai[r]  # v2
                sxi[r] = vi[r]
                svi[r] = ai[r]
        _acceleration(xs, vs, L, km, cm, g, l, F, a)  # a2
        for i in range(N):
            xi, vi, ai, xsi, vsi, sxi, svi = x[i], v[i], a[i], xs[i], vs[i], sx[i], sv[i]
            for r in range(R):
                w = vsi[r]
                sxi[r] = sxi[r] + 2.0 * w
                svi[r] = svi[r] + 2.0 * ai[r]
                xsi[r] = xi[r] + hh * w  # x3
                vsi[r] = vi[r] + hh * ai[r]  # v3
        _acceleration(xs, vs, L, km, cm, g, l, F, a)  # a3
        for i in range(N):
            xi, vi, ai, xsi, vsi, sxi, svi = x[i], v[i], a[i], xs[i], vs[i], sx[i], sv[i]
            for r in range(R):
                w = vsi[r]
                sxi[r] = sxi[r] + 2.0 * w
                svi[r] = svi[r] + 2.0 * ai[r]
                xsi[r] = xi[r] + h * w  # x4
                vsi[r] = vi[r] + h * ai[r]  # v4
        _acceleration(xs, vs, L, km, cm, g, l, F, a)  # a4
        for i in range(N):
            xi, vi, ai, vsi, sxi, svi = x[i], v[i], a[i], vs[i], sx[i], sv[i]
            for r in range(R):
                xi[r] = xi[r] + h6 * (sxi[r] + vsi[r])
                vi[r] = vi[r] + h6 * (svi[r] + ai[r])


@_jit
def _semi_implicit_euler(x, v, L, km, cm, g, h, steps, l, F, a):
    N, R = x.shape
    for _ in range(steps):
        _acceleration(x, v, L, km, cm, g, l, F, a)
        for i in range(N):
            xi, vi, ai = x[i], v[i], a[i]
            for r in range(R):
                vi[r] = vi[r] + h * ai[r]
                xi[r] = xi[r] + h * vi[r]


@_jit
def _segment_shear(x, v, alpha, source, out):
    """The shear each segment senses (chain.segment_shear of chain.shear), shape (N-1, R)."""
    N, R = x.shape
    for k in range(N - 1):
        o = out[k]
        for r in range(R):
            rear = alpha[k, r] * _mean_adjacent(x, k, r) * v[k, r]
            if source == 0:
                o[r] = rear
            else:
                front = alpha[k + 1, r] * _mean_adjacent(x, k + 1, r) * v[k + 1, r]
                o[r] = front if source == 1 else 0.5 * (rear + front)


@_jit
def _mean_adjacent(x, i, r):
    """l~_i of eq. 2.5 for run r."""
    N = x.shape[0]
    if i == 0:
        return x[1, r] - x[0, r]
    if i == N - 1:
        return x[N - 1, r] - x[N - 2, r]
    return 0.5 * ((x[i, r] - x[i - 1, r]) + (x[i + 1, r] - x[i, r]))


@_jit
def _oscillators(theta, s, dt, omega, epsilon, sigma, L_bar, A, waveform, L, diff, out):
    """L(theta) (eq. 2.2 / 3.1) into L, and oscillator.step_chain (eq. 2.6, explicit Euler) into out.

    diff is (K, R) scratch: diff[k] = sin(theta_{k+1} - theta_k), which is also
    -sin(theta_k - theta_{k+1}), the rear term of oscillator k+1 (sin is odd and
    so is the difference, exactly), so each pair costs one sine.
    """
    K, R = theta.shape
    for k in range(K - 1):
        t0, t1, d = theta[k], theta[k + 1], diff[k]
        for r in range(R):
            d[r] = math.sin(t1[r] - t0[r])
    for k in range(K):
        th, o, Lk, sk = theta[k], out[k], L[k], s[k]
        for r in range(R):
            t = th[r]
            if waveform == 0:
                Lk[r] = L_bar[r] * (1.0 + A[r] * (math.cos(t) - 1.0))
                slope = -L_bar[r] * A[r] * math.sin(t)
            elif np.mod(t, TWO_PI) < math.pi:
                Lk[r] = L_bar[r] * (1.0 + A[r] * (math.cos(2.0 * t) - 1.0))
                slope = -2.0 * L_bar[r] * A[r] * math.sin(2.0 * t)
            else:
                Lk[r] = L_bar[r]
                slope = 0.0
            rear = -diff[k - 1, r] if k > 0 else 0.0
            front = diff[k, r] if k < K - 1 else 0.0
            rate = omega[r] + epsilon[r] * (rear + front) + -sigma[r] * sk[r] * slope
            o[r] = np.mod(t + dt * rate, TWO_PI)


@_jit
def _run_block(x, v, theta, alpha, km, cm, g, omega, epsilon, sigma, L_bar, A,
               waveform, source, integrator, h, substeps, control_dt, n_ticks, every, tick0,
               xs_out, ths_out, r_offset):
    N, R = x.shape
    K = N - 1
    L = np.empty((K, R))
    s = np.empty((K, R))
    diff = np.empty((K, R))
    th_next = np.empty((K, R))
    xs, vs, sx, sv, a = np.empty((N, R)), np.empty((N, R)), np.empty((N, R)), np.empty((N, R)), np.empty((N, R))
    l, F = np.empty((K, R)), np.empty((K, R))
    for n in range(tick0, tick0 + n_ticks):
        _segment_shear(x, v, alpha, source, s)
        _oscillators(theta, s, control_dt, omega, epsilon, sigma, L_bar, A, waveform, L, diff, th_next)
        if integrator == 0:
            _rk4(x, v, L, km, cm, g, h, substeps, xs, vs, sx, sv, l, F, a)
        else:
            _semi_implicit_euler(x, v, L, km, cm, g, h, substeps, l, F, a)
        theta[:, :] = th_next
        if (n + 1) % every == 0:
            j = (n + 1) // every
            for r in range(R):
                for i in range(N):
                    xs_out[r_offset + r, j, i] = x[i, r]
                for k in range(K):
                    ths_out[r_offset + r, j, k] = theta[k, r]


def default_threads() -> int:
    """Threads for a batch: CATERPILLAR_THREADS if set, else the number of cores this process may use."""
    value = os.environ.get("CATERPILLAR_THREADS")
    return max(1, int(value)) if value else max(1, len(os.sched_getaffinity(0)))


def run_blocks(x, v, theta, alpha, km, cm, g, omega, epsilon, sigma, L_bar, A,
               waveform: int, source: int, integrator: int, h: float, substeps: int, control_dt: float,
               n_ticks: int, every: int, tick0: int, xs_out, ths_out, bounds, threads: int = 1) -> None:
    """Advance ticks tick0 .. tick0 + n_ticks - 1 in place on x, v (N, R) and theta (N-1, R).

    After tick n (counted from the start of the run) with (n + 1) % every == 0 the
    state is written to xs_out[:, (n + 1) // every] (R, S, N) and ths_out (R, S, N-1).
    Runs bounds[b]:bounds[b+1] form block b; the blocks run on `threads` threads
    (the compiled loop releases the GIL), each on contiguous copies of its columns.
    """
    per_run = (km, cm, omega, epsilon, sigma, L_bar, A)
    scalars = (waveform, source, integrator, h, substeps, control_dt, n_ticks, every, tick0)

    def block(r0: int, r1: int) -> None:
        cols = [np.ascontiguousarray(a[:, r0:r1]) for a in (x, v, theta, alpha, g)]
        _run_block(*cols[:4], *(np.ascontiguousarray(p[r0:r1]) for p in per_run[:2]), cols[4],
                   *(np.ascontiguousarray(p[r0:r1]) for p in per_run[2:]), *scalars, xs_out, ths_out, r0)
        x[:, r0:r1], v[:, r0:r1], theta[:, r0:r1] = cols[0], cols[1], cols[2]

    pairs = list(zip(bounds[:-1].tolist(), bounds[1:].tolist()))
    if threads <= 1 or len(pairs) == 1:
        for r0, r1 in pairs:
            block(r0, r1)
        return
    with ThreadPoolExecutor(min(threads, len(pairs))) as pool:
        for f in [pool.submit(block, r0, r1) for r0, r1 in pairs]:
            f.result()
