"""The caterpillar as a body with weight: its parameters and its MuJoCo model, generated per run.

The chain of plant_sim.chain puts point masses on a line. This body keeps its
masses, springs and grip law and gives them a place in the sagittal plane
(forward x, up z) under gravity, on a ground that may slope or step:

- module i (mass i of eq. 2.1) is a sphere of radius `module_radius` and mass
  m + motor_mass that slides forward and up (two joints);
- RTS k is a spatial tendon between the centres of modules k and k+1 with the
  stiffness k and damping c of eq. 2.3 and the rest length L(theta_k) of
  eq. 2.2, set by the segment's oscillator;
- the body resists bending at every inner module j by a discrete elastic rod:
  E = B/2 sum_j (beta_j - beta0_j)^2, with beta_j the turn of the centre line at
  module j (positive upward) and B `bending_stiffness`, and damps it by
  `bending_damping` times beta_j'; the rest turn beta0_j = -arch (u_{j-1} + u_j) / 2
  arches the body over a contracted segment (u_k = (L-bar - L_k) / L-bar), as the
  robot's arcs lift its prolegs when a segment contracts (section 3): `arch` = 0
  gives a body that cannot lift itself;
- each module touches the ground at the bottom of its sphere (a frictionless
  contact that carries its weight), and its leg grips by eq. 2.4-2.5 scaled by
  the load it carries: s_i = alpha_i l~_i x'_i n_i / (M g), n_i the normal
  contact force and M = m + motor_mass the module's mass. A module resting on
  flat ground grips exactly as eq. 2.4 says whatever its weight, so weight
  changes the gait only through what it does to the body's shape: a lifted leg
  grips not at all, a leg that carries a lifted neighbour's weight more. The grip acts along the ground (x). A module without legs
  (alpha_i = 0) drags its belly with `belly_grip` in alpha's place while it
  touches the ground (the robot's taped prolegs are smooth, not frictionless);
- the shear a segment senses is that tangential force of its leg (the rear one
  by default, as eq. 2.7 reads it): what the robot senses by its deformation.

A slope of `slope` degrees tilts gravity in the body's plane (x stays along the
ground, positive uphill); a step of `step_height` cm raises the ground from
x = `step_at` on. With `held_to_line` the body is held to the line for
validation: only the forward joints remain, the load share is 1, and the model
is the chain of eq. 2.1-2.5 integrated by MuJoCo.

Units are the paper's (g, cm, s): gravity is 981 cm s^-2. Pure Python (the MJCF
is text); plant_sim.mujoco_body steps it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .chain import INTEGRATORS
from .errors import ParameterError

GRAVITY = 981.0  # cm s^-2
# MuJoCo's soft contact, on the modules and the ground alike (MuJoCo mixes the two): time constant 2 ms (its
# least at a 1-ms step), critically damped; MuJoCo's default (20 ms) let a module sink 0.02 cm into the ground,
# a fifth of its radius
CONTACT_SOLREF = "0.002 1"
# MuJoCo's integrator for each of the chain's: RK4 is RK4; MuJoCo's Euler is semi-implicit in velocity
_INTEGRATOR = {"rk4": "RK4", "semi_implicit_euler": "Euler"}
# the body's own parameters that are numbers (the plant node's parameters of the same names)
FLOAT_PARAMETERS = ("motor_mass", "module_radius", "bending_stiffness", "bending_damping", "arch", "belly_grip",
                    "gravity", "slope", "step_height", "step_at")
STEP_LENGTH = 1000.0  # cm: how far the raised ground of a step reaches


@dataclass(frozen=True)
class BodyParams:
    """The body in the physics engine: the chain's parameters (eq. 2.1-2.5) and what weight and a
    place in the plane add (the module docstring)."""

    alpha: tuple[float, ...]  # grip coefficient per mass (eq. 2.5), length N
    m: float = 0.3  # g: a module's mass of eq. 2.1 (without its motor)
    k: float = 100.0  # RTS stiffness (g cm s^-2 per cm), eq. 2.3
    c: float = 1.0  # RTS damping (g s^-1), eq. 2.3
    L_bar: float = 0.5  # cm: the longest resting length (eq. 2.2), the arch's reference
    dt: float = 1e-3  # physics step (s)
    integrator: str = "rk4"
    held_to_line: bool = False  # True: forward joints only, no weight on the legs (the chain, for validation)
    motor_mass: float = 0.0  # g added to every module (the robot's motor modules)
    module_radius: float = 0.1  # cm: a module's radius (its centre's height over the ground at rest)
    bending_stiffness: float = 10.0  # B, g cm^2 s^-2 per rad of turn at a module
    bending_damping: float = 0.1  # g cm^2 s^-1 per rad/s
    arch: float = 0.0  # rad of rest turn per unit of contraction (0: the body cannot lift itself)
    belly_grip: float = 0.0  # alpha of a module without legs (alpha_i = 0) while it touches the ground
    gravity: float = GRAVITY  # cm s^-2
    slope: float = 0.0  # degrees, positive uphill (forward is up)
    step_height: float = 0.0  # cm: the ground rises by this much ...
    step_at: float = 10.0  # cm: ... from this x on

    def __post_init__(self) -> None:
        object.__setattr__(self, "alpha", tuple(float(a) for a in self.alpha))
        if len(self.alpha) < 2:
            raise ParameterError("alpha", self.alpha, f"the body needs N >= 2 masses, got N = {len(self.alpha)}")
        for i, a in enumerate(self.alpha):
            if not math.isfinite(a) or a < 0:
                raise ParameterError(f"alpha[{i}]", a, "a grip coefficient must be finite and >= 0")
        for name in ("m", "k", "L_bar", "dt", "module_radius"):
            _check(name, getattr(self, name), positive=True)
        for name in ("c", "motor_mass", "bending_stiffness", "bending_damping", "arch", "belly_grip", "gravity",
                     "step_height"):
            _check(name, getattr(self, name), positive=False)
        if not (isinstance(self.slope, (int, float)) and math.isfinite(self.slope) and abs(self.slope) < 90):
            raise ParameterError("slope", self.slope, "must be an angle in degrees between -90 and 90")
        if not (isinstance(self.step_at, (int, float)) and math.isfinite(self.step_at)):
            raise ParameterError("step_at", self.step_at, "must be a finite position (cm)")
        if self.integrator not in INTEGRATORS:
            raise ParameterError("integrator", self.integrator, f"choose one of {', '.join(INTEGRATORS)}")
        if not isinstance(self.held_to_line, bool):
            raise ParameterError("held_to_line", self.held_to_line, "must be true or false")

    @property
    def n_masses(self) -> int:
        """N, the number of modules."""
        return len(self.alpha)

    @property
    def module_mass(self) -> float:
        """g: the mass of a module, m + motor_mass."""
        return self.m + self.motor_mass

    @property
    def reference_load(self) -> float:
        """The normal load (g cm s^-2) at which a leg grips as eq. 2.4 says: its module's weight on the
        ground, (m + motor_mass) g cos(slope)."""
        return self.module_mass * self.gravity * math.cos(math.radians(self.slope))


def _check(name: str, value: float, positive: bool) -> None:
    if not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
            and (value > 0 if positive else value >= 0)):
        raise ParameterError(name, value, "must be a finite number " + ("> 0" if positive else ">= 0"))


def mjcf(p: BodyParams) -> str:
    """The MuJoCo model (MJCF) of the body `p` describes: modules, joints, tendons, ground.

    Every module's body frame sits at the world origin, so its joints' positions are its world
    coordinates (x along the ground, z up from it); the backend places the modules when the run
    starts."""
    n = p.n_masses
    line = p.held_to_line
    tilt = math.radians(p.slope)
    gx, gz = -p.gravity * math.sin(tilt), -p.gravity * math.cos(tilt)
    ground = f'condim="1" contype="0" conaffinity="1" solref="{CONTACT_SOLREF}"'
    # the rod's bending forces are computed from each step's start and held over it: semi-implicit Euler
    # (MuJoCo's Euler) keeps that stable where RK4 would hold them over its four stages and let them grow
    integrator = _INTEGRATOR[p.integrator] if line else "Euler"
    out = [
        '<mujoco model="caterpillar">',
        f'  <option timestep="{p.dt!r}" integrator="{integrator}" gravity="{gx!r} 0 {gz!r}"/>',
        "  <worldbody>",
        # contype/conaffinity: modules touch the ground, never each other
        f'    <geom name="ground" type="plane" size="0 0 1" {ground}/>',
    ]
    if p.step_height > 0:
        half = STEP_LENGTH / 2
        out.append(f'    <geom name="step" type="box" pos="{p.step_at + half!r} 0 {p.step_height / 2!r}" '
                   f'size="{half!r} 1 {p.step_height / 2!r}" {ground}/>')
    r = p.module_radius
    contact = 'contype="0" conaffinity="0"' if line else f'contype="1" conaffinity="0" condim="1" solref="{CONTACT_SOLREF}"'
    for i in range(n):
        out.append(f'    <body name="module_{i}">')
        out.append(f'      <joint name="x_{i}" type="slide" axis="1 0 0"/>')
        if not line:
            out.append(f'      <joint name="z_{i}" type="slide" axis="0 0 1"/>')
        out.append(f'      <geom name="module_{i}" type="sphere" size="{r!r}" mass="{p.module_mass!r}" {contact}/>')
        out.append(f'      <site name="centre_{i}"/>')
        out.append("    </body>")
    out.append("  </worldbody>")
    out.append("  <tendon>")
    for k in range(n - 1):
        out.append(f'    <spatial name="rts_{k}" stiffness="{p.k!r}" damping="{p.c!r}" springlength="{1.0!r}">')
        out.append(f'      <site site="centre_{k}"/><site site="centre_{k + 1}"/>')
        out.append("    </spatial>")
    out.append("  </tendon>")
    out.append("</mujoco>")
    return "\n".join(out) + "\n"
