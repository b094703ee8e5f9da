"""The options of a run, defined once: each one's name, type, default, help and check.

`RunOptions` is what `caterpillar launch` (and, for the model options, `caterpillar
simulate`) takes as flags, what `caterpillar_bringup.api.Run` takes as keywords, and what
`launch.describe` turns into the run description that the run file holds. The flag of an
option is its name with dashes (`input_timeout` is `--input-timeout`) unless it says
otherwise; `add_arguments` makes a verb's flags and `from_arguments` reads them back.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import MISSING, dataclass, field, fields, replace
from typing import Any, Callable, Mapping

from segment_controller.runtime import DEFAULT_EXECUTOR, EXECUTORS

from ..science import config as _config
from .errors import OptionError

MODEL, LAUNCH = "model", "launch"  # the option groups: simulate takes MODEL, launch both
LINK_TIMEOUT_S = 0.5  # --link-timeout's default, the plant's link_timeout
MAX_DOMAIN = 232  # the largest ROS_DOMAIN_ID Fast DDS takes here (its ports for larger ids leave the range)


def port(text: str) -> int:
    """An argparse type: a TCP port, 1-65535; ArgumentTypeError for anything else."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid port {text!r}: a number 1-65535") from None
    if not 1 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"invalid port {value}: a number 1-65535")
    return value


def _positive(v) -> str | None:
    return None if v is None or (isinstance(v, (int, float)) and v > 0 and math.isfinite(v)) else "must be > 0"


def _non_negative(v) -> str | None:
    return None if isinstance(v, (int, float)) and v >= 0 and math.isfinite(v) else "must be >= 0"


def _at_least_one(v) -> str | None:
    return None if v is None or (isinstance(v, int) and not isinstance(v, bool) and v >= 1) else "must be >= 1"


def _domain(v) -> str | None:
    if v is None:
        return None
    return None if isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= MAX_DOMAIN else \
        f"must be a ROS_DOMAIN_ID, 0-{MAX_DOMAIN}"


def _fraction(v) -> str | None:
    return None if isinstance(v, (int, float)) and 0 <= v < 1 else "must be a fraction, 0 <= P < 1"


def _executor(v) -> str | None:
    return None if v in EXECUTORS else f"choose one of {', '.join(EXECUTORS)}"


def option(default: Any, help: str, *, group: str = LAUNCH, check: Callable[[Any], str | None] | None = None,
           flag: str | None = None, **argparse_kwargs) -> Any:
    """A field of RunOptions: its default, its help, its group (MODEL or LAUNCH), its check
    (a value -> None, or why it is refused), and how the command line spells it."""
    meta = {"help": help, "group": group, "check": check, "flag": flag, "argparse": argparse_kwargs}
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda d=default: type(d)(d), metadata=meta)
    return field(default=default, metadata=meta)


