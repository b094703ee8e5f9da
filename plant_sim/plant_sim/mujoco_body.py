"""The body with weight (plant_sim.body) stepped by MuJoCo, behind the plant's backend interface.

Each physics step (`dt`):

1. the grip of every leg is set from the state: mu_i = alpha_i l~_i (eq. 2.5, l~ from the
   segments' current lengths) times the load share n_i / (M g) of the last step's normal
   contact force (1 when the body is held to the line), and applied as the damping of the
   module's forward joint, so that MuJoCo's integrator takes s_i = mu_i x'_i (eq. 2.4)
   inside its stages as the chain's does;
2. the bending moments of the body's rod (plant_sim.body) are applied to the modules'
   joints as generalized forces, held over the step;
3. MuJoCo steps the body (the tendons' rest lengths hold the last written L(theta)).

After the steps of an update, a body folded back on itself (a segment's front module not ahead
of its rear one) stops the run (BodyUnstable), as a body MuJoCo cannot integrate does.

`read` reports the chain's quantities (forward positions and velocities, mu, s, the lengths)
and the body's heights and pitches. MuJoCo is deterministic for a model, a build and a thread
count: the same writes give the same body bit for bit.
"""

from __future__ import annotations

import sys

import numpy as np

from . import chain
from .backend import BodyReading, check_grip
from .body import BodyParams, mjcf
from .errors import CaterpillarError, ParameterError


class BodyUnstable(CaterpillarError):
    """The physics engine lost the body (a non-finite or runaway acceleration): the run cannot go on."""


