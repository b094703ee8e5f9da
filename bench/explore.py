"""Benchmark: a study's throughput on Dask beside the compiled kernel alone, in one run.

The design is a Latin hypercube of POINTS points (default 10,000) over sigma,
epsilon, p (log) and the leg layout of Models (i)-(iii), DURATION simulated
seconds each (default 10). Timed, one after the other and `--repeat` times (the
best of each kept):

- kernel alone: the study run in this process without Dask: its configs built
  from the spec, cut into the study's own tasks (explore.batches, the batch size
  the cluster would get), each run by explore.run_batch, the function a Dask task
  runs (the integrator and the measures);
- the study on the embedded LocalCluster that `caterpillar explore` starts
  (explore.dask_client) of 1 worker, then of 2 workers (explore.explore into a
  fresh folder each time, the cluster started beforehand and its start-up timed
  apart): the same, plus the rows' keys, Dask's
  scheduling, the transfer of the rows and the Parquet parts written per task.

Ratios: 2 workers over 1 (goal >= 1.8 on this 2-core machine), and the
engine's overhead, 1 worker over the kernel alone, minus one (goal < 10 %). The
scheduler's own cost per task is measured with tasks that do nothing, and gives
the estimate for a cluster of W workers: the scheduler then limits the points
per second to batch / (cost per task), the workers to W / (cost per point).

Prints a table, then one JSON object as the last line.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import tempfile
import time

from caterpillar_bringup.science import explore


def design(points: int, duration: float, seed: int) -> explore.Spec:
    return explore.Spec(config="model_ii", duration=duration, design="lhs", n=points, design_seed=seed,
                        ranges={"sigma": {"low": 0.0, "high": 1.6, "log": False},
                                "epsilon": {"low": 0.0, "high": 0.8, "log": False},
                                "p": {"low": 0.05, "high": 10.0, "log": True},
                                "layout": {"choices": ["model_i", "model_ii", "model_iii"]}},
                        source="bench")


def kernel_alone(spec: explore.Spec, size: int) -> tuple[float, float, int]:
    """(wall, CPU) seconds of the study run one task after the other in this process: its configs
    built from the spec, cut into the study's own tasks, each run by explore.run_batch (no keys,
    no parts, no Dask); and the task count."""
    w0, c0 = time.perf_counter(), time.process_time()
    cfgs = explore.design(spec)
    work = list(explore.batches(((str(i), c) for i, c in enumerate(cfgs)), size))
    for pts in work:
        explore.run_batch(pts, spec.record_dt)
    return time.perf_counter() - w0, time.process_time() - c0, len(work)


def on_cluster(spec: explore.Spec, client) -> float:
    with tempfile.TemporaryDirectory(prefix="bench-explore-") as out:
        t0 = time.perf_counter()
        res = explore.explore(spec, out, client=client)
        wall = time.perf_counter() - t0
    assert res.computed == res.points, "the study resumed from an earlier folder"
    return wall


def task_cost(client, n: int = 2000) -> float:
    """Seconds per task of tasks that do nothing: the scheduler's and the transfer's cost alone."""
    client.gather(client.map(int, range(50), pure=False))  # warm
    t0 = time.perf_counter()
    client.gather(client.map(int, range(n), pure=False))
    return (time.perf_counter() - t0) / n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=10_000, help="points of the design (default 10000)")
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds per point (default 10)")
    ap.add_argument("--repeat", type=int, default=2, help="time each path this many times, keep the best (default 2)")
    ap.add_argument("--cluster-workers", type=int, default=100, help="workers of the estimated cluster (default 100)")
    args = ap.parse_args()
    logging.getLogger("distributed").setLevel(logging.WARNING)  # the clusters' start and close

    spec = design(args.points, args.duration, seed=1)
    size = explore.auto_batch(args.points, 1)
    explore.run_batch(next(explore.batches([(str(i), c) for i, c in enumerate(explore.design(spec)[:2])], 2)),
                      spec.record_dt)  # the kernel compiled or loaded from numba's cache, outside the timing
    clusters, startup = {}, {}
    with contextlib.ExitStack() as stack:
        for n in (1, 2):  # the embedded clusters `caterpillar explore` starts, started before the timing
            t0 = time.perf_counter()
            clusters[n] = stack.enter_context(explore.dask_client(workers=n))
            clusters[n].wait_for_workers(n)
            startup[n] = time.perf_counter() - t0
        best = {"kernel": (float("inf"), float("inf")), 1: float("inf"), 2: float("inf")}
        tasks = 0
        for _ in range(args.repeat):  # interleaved, so a noisy minute hits every path
            wall, cpu, tasks = kernel_alone(spec, size)
            best["kernel"] = min(best["kernel"], (wall, cpu))
            for n in (1, 2):
                best[n] = min(best[n], on_cluster(spec, clusters[n]))
        per_task = task_cost(clusters[1])

    t_k, cpu_k = best["kernel"]
    t1, t2 = best[1], best[2]
    per_point = t_k / args.points
    speedup, overhead = t1 / t2, t1 / t_k - 1.0
    size2 = explore.auto_batch(args.points, 2)
    w = args.cluster_workers
    # W workers on batches of B points: workers W / per_point points/s; scheduler B / per_task points/s
    workers_rate, sched_rate = w / per_point, size / per_task
    min_batch = w * per_task / per_point
    print(f"study: {args.points} points (Latin hypercube over sigma, epsilon, p, layout), {args.duration:g} s each, "
          f"N = 12; batches of {size} (1 worker) and {size2} (2 workers): {tasks} tasks; "
          f"best of {args.repeat}; {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}")
    print("                                  wall (s)   points/s")
    print(f"  kernel alone (this process)     {t_k:8.2f}   {args.points / t_k:8.0f}   (CPU {cpu_k:.2f} s, "
          f"{per_point * 1e3:.2f} ms a point)")
    print(f"  LocalCluster, 1 worker          {t1:8.2f}   {args.points / t1:8.0f}   (start-up {startup[1]:.1f} s, apart)")
    print(f"  LocalCluster, 2 workers         {t2:8.2f}   {args.points / t2:8.0f}   (start-up {startup[2]:.1f} s, apart)")
    print(f"  2 workers / 1 worker            {speedup:8.2f} x (goal >= 1.8)")
    print(f"  engine overhead, 1 worker       {overhead * 100:8.1f} % of the kernel's time (goal < 10 %)")
    print(f"  scheduler cost per empty task   {per_task * 1e3:8.2f} ms")
    print(f"  {w} workers: at most {workers_rate:,.0f} points/s from the workers; the scheduler passes "
          f"{sched_rate:,.0f} points/s at {size} points a task; batches of >= {min_batch:.0f} points keep it from limiting")
    print(json.dumps({"benchmark": "explore_throughput", "points": args.points, "duration_s": args.duration,
                      "batch": size, "tasks": tasks, "kernel_wall_s": round(t_k, 3), "kernel_cpu_s": round(cpu_k, 3),
                      "cluster_1_wall_s": round(t1, 3), "cluster_2_wall_s": round(t2, 3),
                      "startup_1_s": round(startup[1], 2), "startup_2_s": round(startup[2], 2),
                      "speedup_2_over_1": round(speedup, 3), "engine_overhead": round(overhead, 4),
                      "per_point_ms": round(per_point * 1e3, 4), "per_task_ms": round(per_task * 1e3, 3),
                      "estimate_workers": w, "estimate_worker_points_s": round(workers_rate),
                      "estimate_scheduler_points_s": round(sched_rate), "estimate_min_batch": round(min_batch, 1),
                      "load": round(os.getloadavg()[0], 2)}))


if __name__ == "__main__":
    main()