@dataclass
class RunOptions:
    """Every option of a run (see the module docstring); `check()` refuses a bad value by name."""

    config: Any = option("model_ii", f"one of {', '.join(_config.CONFIG_NAMES)} or a path to a ROS 2 params "
                         "YAML file", group=MODEL)
    masses: int | None = option(None, "N, the number of masses: N - 1 segments, one node each", group=MODEL,
                                type=int, metavar="N", check=_at_least_one)
    duration: float | None = option(None, "simulated seconds", group=MODEL, type=float, check=_positive)
    seed: int | None = option(None, "seed of the initial phases", group=MODEL, type=int)
    plant: str | None = option(None, "the simulated body: chain (eq. 2.1-2.5; the default) or mujoco (the body with "
                               "weight in the sagittal plane, docs/guides/mujoco.md); = --set plant=...", group=MODEL,
                               choices=_config.PLANTS)
    set: dict[str, Any] = option({}, "override a model parameter, e.g. --set p=1 --set sigma=0 (repeatable)",
                                 group=MODEL, action="append", metavar="NAME=VALUE")
    realtime: bool = option(False, "wall-clock timers instead of lockstep", action="store_true")
    domain: int | None = option(None, "ROS_DOMAIN_ID (0-232); default: a free one is picked", type=int,
                                check=_domain)
    respawn: bool = option(False, "restart a node that dies (a segment, or the plant from its last body state); "
                           "the run goes on", action="store_true")
    nodes_per_process: int | None = option(
        None, "host K segment nodes per process (1: one process per segment, the literal layout); default: one "
        "process per segment across hosts or with --respawn, else the segments share (cores - 1) processes",
        type=int, metavar="K", check=_at_least_one)
    compose: bool | None = option(
        None, "the plant's process also hosts the first process's worth of segment nodes (ROS 2 manual "
        "composition); default: composed in lockstep on one host up to N = 96 in the default layout (faster "
        "there, docs/guides/performance.md), not otherwise", action=argparse.BooleanOptionalAction)
    input_timeout: float = option(10.0, "seconds a lockstep node waits for an input", type=float, check=_positive)
    startup_timeout: float = option(60.0, "seconds the graph may take to discover itself and make its first ticks",
                                    type=float, check=_positive)
    executor: str = option(DEFAULT_EXECUTOR, "rclpy executor of the node processes (waitset: "
                           "segment_controller.executor, timers first; docs/guides/performance.md)", choices=EXECUTORS,
                           check=_executor)
    subnet: bool = option(False, "discover beyond localhost", action="store_true")
    record: str | None = option(None, "record the run to MCAP (rosbag2 layout)", metavar="PATH.mcap")
    hardware: str | None = option(None, "drive the robot's motor-driver board on this serial port (real time; see "
                                  "plant_sim/PROTOCOL.md)", metavar="PORT")
    calibration: str | None = option(None, "calibration file for --hardware (caterpillar calibrate)",
                                     metavar="YAML")
    reconnect: float = option(0.0, "--hardware: when the board stops answering, reopen the port and go on if it is "
                              "back within SECONDS (default 0: stop the run with an error)", type=float,
                              metavar="SECONDS", check=_non_negative)
    link_timeout: float = option(LINK_TIMEOUT_S, "--hardware: seconds without a sensor report after which the board counts as "
                                 "lost (a loaded host can delay its serial line by most of a second)", type=float,
                                 metavar="SECONDS", check=_positive)
    remaps: list[str] = option([], "an extra remap rule for one node (plant or segment_<k>); it takes precedence "
                               "over the chain wiring", flag="--remap", action="append", metavar="NODE:FROM:=TO")
    foxglove: int | None = option(None, "also serve the run to Foxglove on ws://127.0.0.1:PORT (default 8765); = "
                                  "--part foxglove=PORT", nargs="?", type=port, const=8765, metavar="PORT")
    discovery_server: str = option("", "use the Fast DDS Discovery Server at HOST:PORT (caterpillar "
                                   "discovery-server, or --part discovery-server on that host); with --hosts: auto "
                                   "(on the plant's host)", metavar="HOST:PORT")
    discovery_timeout: float | None = option(None, "seconds the plant waits for every node of the run (default "
                                             "max(60, --startup-timeout))", type=float, metavar="S",
                                             check=_positive)
    hosts: int | None = option(None, "the same run on H hosts simulated here (network namespaces; needs root)",
                               type=int, metavar="H", check=_at_least_one)
    loss: float = option(0.0, "with --hosts: drop this fraction of the packets entering every host (0 <= P < 1)",
                         type=float, metavar="P", check=_fraction)
    secure: str | None = option(None, "TLS with the run's authority and this host's certificate, from caterpillar "
                                "certs DIR (needs --discovery-server); docs/guides/secure.md", metavar="DIR")
    tls_name: str | None = option(None, "this host's certificate in DIR (default: the host name, or the only one)",
                                  metavar="NAME")

    def check(self) -> "RunOptions":
        """Refuse a bad value, naming the option as a flag and as a keyword; returns self."""
        for f in fields(self):
            check = f.metadata["check"]
            value = getattr(self, f.name)
            why = check(value) if check is not None else None
            if why is not None:
                raise OptionError(f"invalid {flag_of(f.name)} {value!r}: {why}")
        if self.loss and self.hosts is None:
            raise OptionError("--loss needs --hosts H: loss is injected on the simulated hosts' links")
        if self.reconnect and self.hardware is None:
            raise OptionError("--reconnect is for --hardware: a simulated body has no link to lose")
        if self.link_timeout != LINK_TIMEOUT_S and self.hardware is None:
            raise OptionError("--link-timeout is for --hardware: a simulated body has no link to lose")
        return self

    def model_overrides(self) -> dict[str, Any]:
        """The model parameters these options change: --set, then --masses, --duration, --seed, --plant."""
        out = dict(self.set)
        for name in ("masses", "duration", "seed", "plant"):
            if getattr(self, name) is not None:
                out[name] = getattr(self, name)
        return out

    def given(self, but: tuple[str, ...] = ()) -> list[str]:
        """The flags of the options that differ from their defaults, but those named in `but`."""
        default = RunOptions()
        return [flag_of(f.name) for f in fields(self)
                if f.name not in but and getattr(self, f.name) != getattr(default, f.name)]

    def with_values(self, **values) -> "RunOptions":
        """A copy with `values` changed (unknown names are a TypeError, as a keyword would be)."""
        return replace(self, **values)


