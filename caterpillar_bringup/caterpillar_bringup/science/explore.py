"""`caterpillar explore`: maps of the gait over the parameter space, run on Dask.

A study is a spec (YAML) that names a base config, a duration and a design over
any of the model's parameters (config.ModelConfig: sigma, epsilon, p, omega,
feedback_scale, layout, masses, ...):

    config: model_ii          # a named config or a YAML file
    duration: 60              # s per run
    grid:                     # every combination (a full factorial design)
      sigma: [0.0, 0.2, 0.4, 0.6]
      p: [0.5, 1.0]

Optional keys: ``set`` (parameters held fixed for every point), ``random`` or
``lhs`` (``n`` points, a ``seed``, and ``ranges``: ``[low, high]``, ``{low, high,
log: true}`` or ``{choices: [...]}`` per parameter; crossed with the grid),
``seeds`` (a count, or a list of seeds: every point runs with each),
``record_dt`` (s, the sampling of the measures, default 0.1) and ``batch``
(points per task).

Every point runs the reference integrator (reference.simulate); its row in the
table holds every parameter of its config and the measures (``measure``):
distance, speed, rear-to-front lag, gait class, whether a wave formed, time to
converge and whether it converged. Points that can share a batch (same N, schedule and duration) run
many per task through the compiled kernel, so the scheduler sees a few hundred
tasks for a design of ten thousand points.

Results are keyed by a hash of every parameter, the sampling and the code that
computes them (``CODE_VERSION``); each finished task's rows are written at once
to OUT/parts/, so an explore stopped at any point and started again with the same
spec computes only what is missing, and its table is identical to an
uninterrupted run's. The work goes to a Dask cluster: an embedded LocalCluster
on this machine's cores by default, or an existing one by its scheduler address.

Pure numerics and Dask: no ROS.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import itertools
import json
import logging
import math
import os
import pickle
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

import numpy as np

from segment_controller.errors import CaterpillarError, ParameterError

from . import analysis, config

SPEC_KEYS = ("config", "duration", "set", "grid", "random", "lhs", "seeds", "record_dt", "batch", "maps", "facet")
DESIGNS = ("random", "lhs")
# parameters a design may not vary: the spec's own keys give them
_OWN_KEYS = {"duration": "the spec's 'duration' is every run's", "seed": "the seeds are the spec's 'seeds'"}
# a run has converged when its pair lags, averaged over the oscillator period that ends at a sample,
# stay within CONVERGED_RAD of their last-quarter values from that sample to the end, and that
# sample lies before the last quarter (so the lags held for at least a quarter of the run)
CONVERGED_RAD = 0.1
# a travelling wave has formed when the pairs' lags average at least this much in magnitude (rad): below
# it the segments contract nearly in unison (a wavelength of more than 2 pi / 0.05 = 126 segments)
WAVE_RAD_PER_PAIR = 0.05
MEASURES = ("distance_cm", "speed_cm_s", "phase_lag_rad", "gait", "wave", "converge_time_s", "converged")
# the files whose code computes a row: a change to any of them changes every key
_CODE_FILES = ("plant_sim/compiled.py", "plant_sim/chain.py", "plant_sim/layouts.py", "plant_sim/body.py",
               "plant_sim/mujoco_body.py",
               "segment_controller/oscillator.py", "segment_controller/laws.py", "science/kernel.py", "science/reference.py",
               "science/analysis.py", "science/config.py", "science/explore.py")
CONNECT_TIMEOUT = "20s"  # to reach an existing cluster's scheduler
MAX_BATCH = 256  # points per task at most: long enough for the kernel's loops over runs, short enough to share out


class SpecError(config.ConfigError):
    """A study spec that cannot be read or has a bad entry; the message names the file and key."""


class ClusterError(CaterpillarError):
    """The Dask cluster named cannot be reached or used; the message names its address."""


@dataclass(frozen=True)
class Spec:
    """A study: the base config, the duration, and the design (see the module docstring)."""

    config: str
    duration: float
    fixed: Mapping[str, Any] = field(default_factory=dict)
    grid: Mapping[str, Sequence[Any]] = field(default_factory=dict)
    design: str | None = None  # "random" or "lhs"
    n: int = 0
    design_seed: int = 0
    ranges: Mapping[str, Any] = field(default_factory=dict)
    seeds: tuple[int, ...] | None = None  # None: the base config's own seed
    record_dt: float = 0.1
    batch: int | None = None  # None: chosen from the design's size and the cluster's workers
    maps: tuple[tuple[str, str], ...] = ()
    facet: str | None = None
    source: str = "<spec>"


def _spec_error(source: str, key: str, why: str) -> SpecError:
    return SpecError(f"study spec {source}: {key}: {why}")


def _number(source: str, key: str, value: Any, minimum: float = 0.0, integer: bool = False) -> Any:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value >= minimum
    if integer:
        ok = ok and float(value).is_integer()
    if not ok:
        kind = "an integer" if integer else "a finite number"
        raise _spec_error(source, key, f"must be {kind} >= {minimum:g}, got {value!r}")
    return int(value) if integer else float(value)


def parse_spec(doc: Any, source: str = "<spec>") -> Spec:
    """A Spec from a parsed YAML mapping; every error names the key (and `source`)."""
    if not isinstance(doc, dict):
        raise SpecError(f"study spec {source} must be a mapping with at least config, duration and a design")
    unknown = sorted(set(map(str, doc)) - set(SPEC_KEYS))
    if unknown:
        raise _spec_error(source, unknown[0], f"unknown key; known: {', '.join(SPEC_KEYS)}")
    for key in ("config", "duration"):
        if key not in doc:
            raise _spec_error(source, key, "missing")
    if not isinstance(doc["config"], str):
        raise _spec_error(source, "config", f"must be a config name or a YAML file, got {doc['config']!r}")
    duration = _number(source, "duration", doc["duration"])
    if duration <= 0:
        raise _spec_error(source, "duration", "must be > 0")

    def mapping(key: str) -> dict[str, Any]:
        value = doc.get(key) or {}
        if not isinstance(value, dict):
            raise _spec_error(source, key, "must be a mapping of parameter names")
        out = {}
        for name, v in value.items():
            try:
                out[config.canonical_name(str(name))] = v
            except ParameterError as exc:
                raise _spec_error(source, f"{key}.{name}", str(exc)) from None
        return out

    fixed, grid = mapping("set"), mapping("grid")
    for name, values in grid.items():
        if not isinstance(values, list) or not values:
            raise _spec_error(source, f"grid.{name}", "must be a non-empty list of values")
    for name, why in _OWN_KEYS.items():
        if name in grid or name in fixed:
            raise _spec_error(source, f"{'grid' if name in grid else 'set'}.{name}", why)
    designs = [d for d in DESIGNS if d in doc]
    if len(designs) > 1:
        raise _spec_error(source, designs[1], f"give one of {' or '.join(DESIGNS)}, not both")
    design, n, design_seed, ranges = None, 0, 0, {}
    if designs:
        design = designs[0]
        body = doc[design]
        if not isinstance(body, dict) or "n" not in body or "ranges" not in body:
            raise _spec_error(source, design, "must be a mapping with n, ranges and optionally seed")
        extra = sorted(set(body) - {"n", "seed", "ranges"})
        if extra:
            raise _spec_error(source, f"{design}.{extra[0]}", "unknown key; known: n, seed, ranges")
        n = _number(source, f"{design}.n", body["n"], 1, integer=True)
        design_seed = _number(source, f"{design}.seed", body.get("seed", 0), 0, integer=True)
        if not isinstance(body["ranges"], dict) or not body["ranges"]:
            raise _spec_error(source, f"{design}.ranges", "must map parameter names to ranges")
        for name, rng in body["ranges"].items():
            key = f"{design}.ranges.{name}"
            try:
                canon = config.canonical_name(str(name))
            except ParameterError as exc:
                raise _spec_error(source, key, str(exc)) from None
            if canon in grid or canon in fixed or canon in _OWN_KEYS:
                raise _spec_error(source, key, _OWN_KEYS.get(canon, "is also fixed or on the grid"))
            ranges[canon] = _range(source, key, rng)
    if both := sorted(set(grid) & set(fixed)):
        raise _spec_error(source, f"grid.{both[0]}", "is also in set")
    if not grid and not design:
        raise _spec_error(source, "grid", "a spec needs a design: grid, random or lhs")

    seeds = doc.get("seeds")
    if seeds is not None:
        if isinstance(seeds, list):
            if not seeds:
                raise _spec_error(source, "seeds", "must not be empty")
            seeds = tuple(_number(source, f"seeds[{i}]", s, 0, integer=True) for i, s in enumerate(seeds))
        else:
            seeds = tuple(range(_number(source, "seeds", seeds, 1, integer=True)))
    record_dt = _number(source, "record_dt", doc.get("record_dt", 0.1))
    if record_dt <= 0:
        raise _spec_error(source, "record_dt", "must be > 0")
    batch = doc.get("batch")
    if batch is not None:
        batch = _number(source, "batch", batch, 1, integer=True)
    maps = doc.get("maps") or []
    if not isinstance(maps, list):
        raise _spec_error(source, "maps", "must be a list of [x, y] parameter pairs")
    pairs = []
    for i, pair in enumerate(maps):
        if not (isinstance(pair, list) and len(pair) == 2):
            raise _spec_error(source, f"maps[{i}]", f"must be a pair [x, y] of parameter names, got {pair!r}")
        pairs.append(tuple(_varied(source, f"maps[{i}]", str(p), grid, ranges) for p in pair))
    facet = doc.get("facet")
    if facet is not None:
        facet = _varied(source, "facet", str(facet), grid, ranges)
    return Spec(config=doc["config"], duration=duration, fixed=fixed, grid=grid, design=design, n=n,
                design_seed=design_seed, ranges=ranges, seeds=seeds, record_dt=record_dt, batch=batch,
                maps=tuple(pairs), facet=facet, source=source)


def _varied(source: str, key: str, name: str, grid, ranges) -> str:
    try:
        canon = config.canonical_name(name)
    except ParameterError as exc:
        raise _spec_error(source, key, str(exc)) from None
    if canon not in grid and canon not in ranges and canon != "seed":
        raise _spec_error(source, key, f"{canon} is not varied by the design (varied: "
                          f"{', '.join([*grid, *ranges]) or 'nothing'})")
    return canon


def varied_parameter(spec: Spec, name: str, where: str) -> str:
    """`name` as a parameter the spec varies (grid, ranges, or seed); SpecError naming `where` if not."""
    return _varied(spec.source, where, name, spec.grid, spec.ranges)


def _range(source: str, key: str, rng: Any) -> dict[str, Any]:
    """A sampled parameter's range: {"low", "high", "log"} or {"choices"}."""
    if isinstance(rng, list):
        rng = dict(zip(("low", "high"), rng)) if len(rng) == 2 else {"bad": rng}
    if not isinstance(rng, dict):
        raise _spec_error(source, key, f"must be [low, high], {{low, high, log}} or {{choices: [...]}}, got {rng!r}")
    if "choices" in rng:
        if set(rng) != {"choices"} or not isinstance(rng["choices"], list) or not rng["choices"]:
            raise _spec_error(source, key, "choices must be a non-empty list, alone")
        return {"choices": list(rng["choices"])}
    if set(rng) - {"low", "high", "log"} or not {"low", "high"} <= set(rng):
        raise _spec_error(source, key, f"must be [low, high], {{low, high, log}} or {{choices: [...]}}, got {rng!r}")
    low = _number(source, f"{key}.low", rng["low"], -math.inf)
    high = _number(source, f"{key}.high", rng["high"], -math.inf)
    log = rng.get("log", False)
    if not isinstance(log, bool):
        raise _spec_error(source, f"{key}.log", "must be true or false")
    if not high > low:
        raise _spec_error(source, key, f"high ({high:g}) must be above low ({low:g})")
    if log and low <= 0:
        raise _spec_error(source, key, "a log range needs low > 0")
    return {"low": low, "high": high, "log": log}


