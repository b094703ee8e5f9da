"""The plant node's parameters: their names and defaults, and the checked settings they make,
without ROS (the node declares PARAMETERS and reads them through `PlantSettings.from_parameters`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

from . import body, chain
from .errors import ParameterError

CLOCK_MODES = ("lockstep", "realtime")
BACKENDS = ("sim", "mujoco", "serial")

# name, default; the comments say what a name is when the name does not
PARAMETERS: tuple[tuple[str, Any], ...] = (
    ("masses", 12),
    ("alpha", [10.0, 0.0, 0.0, 10.0, 10.0, 10.0, 10.0, 0.0, 0.0, 10.0, 10.0, 0.0]),  # grip per mass (eq. 2.4)
    ("m", 0.3), ("k", 100.0), ("c", 1.0), ("dt", 0.001), ("control_dt", 0.01), ("L_bar", 0.5),
    ("duration", 0.0),  # s; 0: until stopped (lockstep: simulated time, real time: wall time)
    ("input_timeout", 10.0), ("discovery_timeout", 60.0), ("startup_timeout", 60.0),
    ("integrator", "rk4"),
    ("shear_source", "rear"),
    ("clock_mode", "lockstep"),
    ("markers_every", 10),
    ("clock_every", 1),
    ("expect_state_subscribers", 0),
    ("expect_observers", 0),  # e.g. a recorder: must hear every topic from tick 0
    ("expect_monitors", 0),  # monitors that say "ready" on /diagnostics (the launcher's)
    ("backend", "sim"),  # "sim" (the chain), "mujoco" (the body with weight) or "serial" (the robot's board)
    # the MuJoCo body (plant_sim.body)
    ("held_to_line", False), ("motor_mass", 0.0), ("module_radius", 0.1), ("bending_stiffness", 10.0),
    ("bending_damping", 0.1), ("arch", 0.0), ("belly_grip", 0.0), ("gravity", body.GRAVITY), ("slope", 0.0),
    ("step_height", 0.0), ("step_at", 10.0),
    ("port", ""),
    ("calibration", ""),  # YAML file (caterpillar calibrate); empty: defaults
    ("reconnect_timeout", 0.0),  # serial: s to wait for a lost board (0: fail at once)
    ("link_timeout", 0.5),  # serial: s without a sensor report after which the board is lost
    ("run_id", ""),  # messages of another run (same domain) are dropped
    ("expect_nodes", [""]),  # the other nodes of the run (fully qualified names); default: the segments
    ("autostart", False),  # configure and activate itself (else a lifecycle manager does: the launcher)
    ("exit_on_configure_failure", False),  # a failed configure ends the process with its status (the launcher's)
    ("resume_state", ""),  # YAML file: the body state to go on from (ResumeState; a respawned plant's)
)


@dataclass(frozen=True)
class ResumeState:
    """Where a respawned plant goes on from: the last body state the plant before it published (tick
    n: the masses' positions and velocities, each segment's phase and resting length)."""

    tick: int
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    phase: tuple[float, ...]
    resting_length: tuple[float, ...]

    FIELDS = ("tick", "position", "velocity", "phase", "resting_length")

    @classmethod
    def load(cls, path: str, n: int) -> "ResumeState":
        """The state in the YAML file `path`, checked for `n` masses: ParameterError naming
        resume_state unless every field is there, finite and of its size."""
        import math

        import yaml

        try:
            data = yaml.safe_load(open(path).read())
            state = cls(tick=int(data["tick"]), **{k: tuple(float(v) for v in data[k]) for k in cls.FIELDS[1:]})
        except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
            raise ParameterError("resume_state", path, f"cannot read the body state to resume from: {exc!r}") from None
        # positions and velocities may be NaN: a robot's are not sensed (and its body is not set from them)
        sizes = {"position": n, "velocity": n, "phase": n - 1, "resting_length": n - 1}
        for name, size in sizes.items():
            values = getattr(state, name)
            finite = name in ("position", "velocity") or all(math.isfinite(v) for v in values)
            if len(values) != size or not finite:
                raise ParameterError("resume_state", path, f"{name} needs {size} finite values, has {values}")
        if state.tick < 0:
            raise ParameterError("resume_state", path, f"tick must be >= 0, is {state.tick}")
        return state

    def save(self, path: str) -> None:
        """Write the state to the YAML file `path` (as `load` reads it)."""
        import yaml

        with open(path, "w") as fh:
            yaml.safe_dump({"tick": self.tick, **{k: [float(v) for v in getattr(self, k)] for k in self.FIELDS[1:]}},
                           fh, sort_keys=False)


@dataclass(frozen=True)
class PlantSettings:
    """What the plant runs with, checked: the chain, its backend, the clock, the timeouts, and what
    the graph must hold before the run starts."""

    chain: chain.ChainParams
    body: body.BodyParams | None  # the MuJoCo body's (backend mujoco), else None
    backend: str
    shear_source: str
    port: str
    calibration: str
    reconnect_timeout: float
    link_timeout: float
    run_id: str
    control_dt: float
    mode: str
    duration: float
    input_timeout: float
    discovery_timeout: float
    startup_timeout: float  # at least input_timeout
    markers_every: int
    clock_every: int
    expect_state_subscribers: int
    observers: int
    expect_monitors: int
    expect_nodes: tuple[str, ...]
    resume: ResumeState | None = None  # a respawned plant's starting point

    @property
    def n(self) -> int:
        """Masses."""
        return len(self.chain.alpha)

    @property
    def n_ticks(self) -> int:
        """Control ticks of the run (0: until stopped)."""
        return round(self.duration / self.control_dt) if self.duration > 0 else 0

    @classmethod
    def from_parameters(cls, get: Callable[[str], Any], namespace: str = "/caterpillar") -> "PlantSettings":
        """The settings from the parameters' values (`get(name)`); a bad one raises ParameterError
        naming it. The segments the plant expects by default are `namespace`/segment_<k>."""
        n = int(get("masses"))
        alpha = [float(a) for a in get("alpha")]
        if len(alpha) != n:
            raise ParameterError("alpha", alpha, f"has {len(alpha)} entries but masses = {n}")
        params = chain.ChainParams(alpha=tuple(alpha), m=float(get("m")), k=float(get("k")), c=float(get("c")),
                                   dt=float(get("dt")), integrator=get("integrator"),
                                   max_length=2.0 * float(get("L_bar")))
        backend, mode = get("backend"), get("clock_mode")
        if backend not in BACKENDS:
            raise ParameterError("backend", backend, f"choose one of {', '.join(BACKENDS)}")
        if mode not in CLOCK_MODES:
            raise ParameterError("clock_mode", mode, f"choose one of {', '.join(CLOCK_MODES)}")
        bodyp = None
        if backend == "mujoco":
            bodyp = body.BodyParams(alpha=tuple(alpha), m=params.m, k=params.k, c=params.c, L_bar=float(get("L_bar")),
                                    dt=params.dt, integrator=params.integrator, held_to_line=get("held_to_line"),
                                    **{name: float(get(name)) for name in body.FLOAT_PARAMETERS})
        if backend == "serial" and mode != "realtime":
            raise ParameterError("clock_mode", mode, "the serial backend runs in real time only")
        resume = ResumeState.load(get("resume_state"), n) if get("resume_state") else None
        if resume is not None and backend == "mujoco":
            raise ParameterError("resume_state", get("resume_state"), "the body with weight cannot go on from a "
                                 "body state (its vertical motion and contacts are not in it): start it again")
        ns = namespace.rstrip("/")
        timeout = float(get("input_timeout"))
        return cls(chain=params, body=bodyp, backend=backend, shear_source=get("shear_source"), port=get("port"),
                   calibration=get("calibration"), reconnect_timeout=float(get("reconnect_timeout")),
                   link_timeout=_positive_parameter(get, "link_timeout"),
                   run_id=str(get("run_id")), control_dt=float(get("control_dt")), mode=mode,
                   duration=float(get("duration")), input_timeout=timeout,
                   discovery_timeout=float(get("discovery_timeout")),
                   startup_timeout=max(timeout, float(get("startup_timeout"))),
                   markers_every=max(1, int(get("markers_every"))), clock_every=max(1, int(get("clock_every"))),
                   expect_state_subscribers=int(get("expect_state_subscribers")),
                   observers=int(get("expect_observers")), expect_monitors=int(get("expect_monitors")),
                   expect_nodes=tuple(x for x in get("expect_nodes") if x)
                   or tuple(f"{ns}/segment_{k}" for k in range(n - 1)), resume=resume)


def _positive_parameter(get: Callable[[str], Any], name: str) -> float:
    value = float(get(name))
    if not value > 0:
        raise ParameterError(name, value, "must be > 0")
    return value


def make_backend(s: PlantSettings):
    """The body the settings name: the simulated chain, the body with weight in MuJoCo, or the robot's
    board on a serial port."""
    from .backend import SimulatedChain

    if s.backend == "sim":
        return SimulatedChain(s.chain, s.shear_source)
    if s.backend == "mujoco":
        from .mujoco_body import MujocoBody

        return MujocoBody(s.body, s.shear_source)
    from .serial_backend import Calibration, SerialBackend

    cal = Calibration.load(s.calibration, s.n - 1) if s.calibration else None
    return SerialBackend(s.port, s.n - 1, cal, reconnect_timeout=s.reconnect_timeout, sensor_timeout=s.link_timeout)
