"""The plant's hardware interface, in the manner of ros2_control.

The plant node drives one backend through a read/write cycle and does not know
which one it is:

    backend.start(L0)        initial resting lengths (the chain starts at rest on them)
    backend.write(L)         command resting lengths, held until the next write
    backend.update(dt)       let dt seconds of the body pass (simulate, or wait for the robot)
    backend.read()           sensed shear per segment and the body state
    backend.rest()           the safe state: the motors unwound to rest (a simulation holds still)
    backend.resume(x, v, L, t)  go on from a body state (a respawned plant); False: start again
    backend.hardware_id      what it drives (for /diagnostics)
    backend.link_stats()     counters of the link to the hardware ({} for a simulation)

`SimulatedChain` is the chain of eq. 2.1-2.5 (plant_sim.chain), stepped by the
compiled loops of plant_sim.compiled. A serial bridge to the robot's motor driver
implements the same protocol. Numerics only (numpy, numba), no ROS.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from . import chain, compiled
from .errors import ParameterError


@dataclass
class BodyReading:
    """What a backend reports after an update; arrays are 1-D."""

    t: float
    segment_shear: np.ndarray  # (N-1,) the shear each segment senses
    position: np.ndarray  # (N,)
    velocity: np.ndarray
    alpha: np.ndarray
    friction_coefficient: np.ndarray
    friction_force: np.ndarray
    length: np.ndarray  # (N-1,)
    resting_length: np.ndarray
    # a body in its plane (plant_sim.mujoco_body): each module's lowest point above the ground plane (cm)
    # and its pitch (rad); empty for a body on the line
    height: np.ndarray = field(default_factory=lambda: np.zeros(0))
    pitch: np.ndarray = field(default_factory=lambda: np.zeros(0))


def check_grip(mass: int, alpha: float, n_masses: int) -> None:
    """ParameterError unless `mass` is one of the body's n_masses and `alpha` a grip coefficient (finite, >= 0):
    what a simulated backend's set_alpha accepts."""
    if not (0 <= mass < n_masses):
        raise ParameterError("mass", mass, f"must be 0..{n_masses - 1}")
    if not (np.isfinite(alpha) and alpha >= 0):
        raise ParameterError("alpha", alpha, "a grip coefficient must be finite and >= 0")


class PlantBackend(Protocol):
    """What the plant node drives, SimulatedChain or SerialBackend: the read/write cycle the module docstring
    describes."""

    n_masses: int
    hardware_id: str

    def start(self, resting_lengths: np.ndarray) -> None:
        """Start the body on the initial resting lengths, shape (N-1,), in cm."""

    def write(self, resting_lengths: np.ndarray) -> None:
        """Command resting lengths, shape (N-1,), in cm, held until the next write."""

    def update(self, dt: float) -> None:
        """Let `dt` seconds of the body pass (simulate them, or take what the robot sent)."""

    def read(self) -> BodyReading:
        """The sensed shear per segment and the body state as of the last update."""

    def set_alpha(self, mass: int, alpha: float) -> float:
        """Set the grip coefficient alpha of mass `mass` and return the previous one; ParameterError where it
        cannot be set."""

    def resume(self, position, velocity, resting_lengths, t: float) -> bool:
        """Go on from a body state (a respawned plant's: positions and velocities of the masses, the
        resting lengths held, its time); False where the body cannot be set (the robot's is where it
        is: its backend starts again at the next `start`)."""

    def rest(self) -> str:
        """Put the body in its safe state and say where it is: the robot's motors unwound to their
        rest angle (the segments at full length, no tension in the tendons); a simulated body
        holds still, its time passing only in `update`."""

    def link_stats(self) -> dict[str, int]:
        """Counters of the link to the hardware ({} for a simulation)."""

    def close(self) -> None:
        """Release the hardware (nothing for a simulation)."""