class MujocoBody:
    """The simulated body in MuJoCo (module docstring); the read/write cycle of plant_sim.backend."""

    hardware_id = "mujoco_body"

    def __init__(self, params: BodyParams, shear_source: str = "rear") -> None:
        import mujoco  # here: only a run on this body needs the engine

        # MuJoCo's own warnings go to stderr, not to a MUJOCO_LOG.TXT in the working directory
        mujoco.set_mju_user_warning(lambda text: print(f"mujoco: warning: {text}", file=sys.stderr, flush=True))
        chain.segment_shear(np.zeros(params.n_masses), shear_source)  # validates the name
        self._mj = mujoco
        self.params = params
        self.shear_source = shear_source
        self.n_masses = n = params.n_masses
        self.model = mujoco.MjModel.from_xml_string(mjcf(params))
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.line = params.held_to_line
        joint = lambda name: m.joint(name)  # noqa: E731
        self.qx = np.array([joint(f"x_{i}").qposadr[0] for i in range(n)])
        self.dx = np.array([joint(f"x_{i}").dofadr[0] for i in range(n)])
        if not self.line:
            self.qz = np.array([joint(f"z_{i}").qposadr[0] for i in range(n)])
            self.dz = np.array([joint(f"z_{i}").dofadr[0] for i in range(n)])
            geom_to_module = np.full(m.ngeom, -1)
            for i in range(n):
                geom_to_module[m.geom(f"module_{i}").id] = i
            self.geom_to_module = geom_to_module
        self.tendons = np.array([m.tendon(f"rts_{k}").id for k in range(n - 1)])
        self.substeps_per_second = 1.0 / params.dt
        self.alpha = np.asarray(params.alpha, dtype=float)[None, :]
        self.L = np.ones((1, n - 1))
        self.share = np.ones(n)
        self.rest_turn = np.zeros(max(n - 2, 0))
        self.started = False

    def start(self, resting_lengths) -> None:
        """Place the body at rest on `resting_lengths` (N-1 finite values > 0, cm): tail module at x = 0,
        every module on the ground (its centre `module_radius` above it), level."""
        L = self._lengths(resting_lengths)
        self._mj.mj_resetData(self.model, self.data)
        x = np.concatenate([[0.0], np.cumsum(L[0])])
        self.data.qpos[self.qx] = x
        if not self.line:
            self.data.qpos[self.qz] = self.params.module_radius
        self.L = L
        self._set_rest_lengths()
        self.share = np.ones(self.n_masses)
        self._mj.mj_forward(self.model, self.data)
        if not self.line:
            self.share = self._load_share()
        self.started = True

    def write(self, resting_lengths) -> None:
        """Hold `resting_lengths` (N-1 finite values > 0, cm) from the next update on."""
        self.L = self._lengths(resting_lengths)
        self._set_rest_lengths()

    def update(self, dt: float) -> None:
        """Advance the body by `dt` seconds; ParameterError unless `dt` is a whole number (>= 1) of
        physics steps."""
        steps = dt * self.substeps_per_second
        if abs(steps - round(steps)) > 1e-9 or round(steps) < 1:
            raise ParameterError("control_dt", dt, f"must be a whole multiple of the physics step {self.params.dt}")
        self._started()
        mj, model, data = self._mj, self.model, self.data
        for _ in range(round(steps)):
            t = data.time
            model.dof_damping[self.dx] = self._mu()
            if not self.line:
                fx, fz = self.bending_forces()
                data.qfrc_applied[self.dx] = fx
                data.qfrc_applied[self.dz] = fz
            mj.mj_step(model, data)
            if data.warning[mj.mjtWarning.mjWARN_BADQACC].number:
                # MuJoCo resets the state of a body it cannot integrate: never go on from that
                p = self.params
                raise BodyUnstable(
                    f"the MuJoCo body became unstable at t = {t:.3f} s (MuJoCo found a non-finite or huge "
                    f"acceleration and reset it): its forces outgrow what a physics step of dt = {p.dt:g} s "
                    f"integrates on modules of {p.module_mass:g} g (k = {p.k:g}, bending_stiffness = "
                    f"{p.bending_stiffness:g}, arch = {p.arch:g}); lower them, or dt")
            if not self.line:
                self.share = self._load_share()
        self._check_folded()  # once per update: a fold grows over many steps, and the check costs 0.5 % of a tick

    def read(self) -> BodyReading:
        """The body now: forward positions and velocities, mu and s of every leg, the shear each segment
        senses (from `shear_source`), the segments' lengths and resting lengths, heights and pitches."""
        self._started()
        d = self.data
        mu = self._mu()
        v = d.qvel[self.dx].copy()
        s = mu * v
        reading = BodyReading(
            t=float(d.time), segment_shear=chain.segment_shear(s[None, :], self.shear_source)[0],
            position=d.qpos[self.qx].copy(), velocity=v, alpha=self.alpha[0].copy(),
            friction_coefficient=mu, friction_force=s, length=self._segment_lengths(),
            resting_length=self.L[0].copy(), height=self.height() - self.params.module_radius, pitch=self.pitch())
        return reading

    def height(self) -> np.ndarray:
        """cm: every module's centre above the ground plane (the radius, held to the line)."""
        self._started()
        if self.line:
            return np.full(self.n_masses, self.params.module_radius)
        return self.data.qpos[self.qz].copy()

    def pitch(self) -> np.ndarray:
        """rad: every module's pitch, the mean slope of the centre line either side of it (positive:
        nose up; 0 held to the line)."""
        self._started()
        if self.line:
            return np.zeros(self.n_masses)
        q = self.data.qpos
        psi = np.arctan2(np.diff(q[self.qz]), np.diff(q[self.qx]))
        return np.concatenate([psi[:1], 0.5 * (psi[:-1] + psi[1:]), psi[-1:]])

    def set_alpha(self, mass: int, alpha: float) -> float:
        """Set alpha of mass `mass` (finite, >= 0) and return the previous value."""
        check_grip(mass, alpha, self.n_masses)
        previous = float(self.alpha[0, mass])
        self.alpha = self.alpha.copy()
        self.alpha[0, mass] = alpha
        return previous

    def resume(self, position, velocity, resting_lengths, t: float) -> bool:
        """False: a body state holds no vertical motion or contacts to go on from (the settings refuse it)."""
        return False

    def rest(self) -> str:
        """Nothing moves: the body's time passes only in `update`."""
        return "the simulated body holds still"

    def link_stats(self) -> dict[str, int]:
        """{}: a simulation has no link."""
        return {}

    def close(self) -> None:
        """Nothing to release."""

    # ------------------------------------------------------------------ internals
    def _started(self) -> None:
        if not self.started:
            raise RuntimeError("backend not started: call start(resting_lengths) first")

    def _set_rest_lengths(self) -> None:
        # a tendon's spring rest length is a dead band [low, high]; a point band is a linear spring
        self.model.tendon_lengthspring[self.tendons, 0] = self.L[0]
        self.model.tendon_lengthspring[self.tendons, 1] = self.L[0]
        u = (self.params.L_bar - self.L[0]) / self.params.L_bar  # each segment's contraction
        self.rest_turn = -self.params.arch * 0.5 * (u[:-1] + u[1:])

    def bending_forces(self) -> tuple[np.ndarray, np.ndarray]:
        """The generalized forces on the x and z joints of the rod's energy B/2 sum (beta - beta0)^2 and
        dissipation D/2 sum beta'^2, beta_j = psi_j - psi_{j-1} the turn at inner module j."""
        p, d = self.params, self.data
        q, v = d.qpos, d.qvel
        dx, dz = np.diff(q[self.qx]), np.diff(q[self.qz])
        dvx, dvz = np.diff(v[self.dx]), np.diff(v[self.dz])
        l2 = dx * dx + dz * dz
        psi = np.arctan2(dz, dx)
        psi_rate = (dx * dvz - dz * dvx) / l2
        turn = np.mod(np.diff(psi) + np.pi, 2.0 * np.pi) - np.pi  # in [-pi, pi): a segment that folds back
        torque = p.bending_stiffness * (turn - self.rest_turn) + p.bending_damping * np.diff(psi_rate)
        # dE/dpsi_k: the turn at module k (after segment k-1) counts +psi_k, the one at module k+1 -psi_k
        g = np.zeros_like(psi)
        g[1:] += torque
        g[:-1] -= torque
        jx, jz = -dz / l2, dx / l2  # d psi_k / d (x, z) of module k+1; module k's are the negatives
        fx, fz = np.zeros(self.n_masses), np.zeros(self.n_masses)
        fx[1:] -= g * jx
        fx[:-1] += g * jx
        fz[1:] -= g * jz
        fz[:-1] += g * jz
        return fx, fz

    def _check_folded(self) -> None:
        """BodyUnstable once a segment's front module is no longer ahead of its rear one: the body has
        folded back on itself, which no part of the model describes (eq. 2.5's lengths, the rod's
        turns, the legs' grip), so nothing after it would mean anything."""
        q = self.data.qpos[self.qx]
        dx = q[1:] - q[:-1]
        if (dx > 0).all():
            return
        k = int(np.argmin(dx))
        p = self.params
        zeta = p.c / (2.0 * np.sqrt(p.k * p.module_mass))
        raise BodyUnstable(
            f"the MuJoCo body folded at t = {self.data.time:.3f} s: segment {k}'s front module is {-dx[k]:.3g} cm "
            "behind its rear one, and nothing in the model describes a body folded back on itself. A light body "
            f"folds under a strong arch (arch = {p.arch:g}, bending_stiffness = {p.bending_stiffness:g}: lower them); "
            f"heavy modules fold when their spring and damper (k = {p.k:g}, c = {p.c:g}) are underdamped (damping "
            f"ratio c / (2 sqrt(k m)) = {zeta:.3f} at {p.module_mass:g} g a module: lower motor_mass or raise c)")

    def _segment_lengths(self) -> np.ndarray:
        """The centres' distances, from the joints' positions (current, not the last step's)."""
        q = self.data.qpos
        dx = np.diff(q[self.qx])
        if self.line:
            return dx
        return np.hypot(dx, np.diff(q[self.qz]))

    def _mu(self) -> np.ndarray:
        """mu_i = alpha_i l~_i (eq. 2.5) times the load share; a module without legs drags its belly
        (belly_grip in alpha's place)."""
        a = self.alpha[0]
        if self.params.belly_grip and not self.line:
            a = np.where(a > 0, a, self.params.belly_grip)
        return a * chain.mean_adjacent_length(self._segment_lengths()) * self.share

    def _load_share(self) -> np.ndarray:
        """n_i / (M g cos slope): each module's normal contact force over its weight on the ground."""
        d = self.data
        n = np.zeros(self.n_masses)
        ncon = d.ncon
        if ncon:
            con = d.contact
            row = con.efc_address[:ncon]
            on = row >= 0  # a contact with no constraint row carries nothing
            module = np.maximum(self.geom_to_module[con.geom1[:ncon]], self.geom_to_module[con.geom2[:ncon]])
            np.add.at(n, module[on], d.efc_force[row[on]])
        return n / self.params.reference_load

    def _lengths(self, L) -> np.ndarray:
        arr = np.asarray(L, dtype=float).reshape(1, -1)
        if arr.shape[1] != self.n_masses - 1:
            raise ParameterError("resting_lengths", list(arr[0]), f"need {self.n_masses - 1} values")
        if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
            raise ParameterError("resting_lengths", list(arr[0]), "must be finite and > 0")
        return arr