def load_spec(path: str | os.PathLike) -> Spec:
    """The study spec in the YAML file `path`; SpecError naming the file and key on any fault."""
    p = Path(path)
    return parse_spec(config.read_yaml(p, "study spec", SpecError), str(p))


# --------------------------------------------------------------------------- the design

def _sampled(spec: Spec) -> list[dict[str, Any]]:
    """The random or Latin-hypercube points of the spec (empty list: none)."""
    if not spec.design:
        return [{}]
    rng = np.random.default_rng(spec.design_seed)
    names = list(spec.ranges)
    if spec.design == "lhs":  # one point per stratum in every dimension, strata paired at random
        u = (np.array([rng.permutation(spec.n) for _ in names]).T + rng.uniform(size=(spec.n, len(names)))) / spec.n
    else:
        u = rng.uniform(size=(spec.n, len(names)))
    points = []
    for row in u:
        point = {}
        for name, q in zip(names, row):
            r = spec.ranges[name]
            if "choices" in r:
                point[name] = r["choices"][min(int(q * len(r["choices"])), len(r["choices"]) - 1)]
            elif config.FIELDS[name].type in ("int", int):  # integers: each of low..high equally likely
                lo, hi = math.ceil(r["low"]), math.floor(r["high"])
                point[name] = int(min(lo + math.floor(q * (hi - lo + 1)), hi))
            elif r["log"]:
                point[name] = float(math.exp(math.log(r["low"]) + q * (math.log(r["high"]) - math.log(r["low"]))))
            else:
                point[name] = float(r["low"] + q * (r["high"] - r["low"]))
        points.append(point)
    return points