class SimulatedChain:
    """The simulated body. Arithmetic is that of the reference integrator on one run."""

    hardware_id = "simulated_chain"

    def __init__(self, params: chain.ChainParams, shear_source: str = "rear") -> None:
        chain.segment_shear(np.zeros(params.n_masses), shear_source)  # validates the name
        self.params = params
        self.shear_source = shear_source
        self.n_masses = params.n_masses
        self.kernel = compiled.OneChain(params.n_masses, params.m, params.k, params.c, params.dt, params.integrator)
        # numba loads the machine code at the first call (0.3-0.4 s): here, not in the first tick
        # (in real time that first tick was a 370 ms gap, 37 missed ticks)
        n = params.n_masses
        self.kernel.advance(np.zeros(n), np.zeros(n), np.ones(n - 1), np.zeros(n), 1)
        self.substeps_per_second = 1.0 / params.dt
        self.alpha = np.asarray(params.alpha, dtype=float)[None, :]
        self.state: chain.ChainState | None = None
        self.L = np.zeros((1, self.n_masses - 1))

    def start(self, resting_lengths) -> None:
        """Start the chain at rest on `resting_lengths` (N-1 finite values > 0, cm), tail mass at x = 0."""
        self.L = self._lengths(resting_lengths)
        self.state = chain.at_rest(self.L)

    def write(self, resting_lengths) -> None:
        """Hold `resting_lengths` (N-1 finite values > 0, cm) from the next update on."""
        self.L = self._lengths(resting_lengths)

    def update(self, dt: float) -> None:
        """Advance the chain by `dt` seconds with the resting lengths held; ParameterError unless `dt` is a
        whole number (>= 1) of physics steps."""
        steps = dt * self.substeps_per_second
        if abs(steps - round(steps)) > 1e-9 or round(steps) < 1:
            raise ParameterError("control_dt", dt, f"must be a whole multiple of the physics step {self.params.dt}")
        st = self._state()
        x, v = self.kernel.advance(st.x, st.v, self.L, self.alpha, round(steps))
        self.state = chain.ChainState(x=x, v=v, t=st.t + round(steps) * self.params.dt)

    def read(self) -> BodyReading:
        """The chain now: positions, velocities, mu (eq. 2.5), s = mu x' (eq. 2.4), the shear each segment
        senses (from `shear_source`), and the actual and resting lengths."""
        st = self._state()
        mu = chain.friction_coefficient(st.x, self.alpha)
        s = mu * st.v
        return BodyReading(
            t=st.t,
            segment_shear=chain.segment_shear(s, self.shear_source)[0],
            position=st.x[0], velocity=st.v[0], alpha=self.alpha[0].copy(),
            friction_coefficient=mu[0], friction_force=s[0],
            length=chain.lengths(st.x)[0], resting_length=self.L[0].copy(),
        )

    def set_alpha(self, mass: int, alpha: float) -> float:
        """Set alpha of mass `mass` (finite, >= 0; the step bound is checked again for it) and return the
        previous value."""
        check_grip(mass, alpha, self.n_masses)
        previous = float(self.alpha[0, mass])
        new = self.params.with_alpha(tuple(self.alpha[0, :mass]) + (alpha,) + tuple(self.alpha[0, mass + 1:]))
        self.params = new  # re-validates the step bound for the new grip
        self.alpha = self.alpha.copy()
        self.alpha[0, mass] = alpha
        return previous

    def resume(self, position, velocity, resting_lengths, t: float) -> bool:
        """The chain at `position`, `velocity` (N values each, cm and cm/s) and time `t`, holding
        `resting_lengths`: the state of eq. 2.1-2.5 is x and x' alone, so the run goes on as if
        never stopped."""
        x = np.asarray(position, dtype=float).reshape(1, -1)
        v = np.asarray(velocity, dtype=float).reshape(1, -1)
        if x.shape != (1, self.n_masses) or v.shape != x.shape or not (np.isfinite(x).all() and np.isfinite(v).all()):
            raise ParameterError("resume_state", (x.tolist(), v.tolist()),
                                 f"needs {self.n_masses} finite positions and velocities")
        self.L = self._lengths(resting_lengths)
        self.state = chain.ChainState(x=x, v=v, t=float(t))
        return True

    def rest(self) -> str:
        """Nothing moves: the simulated chain advances only in `update`."""
        return "the simulated chain holds still"

    def link_stats(self) -> dict[str, int]:
        """{}: a simulation has no link."""
        return {}

    def close(self) -> None:
        """Nothing to release."""
        pass

    def _state(self) -> chain.ChainState:
        if self.state is None:
            raise RuntimeError("backend not started: call start(resting_lengths) first")
        return self.state

    def _lengths(self, L) -> np.ndarray:
        arr = np.asarray(L, dtype=float).reshape(1, -1)
        if arr.shape[1] != self.n_masses - 1:
            raise ParameterError("resting_lengths", list(arr[0]), f"need {self.n_masses - 1} values")
        if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
            raise ParameterError("resting_lengths", list(arr[0]), "must be finite and > 0")
        return arr
