"""Model configurations: one typed, validated object per run.

A config file is a ROS 2 parameters file (``/**: ros__parameters: {...}``),
so the same YAML feeds the reference integrator and, later, the nodes. A flat
mapping of the same keys is accepted too. Every key is a parameter below;
an unknown key, a bad type or a bad value is refused with a message naming it.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Mapping, Sequence

import yaml

from plant_sim.body import FLOAT_PARAMETERS, GRAVITY, BodyParams
from plant_sim.chain import SHEAR_SOURCES, ChainParams
from plant_sim.layouts import LAYOUTS, alpha_for
from segment_controller import laws
from segment_controller.errors import CaterpillarError, ParameterError
from segment_controller.laws import FeedbackLaw, LawError
from segment_controller.oscillator import OscillatorParams

# the paper's: table 1 with the layouts of fig. 3 and the robot of section 3
PAPER_CONFIGS = ("model_i", "model_ii", "model_iii", "robot_crawling", "robot_inching")
# the robot as a body with weight in MuJoCo (docs/guides/mujoco.md)
BODY_CONFIGS = ("robot_body_crawling", "robot_body_inching")
CONFIG_NAMES = PAPER_CONFIGS + BODY_CONFIGS
INITIAL_PHASES = ("random", "zero")
PLANTS = ("chain", "mujoco")  # the chain of eq. 2.1-2.5, or the body with weight in MuJoCo (plant_sim.body)
# the MuJoCo body's own parameters, beside the chain's (plant_sim.body.BodyParams)
BODY_PARAMETERS = ("held_to_line", *FLOAT_PARAMETERS)
FEEDBACK_READINGS = ("printed", "rescaled")
# The "rescaled" reading multiplies sigma by this: the smallest whole scale at
# which all three phase-shift claims of section 2.5 hold within 20 % with a
# margin over the seed spread (`caterpillar reproduce` re-runs the scan).
RESCALED_FEEDBACK_SCALE = 6.0


class ConfigError(CaterpillarError, ValueError):
    """A config file that cannot be read or has a bad entry; the message names the file and key."""


@dataclass(frozen=True)
class ModelConfig:
    """Everything one run needs. Names follow table 1 of the paper."""

    name: str = "custom"
    masses: int = 12  # N, the number of masses (modules); N - 1 segments, one oscillator each
    layout: str = "model_ii"  # named leg layout (plant_sim.layouts)
    alpha: tuple[float, ...] | None = None  # explicit grip per mass; overrides layout and p
    p: float = 10.0  # grip coefficient of a legged mass (section 2.5)
    # body (eq. 2.1-2.5)
    m: float = 0.3
    k: float = 100.0
    c: float = 1.0
    # control (eq. 2.2, 2.6, 2.7)
    L_bar: float = 0.5
    A: float = 0.3
    omega: float = 3.14
    epsilon: float = 0.2
    sigma: float = 0.2
    waveform: str = "cosine"
    # Which reading of the feedback scale (docs/guides/design.md, "The feedback scale"):
    # "printed" uses sigma as printed; "rescaled" multiplies sigma by
    # feedback_scale, the smallest departure from the text that reproduces
    # the reported phase shifts (fig. 4), and is the default.
    feedback: str = "rescaled"
    feedback_scale: float = RESCALED_FEEDBACK_SCALE  # used only when feedback == "rescaled"
    shear_source: str = "rear"  # which mass feeds segment k: rear (eq. 2.7), front, mean
    # a learned law (a file of segment_controller.laws) in place of eq. 2.7's feedback; "" = the paper's law
    feedback_law: str = ""
    # the simulated body: "chain" (eq. 2.1-2.5) or "mujoco" (plant_sim.body: the chain with weight, in the
    # sagittal plane); the rest of this block is the MuJoCo body's only
    plant: str = "chain"
    held_to_line: bool = False  # the MuJoCo body with forward joints only and no weight on its legs (validation)
    motor_mass: float = 0.0  # g added to every module (the robot's motor modules)
    module_radius: float = 0.1  # cm
    bending_stiffness: float = 10.0  # g cm^2 s^-2 per rad of turn at a module
    bending_damping: float = 0.1  # g cm^2 s^-1 per rad/s
    arch: float = 0.0  # rad of rest turn per unit of contraction: 0 = the body cannot lift itself
    belly_grip: float = 0.0  # alpha of a module without legs while it touches the ground
    gravity: float = GRAVITY  # cm s^-2
    slope: float = 0.0  # degrees, positive uphill
    step_height: float = 0.0  # cm: the ground rises by this much from x = step_at on
    step_at: float = 10.0  # cm
    # schedule
    dt: float = 1e-3  # physics step (s)
    control_dt: float = 1e-2  # control tick (s): phases exchanged, shear read
    integrator: str = "rk4"
    initial_phase: str = "random"  # "random" (uniform from the seed) or "zero"
    duration: float = 60.0
    seed: int = 0

    def __post_init__(self) -> None:
        _check_int("masses", self.masses, 2)
        _check_int("seed", self.seed, 0)
        if self.layout not in LAYOUTS:
            raise ParameterError("layout", self.layout, f"choose one of {', '.join(LAYOUTS)}")
        for name in ("p", "duration", "control_dt", "feedback_scale"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0):
                raise ParameterError(name, v, "must be a finite number >= 0")
        if self.control_dt <= 0:
            raise ParameterError("control_dt", self.control_dt, "must be > 0")
        if self.feedback not in FEEDBACK_READINGS:
            raise ParameterError("feedback", self.feedback, f"choose one of {', '.join(FEEDBACK_READINGS)}")
        if self.shear_source not in SHEAR_SOURCES:
            raise ParameterError("shear_source", self.shear_source, f"choose one of {', '.join(SHEAR_SOURCES)}")
        if self.plant not in PLANTS:
            raise ParameterError("plant", self.plant, f"choose one of {', '.join(PLANTS)}")
        if self.initial_phase not in INITIAL_PHASES:
            raise ParameterError("initial_phase", self.initial_phase, f"choose one of {', '.join(INITIAL_PHASES)}")
        if self.alpha is not None:
            object.__setattr__(self, "alpha", tuple(self.alpha))
            if len(self.alpha) != self.masses:
                raise ParameterError(
                    "alpha", list(self.alpha),
                    f"the leg layout has {len(self.alpha)} entries but the chain has masses = {self.masses}",
                )
        # Build the cores once: they validate their own parameters.
        self.chain_params()
        self.body_params()
        self.oscillator_params()
        if self.feedback_law:
            self.law()
        ratio = self.control_dt / self.dt
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ParameterError(
                "control_dt", self.control_dt,
                f"must be a whole multiple of the physics step dt = {self.dt} (ratio {ratio:.6g})",
            )

    @property
    def substeps(self) -> int:
        """Physics steps per control tick."""
        return round(self.control_dt / self.dt)

    @property
    def n_oscillators(self) -> int:
        """The number of oscillators, N - 1."""
        return self.masses - 1

    def alphas(self) -> tuple[float, ...]:
        """The grip coefficient of every mass: `alpha` if given, else the layout's with p."""
        if self.alpha is not None:
            return tuple(float(a) for a in self.alpha)
        return alpha_for(self.layout, self.masses, self.p)

    def chain_params(self) -> ChainParams:
        """The parameters of the body's chain of masses and springs (plant_sim)."""
        return ChainParams(alpha=self.alphas(), m=self.m, k=self.k, c=self.c, dt=self.dt,
                           integrator=self.integrator, max_length=2.0 * self.L_bar)

    def body_params(self) -> BodyParams:
        """The parameters of the body with weight (plant_sim.body): the chain's, and what MuJoCo adds."""
        return BodyParams(alpha=self.alphas(), m=self.m, k=self.k, c=self.c, L_bar=self.L_bar, dt=self.dt,
                          integrator=self.integrator, **{name: getattr(self, name) for name in BODY_PARAMETERS})

    def effective_sigma(self) -> float:
        """The feedback gain of the chosen reading: sigma, times feedback_scale when rescaled."""
        return self.sigma * (self.feedback_scale if self.feedback == "rescaled" else 1.0)

    def oscillator_params(self) -> OscillatorParams:
        """The parameters of the segments' phase oscillators, with the effective sigma."""
        return OscillatorParams(omega=self.omega, epsilon=self.epsilon, sigma=self.effective_sigma(),
                                L_bar=self.L_bar, A=self.A, waveform=self.waveform)

    def law(self) -> FeedbackLaw | None:
        """The learned feedback law the config names (None: the paper's law, eq. 2.7), checked
        against the body: a file that cannot be read or does not fit raises ParameterError."""
        if not self.feedback_law:
            return None
        path = Path(self.feedback_law).expanduser().resolve()
        try:
            stat = path.stat()
        except OSError as exc:
            raise ParameterError("feedback_law", self.feedback_law, f"cannot read it: {exc.strerror}") from None
        try:
            return _read_law(str(path), stat.st_mtime_ns, stat.st_size, self.n_oscillators)
        except LawError as exc:
            raise ParameterError("feedback_law", self.feedback_law, str(exc)) from None

    def replace(self, **changes: Any) -> "ModelConfig":
        """A copy with `changes` applied, validated again."""
        return dataclasses.replace(self, **changes)

    def to_parameters(self) -> dict[str, Any]:
        """The config as a flat mapping of its parameters (alpha as a list, left out when None)."""
        d = dataclasses.asdict(self)
        if d["alpha"] is None:
            d.pop("alpha")
        else:
            d["alpha"] = list(d["alpha"])
        return d