def iter_design(spec: Spec) -> Iterator[config.ModelConfig]:
    """Every point of the study as a validated config, in the design's order: the grid's
    combinations (its keys in the spec's order, the last varying fastest), each crossed with
    the sampled points, each with every seed. A bad value is refused naming the point."""
    base = config.load(spec.config)
    seeds = spec.seeds if spec.seeds is not None else (base.seed,)
    sampled = _sampled(spec)
    for combo in itertools.product(*spec.grid.values()):
        g = dict(zip(spec.grid, combo))
        for s in sampled:
            for seed in seeds:
                point = {**spec.fixed, **g, **s, "seed": seed, "duration": spec.duration}
                try:
                    yield config.from_mapping(point, base=base)
                except ParameterError as exc:
                    raise SpecError(f"study spec {spec.source}: the point {dict(**g, **s)}: {exc}") from None


def design(spec: Spec) -> list[config.ModelConfig]:
    """iter_design as a list."""
    return list(iter_design(spec))


def check_values(spec: Spec) -> None:
    """Refuse, before any work, a value of the grid or an end of a range that no point could take
    (each on the base config with the fixed parameters); the error names the point."""
    base = config.load(spec.config)
    trials = [{name: v} for name, values in spec.grid.items() for v in values]
    for name, r in spec.ranges.items():
        trials += [{name: v} for v in r["choices"]] if "choices" in r else [{name: r["low"]}, {name: r["high"]}]
    for point in trials or [{}]:
        try:
            config.from_mapping({**spec.fixed, **point, "duration": spec.duration}, base=base)
        except ParameterError as exc:
            raise SpecError(f"study spec {spec.source}: the point {point}: {exc}") from None