def flag_of(name: str) -> str:
    """The command-line spelling of option `name`."""
    meta = next(f.metadata for f in fields(RunOptions) if f.name == name)
    return meta["flag"] or "--" + name.replace("_", "-")


def names(group: str | None = None) -> list[str]:
    """The options' names (of one group, or all)."""
    return [f.name for f in fields(RunOptions) if group is None or f.metadata["group"] == group]


SIZED_BY_MASSES = "a model is sized by its masses: give {}N (N masses, N - 1 segment nodes)"


def refuse_segments(parser: argparse.ArgumentParser) -> None:
    """A hidden --segments on `parser`, refused by `check_refused` (a model's size is --masses)."""
    parser.add_argument("--segments", dest="refused_segments", help=argparse.SUPPRESS)


def check_refused(args: argparse.Namespace) -> None:
    """OptionError for a --segments given on a model's command, saying what to give instead."""
    if getattr(args, "refused_segments", None) is not None:
        raise OptionError(f"--segments {args.refused_segments}: " + SIZED_BY_MASSES.format("--masses "))


def add_arguments(parser: argparse.ArgumentParser, groups: tuple[str, ...] = (MODEL, LAUNCH),
                  skip: tuple[str, ...] = ()) -> None:
    """The flags of the options of `groups` (but `skip`), on `parser`."""
    if MODEL in groups:
        refuse_segments(parser)
    for f in fields(RunOptions):
        if f.metadata["group"] not in groups or f.name in skip:
            continue
        kwargs = dict(f.metadata["argparse"])
        default = f.default if f.default_factory is MISSING else f.default_factory()
        if kwargs.get("action") == "append":
            default = []
        parser.add_argument(flag_of(f.name), dest=f.name, default=default, help=f.metadata["help"], **kwargs)


def from_arguments(args: argparse.Namespace, groups: tuple[str, ...] = (MODEL, LAUNCH)) -> RunOptions:
    """The options a parsed command line gives (the flags of `groups`), checked."""
    check_refused(args)
    values = {name: getattr(args, name) for name in names() if hasattr(args, name)
              and any(name in names(g) for g in groups)}
    if "set" in values:
        values["set"] = _config.parse_set(values["set"])
    if values.get("discovery_server") is None:
        values.pop("discovery_server", None)
    return RunOptions(**values).check()


def from_keywords(config: Any = "model_ii", **keywords) -> RunOptions:
    """The options of `api.Run(config, **keywords)`, checked; an unknown keyword is a TypeError."""
    if "segments" in keywords:
        raise OptionError("segments= is not an option: " + SIZED_BY_MASSES.format("masses="))
    values = dict(keywords)
    if "set" in values:
        values["set"] = dict(values["set"] or {})
    if "remaps" in values:
        values["remaps"] = list(values["remaps"] or [])
    for name in ("record", "secure", "calibration", "hardware"):
        if values.get(name) is not None:
            values[name] = str(values[name])
    return RunOptions(config=config, **values).check()


def defaults() -> Mapping[str, Any]:
    """Every option's default, by name."""
    d = RunOptions()
    return {f.name: getattr(d, f.name) for f in fields(d)}