@functools.lru_cache(maxsize=64)
def _read_law(path: str, mtime_ns: int, size: int, segments: int) -> FeedbackLaw:
    """A law file read once per version (a study builds many configs naming one file)."""
    return laws.load(path, segments)


FIELDS = {f.name: f for f in dataclasses.fields(ModelConfig)}
_ALIASES = {"N": "masses", "L-bar": "L_bar", "Lbar": "L_bar", "eps": "epsilon"}


def _check_int(name: str, value: Any, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ParameterError(name, value, f"must be an integer >= {minimum}")


def _coerce(name: str, value: Any) -> Any:
    """Bring a YAML or command-line value to the field's type; refuse what does not fit."""
    ftype = FIELDS[name].type
    if name == "alpha":
        if value is None:
            return None
        if not isinstance(value, (list, tuple)):
            raise ParameterError(name, value, "must be a list with one grip coefficient per mass")
        return tuple(_coerce_float(f"alpha[{i}]", v) for i, v in enumerate(value))
    if ftype in ("int", int):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParameterError(name, value, "must be an integer")
        return value
    if ftype in ("float", float):
        return _coerce_float(name, value)
    if ftype in ("bool", bool):
        if not isinstance(value, bool):
            raise ParameterError(name, value, "must be true or false")
        return value
    if ftype in ("str", str):
        if not isinstance(value, str):
            raise ParameterError(name, value, "must be a string")
        return value
    return value


def _coerce_float(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(name, value, "must be a number")
    return float(value)


def canonical_name(name: str) -> str:
    """A parameter's field name, aliases (N, eps, ...) resolved; ParameterError if it is unknown."""
    name = _ALIASES.get(name, name)
    if name == "segments":  # a model is sized by its masses; "segments" counts the segment nodes, one fewer
        raise ParameterError(name, "?", "a model is sized by its masses: give masses=N (N - 1 segments, one node "
                             "each)")
    if name not in FIELDS:
        raise ParameterError(name, "?", f"unknown parameter; known: {', '.join(sorted(FIELDS))}")
    return name


def from_mapping(values: Mapping[str, Any], base: ModelConfig | None = None) -> ModelConfig:
    """`base` (default: the defaults) with the parameters of `values`, coerced to their types and validated."""
    changes = {}
    for key, value in values.items():
        name = canonical_name(str(key))
        changes[name] = _coerce(name, value)
    return dataclasses.replace(base or ModelConfig(), **changes)


def _config_dir() -> Path:
    return Path(str(resources.files("caterpillar_bringup") / "configs"))


def config_path(name_or_path: str) -> Path:
    """A named config (model_ii, ...) or a path to a YAML file."""
    if name_or_path in CONFIG_NAMES:
        return _config_dir() / f"{name_or_path}.yaml"
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") or path.exists():
        return path
    raise ConfigError(f"unknown config {name_or_path!r}: use one of {', '.join(CONFIG_NAMES)} or a path to a YAML file")


def read_yaml(path: Path, what: str, error: type[CaterpillarError] = ConfigError) -> Any:
    """The YAML document in `path`; `error` saying "cannot read WHAT PATH: ..." or "WHAT PATH is
    not valid YAML: ..." otherwise."""
    try:
        text = path.read_text()
    except OSError as exc:
        raise error(f"cannot read {what} {path}: {exc.strerror}") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise error(f"{what} {path} is not valid YAML: {exc}") from None


def read_parameters(path: Path) -> dict[str, Any]:
    """The parameter mapping of a ROS 2 params file (or a flat YAML mapping)."""
    doc = read_yaml(path, "config file")
    if not isinstance(doc, dict):
        raise ConfigError(f"config file {path} must hold a mapping of parameters")
    if len(doc) == 1:
        (node, body), = doc.items()
        if isinstance(body, dict) and "ros__parameters" in body:
            doc = body["ros__parameters"]
            if not isinstance(doc, dict):
                raise ConfigError(f"config file {path}: {node}.ros__parameters must be a mapping")
    return doc


def load(name_or_path: str, overrides: Mapping[str, Any] | None = None) -> ModelConfig:
    """Load a config and apply overrides; every error names the file or the parameter."""
    path = config_path(name_or_path)
    values = read_parameters(path)
    law = values.get("feedback_law")
    if isinstance(law, str) and law and not Path(law).expanduser().is_absolute():
        values = {**values, "feedback_law": str(path.parent / law)}  # a file's law sits beside it
    try:
        cfg = from_mapping(values)
    except ParameterError as exc:
        raise ConfigError(f"config file {path}: {exc}") from None
    if overrides:
        cfg = from_mapping(overrides, base=cfg)
    return cfg


def parse_set(items: Sequence[str]) -> dict[str, Any]:
    """`--set NAME=VALUE` items to a mapping; VALUE is read as YAML (numbers, lists, strings)."""
    out: dict[str, Any] = {}
    for item in items:
        name, sep, raw = item.partition("=")
        if not sep or not name:
            raise ParameterError(item, "?", "--set takes NAME=VALUE")
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError:
            value = raw
        out[canonical_name(name.strip())] = value
    return out