def size(spec: Spec) -> int:
    """How many points the study has (grid combinations x sampled points x seeds)."""
    n = math.prod(len(v) for v in spec.grid.values()) * (spec.n if spec.design else 1)
    return n * (len(spec.seeds) if spec.seeds is not None else 1)


# --------------------------------------------------------------------------- keys

def _code_version() -> str:
    """The package's version and a hash of the code that computes a row."""
    from importlib import resources

    h = hashlib.sha256()
    roots = {"plant_sim": resources.files("plant_sim"), "segment_controller": resources.files("segment_controller"),
             "science": resources.files("caterpillar_bringup") / "science"}
    for rel in _CODE_FILES:
        top, _, rest = rel.partition("/")
        h.update(rel.encode() + b"\0" + (roots[top] / rest).read_bytes())
    try:
        version = metadata.version("caterpillar_bringup")
    except metadata.PackageNotFoundError:
        version = "unknown"
    return f"{version}+{h.hexdigest()[:16]}"


CODE_VERSION = _code_version()


_PARAMETERS = tuple(name for name in config.FIELDS if name != "name")


def parameters(cfg: config.ModelConfig) -> dict[str, Any]:
    """What a row's result depends on: every parameter of the config but its name (alpha as a
    list, left out when None: config.ModelConfig.to_parameters without the name)."""
    p = {name: getattr(cfg, name) for name in _PARAMETERS}
    if p["alpha"] is None:
        del p["alpha"]
    else:
        p["alpha"] = list(p["alpha"])
    return p


def point_key(cfg: config.ModelConfig | Mapping[str, Any], record_dt: float, code: str = CODE_VERSION) -> str:
    """The hash that keys a point's row: every parameter (of a config, or its `parameters`), the
    sampling and the code version."""
    params = parameters(cfg) if isinstance(cfg, config.ModelConfig) else cfg
    body = {"parameters": params, "record_dt": float(record_dt), "code": code}
    if params.get("feedback_law"):  # a learned law is keyed by what it says, not where it lies
        law = config.from_mapping({"feedback_law": params["feedback_law"], "masses": params["masses"]}).law()
        body["law"] = {k: v for k, v in law.to_document().items() if k != "meta"}
    doc = json.dumps(body, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(doc.encode()).hexdigest()[:24]


# --------------------------------------------------------------------------- the measures

def convergence_time(t: np.ndarray, theta: np.ndarray, period: float) -> float:
    """When the pair lags settled (s; inf if they never did): the first sample from which on the
    lags, each averaged over the `period` that ends at the sample, stay within CONVERGED_RAD of
    their circular means over the last quarter."""
    lags = analysis.pair_lags(theta)
    if lags.shape[-1] == 0:
        return float(t[0])
    final = np.angle(np.exp(1j * lags[analysis.last_quarter(t)]).mean(axis=0))
    dev = analysis.wrap(lags - final)
    dt = float(t[1] - t[0]) if len(t) > 1 else 1.0
    w = max(1, min(len(t), round(period / dt)))
    c = np.cumsum(np.vstack([np.zeros((1, dev.shape[1])), dev]), axis=0)
    mean = (c[w:] - c[:-w]) / w  # the mean over samples j - w + 1 .. j, for j = w - 1 ..
    far = np.flatnonzero(np.abs(mean).max(axis=1) >= CONVERGED_RAD)
    if far.size == 0:
        return float(t[w - 1])
    j = int(far[-1]) + 1 + (w - 1)  # the first sample after the last one out of tolerance
    return float(t[j]) if j < len(t) else math.inf


def measure(traj, r: int) -> dict[str, Any]:
    """The measures of run `r` of a trajectory: analysis.summarize's distance, speed, lag and gait;
    whether a wave formed (WAVE_RAD_PER_PAIR); the time to converge (None, a null in the table,
    for a run that did not converge)."""
    s = analysis.summarize_trajectory(traj, r)
    cfg = traj.configs[r]
    settle = convergence_time(traj.t, traj.theta[r], 2.0 * math.pi / cfg.omega if cfg.omega > 0 else traj.t[-1])
    converged = settle <= traj.t[0] + 0.75 * (traj.t[-1] - traj.t[0])
    lags = np.abs(s["pair_lags_rad"])
    return {"distance_cm": s["distance_cm"], "speed_cm_s": s["speed_cm_s"], "phase_lag_rad": s["phase_lag_rad"],
            "gait": s["gait"], "wave": bool(lags.size and lags.mean() >= WAVE_RAD_PER_PAIR), "converge_time_s": settle if converged else None, "converged": bool(converged)}


def run_batch(points: Sequence[tuple[str, dict[str, Any]]], record_dt: float) -> list[dict[str, Any]]:
    """Run (key, parameters) points as one batch of the reference integrator on one thread (a
    Dask task); return one row each: its key, its parameters and its measures."""
    from . import reference

    cfgs = [config.from_mapping(p) for _, p in points]
    traj = reference.simulate(cfgs, record_dt=record_dt, threads=1)
    return [{"key": key, **params, **measure(traj, r)} for r, (key, params) in enumerate(points)]


def run_task(points: bytes, record_dt: float) -> bytes:
    """A study's Dask task: the pickled (key, parameters) points run by run_batch, their rows
    returned as a Parquet part (bytes), so the client only writes them to a file and the rows
    cross the network in columns."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    sink = pa.BufferOutputStream()
    pq.write_table(_part_table(run_batch(pickle.loads(points), record_dt)), sink)
    return sink.getvalue().to_pybytes()


# --------------------------------------------------------------------------- the table

_BATCH_KEYS = ("masses", "dt", "control_dt", "integrator", "waveform", "shear_source", "duration", "feedback_law",
               "plant")


def batches(todo: Iterable[tuple[str, config.ModelConfig | dict[str, Any]]],
            size: int) -> Iterator[list[tuple[str, dict[str, Any]]]]:
    """(key, config or its `parameters`) points cut into tasks of `size` points (the last of each
    kind fewer), each of points that can share a batch (the same N, schedule and duration:
    reference.simulate); a task is yielded as soon as it is full, so the first starts while the
    rest of the design is still being read."""
    groups: dict[tuple, list] = {}
    for key, point in todo:
        params = parameters(point) if isinstance(point, config.ModelConfig) else point
        group = groups.setdefault(tuple(params[k] for k in _BATCH_KEYS), [])
        group.append((key, params))
        if len(group) == size:
            yield group[:]
            group.clear()
    yield from (g for g in groups.values() if g)


def auto_batch(points: int, workers: int) -> int:
    """Points per task: about eight tasks per worker (so a slow or lost worker leaves little
    behind), at most MAX_BATCH."""
    return max(1, min(MAX_BATCH, math.ceil(points / (8 * max(1, workers)))))


@functools.cache
def _schema():
    import pyarrow as pa

    types = {"int": pa.int64(), "float": pa.float64(), "str": pa.string(), "bool": pa.bool_()}
    fields = [pa.field("point", pa.int64()), pa.field("key", pa.string()), pa.field("config", pa.string())]
    for name, f in config.FIELDS.items():
        if name == "name":
            continue
        fields.append(pa.field(name, pa.list_(pa.float64()) if name == "alpha" else types[str(f.type)]))
    fields += [pa.field("distance_cm", pa.float64()), pa.field("speed_cm_s", pa.float64()),
               pa.field("phase_lag_rad", pa.float64()), pa.field("gait", pa.string()), pa.field("wave", pa.bool_()),
               pa.field("converge_time_s", pa.float64()), pa.field("converged", pa.bool_())]
    return pa.schema(fields)


def write_atomic(path: Path, write: Callable[[Path], None]) -> None:
    """`write(tmp)` to a temporary file beside `path`, then rename it to `path`: a reader sees the
    old file or the whole new one, never half of it."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    write(tmp)
    os.replace(tmp, path)


@functools.cache
def _part_schema():
    """A part's columns: the table's, but the point's index and the spec's config name."""
    import pyarrow as pa

    return pa.schema([f for f in _schema() if f.name not in ("point", "config")])


def _part_table(rows: list[dict[str, Any]]):
    import pyarrow as pa

    part = _part_schema()
    return pa.Table.from_pylist([{k: r.get(k) for k in part.names} for r in rows], schema=part)


def read_parts(parts: Path, files: Iterable[Path] | None = None) -> dict[str, dict[str, Any]]:
    """The rows already computed under `parts` (or in `files`), key -> row. A part cut short by a
    crash is never seen: each is written to a temporary name and renamed when complete."""
    import pyarrow.parquet as pq

    rows = {}
    for f in sorted(parts.glob("part-*.parquet") if files is None else files):
        for row in pq.read_table(f).to_pylist():
            rows[row["key"]] = row
    return rows


@dataclass
class Result:
    """An explore's outcome: the table (a pyarrow Table), where it was written, and counts."""

    table: Any
    path: Path
    points: int
    computed: int  # points computed by this call (the others were in the parts already)
    tasks: int


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None) -> Iterator[Any]:
    """A Dask client: of the cluster at `scheduler` (tcp://HOST:PORT), or of an embedded
    LocalCluster of `workers` processes (default: this machine's cores), one thread each."""
    from distributed import Client, LocalCluster

    if scheduler:
        if "://" not in scheduler:
            raise ClusterError(f"--scheduler {scheduler!r}: give the scheduler's address as tcp://HOST:PORT")
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT)
        except (OSError, TimeoutError, ValueError) as exc:
            raise ClusterError(f"cannot reach the Dask scheduler at {scheduler} within {CONNECT_TIMEOUT}: "
                               f"{exc}") from None
        with client:
            yield client
        return
    import dask

    from . import kernel

    n = workers or kernel.default_threads()
    # the workers' statistical profiler samples the task's thread every 10 ms: about 5 % of a task here
    with dask.config.set({"distributed.worker.profile.enabled": False}):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                               silence_logs=logging.ERROR)
    with cluster, Client(cluster) as client:
        yield client


def map_tasks(fn: Callable[..., Any], items: Sequence[Any], *, desc: str, progress: bool = False,
              workers: int | None = None, client: Any = None, **kwargs: Any) -> list[Any]:
    """fn(item, **kwargs) for every item, one Dask task each, on `client` or else an embedded
    LocalCluster (dask_client); the results in the items' order. A progress bar (`desc`) counts
    finished tasks."""
    if client is None:
        with dask_client(workers=workers) as own:
            return map_tasks(fn, items, desc=desc, progress=progress, client=own, **kwargs)
    futures = client.map(fn, list(items), pure=False, **kwargs)
    if progress:
        from distributed import as_completed
        from tqdm import tqdm

        for _ in tqdm(as_completed(futures), total=len(futures), desc=desc, unit="run"):
            pass
    return client.gather(futures)


def explore(spec: Spec | str | os.PathLike, out: str | os.PathLike, *, scheduler: str | None = None,
            workers: int | None = None, client: Any = None, progress: bool = False, csv: bool = False) -> Result:
    """Run a study (a Spec or a spec file) and write its table to OUT/explore.parquet (and
    explore.csv with `csv`); the finished tasks' rows go to OUT/parts/ as they come, and a
    point already there is not computed again. The work runs on `client`, or on the cluster
    at `scheduler`, or on an embedded LocalCluster of `workers` processes."""
    spec = spec if isinstance(spec, Spec) else load_spec(spec)
    check_values(spec)
    outdir = Path(out)
    parts = outdir / "parts"
    parts.mkdir(parents=True, exist_ok=True)
    done = read_parts(parts)
    keys: list[str] = []
    counts = {"todo": 0, "tasks": 0}

    def todo() -> Iterator[tuple[str, dict[str, Any]]]:
        seen = set()
        for cfg in iter_design(spec):
            params = parameters(cfg)
            key = point_key(params, spec.record_dt)
            keys.append(key)
            if key not in done and key not in seen:  # a repeated point runs once
                seen.add(key)
                counts["todo"] += 1
                yield key, params

    with contextlib.ExitStack() as stack:
        pending = todo()
        first = next(pending, None)
        if first is not None:
            if client is None:
                client = stack.enter_context(dask_client(scheduler, workers))
            n_workers = max(1, len(client.scheduler_info(n_workers=-1).get("workers", {})))
            per_task = spec.batch or auto_batch(size(spec) - len(done), n_workers)
            work = batches(itertools.chain([first], pending), per_task)
            done.update(_run(client, work, spec.record_dt, parts, progress, size(spec), counts))
    table = _table(spec, keys, done)
    _write_tables(table, outdir, csv)
    return Result(table=table, path=outdir / "explore.parquet", points=len(keys), computed=counts["todo"],
                  tasks=counts["tasks"])


def _run(client, work: Iterable, record_dt: float, parts: Path, progress: bool, total: int,
         counts: dict[str, int]) -> dict[str, dict]:
    """Submit the tasks as `work` yields them, then write each one's part to a file as it
    finishes; return their rows. counts["todo"] is the points to compute once `work` is spent."""
    from distributed import as_completed

    futures = {}
    bar = None
    written = []
    try:
        for pts in work:
            name = hashlib.sha256("".join(k for k, _ in pts).encode()).hexdigest()[:20]
            # one opaque argument: Dask walks a task's arguments looking for futures, about 30 us a point
            blob = pickle.dumps(pts, protocol=pickle.HIGHEST_PROTOCOL)
            futures[client.submit(run_task, blob, record_dt, key=f"explore-{name}", pure=False)] = len(pts)
        counts["tasks"] = len(futures)
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=total, initial=total - counts["todo"], unit="point", desc="explore", mininterval=0.5,
                       smoothing=0.1)
        for fut in as_completed(futures):
            data = fut.result()
            path = parts / f"part-{fut.key.removeprefix('explore-')}.parquet"
            write_atomic(path, lambda p: p.write_bytes(data))
            written.append(path)
            if bar is not None:
                bar.update(futures[fut])
    finally:
        if bar is not None:
            bar.close()
        client.cancel(list(futures))
    return read_parts(parts, written)


def _table(spec: Spec, keys: Sequence[str], rows: Mapping[str, dict]):
    import pyarrow as pa

    out = [{**rows[k], "point": i, "config": spec.config} for i, k in enumerate(keys)]
    return pa.Table.from_pylist(out, schema=_schema())


def _write_tables(table, outdir: Path, csv: bool) -> None:
    import pyarrow.parquet as pq

    write_atomic(outdir / "explore.parquet", lambda p: pq.write_table(table, p))
    if csv:
        import pyarrow as pa
        import pyarrow.csv as pacsv

        flat = table
        if "alpha" in table.column_names:  # CSV has no lists: the grips as one JSON text
            i = table.column_names.index("alpha")
            flat = table.set_column(i, "alpha", pa.array([None if a is None else json.dumps(a)
                                                          for a in table.column("alpha").to_pylist()], pa.string()))
        write_atomic(outdir / "explore.csv", lambda p: pacsv.write_csv(flat, p))
