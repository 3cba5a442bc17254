"""Generic MuJoCo adapter of the :class:`~hybrid_deepc.plants.base.Plant` protocol.

The adapter is robot-agnostic: it is configured with an MJCF model (or a
compiled ``mujoco.MjModel``) and :class:`MujocoBindings`, the names of the
elements it drives and reads. One :meth:`MujocoPlant.step` holds the thrust
command for one control period ``dt`` and advances ``dt / timestep`` MuJoCo
steps. After every control period the derived quantities are recomputed at
the new state (``mj_forward``), so :meth:`MujocoPlant.observe` and
:meth:`MujocoPlant.ground_truth` describe the state at ``time`` with the last
command still applied (zero-order hold).

What a robot could measure (a :class:`Measurement` of the channels
:data:`~hybrid_deepc.plants.base.VERTICAL_CHANNELS`: body height and velocity,
a contact switch from a touch sensor, the leg compression, an accelerometer,
optionally a range sensor) is kept apart from simulator-only ground truth (:class:`GroundTruth`: the
foot contact force from ``mj_contactForce``, the force the leg exerts on the
body, the terrain deflection).

Sign conventions (world z up): ``contact_force`` is the vertical force the
terrain exerts on the foot (>= 0 when pressing); ``leg_force`` is the vertical
force the leg exerts on the body (> 0 pushes the body up); the terrain
deflection is positive when the surface is pushed down.

The leg force is read from the leg's slide joint: along a slide joint the
parent and child bodies exchange exactly the joint's own generalized forces
(spring and damper ``qfrc_passive``, actuator, and joint-limit constraint
force), so the force on the parent body is their negative along the joint
axis. This holds for any terrain, including flex contacts (which MuJoCo's
``cfrc_int`` / ``cfrc_ext`` do not account for).

Passive force laws: MuJoCo's joint springs are linear. A force that is a
nonlinear function of a joint's own position and velocity (a gas spring, a
progressive bump stop) is given as a :data:`PassiveForceLaw` per joint name:
before every MuJoCo step the adapter writes ``law(qpos, qvel)`` into that
joint's ``qfrc_applied`` entry, so the force is evaluated at the state the
step starts from, like MuJoCo's own explicit joint springs under the
semi-implicit ``Euler`` integrator. With a law present the adapter steps one
MuJoCo step at a time; without one it advances the whole control period in
one ``mj_step(nstep=...)`` call. ``qfrc_applied`` of the other joints is left
alone.

Divergence: MuJoCo's automatic reset on bad accelerations is disabled. After
every control period the adapter checks MuJoCo's warning counters and the
finiteness of ``qpos``, ``qvel`` and ``qacc``; on a problem it raises
:class:`SimulationDiverged` (naming the warning or joint, and the time) and
refuses further steps until :meth:`MujocoPlant.reset`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from hybrid_deepc.extras import requires_extra
from hybrid_deepc.plants.base import (
    UPRIGHT,
    ClosedOnExit,
    GroundTruth,
    Measurement,
    PlantError,
    Reading,
    SimulationDiverged,
    initial_state,
)

with requires_extra("mujoco", "MujocoPlant"):
    import mujoco

#: MuJoCo warnings that mean the simulation can no longer be trusted.
DIVERGENCE_WARNINGS = (
    mujoco.mjtWarning.mjWARN_INERTIA,
    mujoco.mjtWarning.mjWARN_CONTACTFULL,
    mujoco.mjtWarning.mjWARN_CNSTRFULL,
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADCTRL,
)


#: (qpos, qvel) widths of the joint types wider than one; slide and hinge joints are (1, 1).
_JOINT_WIDTHS = {int(mujoco.mjtJoint.mjJNT_FREE): (7, 6), int(mujoco.mjtJoint.mjJNT_BALL): (4, 3)}


#: A passive force law of one joint: its generalized force (N along a slide
#: joint, N m about a hinge) from its position (m or rad) and velocity (m/s or rad/s).
PassiveForceLaw = Callable[[float, float], float]


@dataclass(frozen=True)
class MujocoBindings:
    """Names of the model elements the adapter drives and reads.

    Attributes
    ----------
    body : str
        Body whose centre of mass is the robot's height ``z`` and velocity ``zdot``.
    body_joint : str
        Vertical slide joint (axis world +z) that sets the body height at reset.
    thrust_actuator : str
        Actuator that receives the thrust command (N).
    accelerometer : str
        Accelerometer sensor on the body (its reading is rotated to the world frame).
    touch_sensor : str, optional
        Touch sensor of the foot, the contact switch; without it ``contact`` is False.
    foot_geom : str, optional
        Geom whose contacts are the foot contacts (ground-truth contact force).
    leg_joint : str, optional
        Slide joint between ``body`` (parent) and the leg (child) whose position
        is the leg compression (m, > 0 compressed) and whose internal force is
        the leg force; without it both are 0.
    terrain_body : str, optional
        Body whose drop below its rest height (at ``qpos0``) is the terrain deflection.
    range_sensor : str, optional
        MuJoCo ``rangefinder`` sensor on a site; its reading is the channel ``"range_m"``
        (m; NaN when the ray hits nothing, which MuJoCo reports as -1). The ray
        runs along the site's +z axis (``zaxis="0 0 -1"`` looks down), ignores the
        geoms of the site's own body but not those of its child bodies, and
        intersects geoms only (not flex elements).
    ground_height : float
        World height of the nominal ground (m); ``z`` is measured from it.
    contact_threshold : float
        Touch reading (N) above which the contact switch reports contact.
    """

    body: str
    body_joint: str
    thrust_actuator: str
    accelerometer: str
    touch_sensor: str | None = None
    foot_geom: str | None = None
    leg_joint: str | None = None
    terrain_body: str | None = None
    range_sensor: str | None = None
    ground_height: float = 0.0
    contact_threshold: float = 1e-3


@dataclass(frozen=True)
class MeasurementNoise:
    """Sensor imperfections of the measurements (all 0 = ideal sensors).

    Every draw comes from the plant's generator, seeded by
    :meth:`MujocoPlant.reset`: the same seed gives the same noise, bias path
    and dropouts. The Gaussian draws of the white noise are the same with or
    without a bias walk or dropouts (those draw after them).

    Attributes
    ----------
    position : float
        Standard deviation of zero-mean white noise on the measured height ``z`` (m).
    velocity : float
        Standard deviation of white noise on the measured velocity ``zdot`` (m/s).
    acceleration : float
        Standard deviation of white noise on the accelerometer reading ``accel_z`` (m/s^2).
    accel_bias : float
        Accelerometer bias at reset (m/s^2), added to ``accel_z``.
    accel_bias_walk : float
        Random-walk density of the accelerometer bias (m/s^2 per sqrt(s)): over
        each control period ``dt`` the bias changes by a Gaussian step of
        standard deviation ``accel_bias_walk * sqrt(dt)``.
    dropout : float
        Probability, independently per step and per channel (``z``, ``zdot``,
        ``accel_z``), that a reading is lost and reported as NaN, in [0, 1).
        Consumers must handle NaN (an estimator skips it); the PD controller
        does not.
    """

    position: float = 0.0
    velocity: float = 0.0
    acceleration: float = 0.0
    accel_bias: float = 0.0
    accel_bias_walk: float = 0.0
    dropout: float = 0.0

    def __post_init__(self) -> None:
        for name in ("position", "velocity", "acceleration", "accel_bias_walk"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise PlantError(f"noise {name} must be a finite number >= 0, got {value}")
        if not np.isfinite(self.accel_bias):
            raise PlantError(f"noise accel_bias must be finite, got {self.accel_bias}")
        if not 0 <= self.dropout < 1:
            raise PlantError(f"noise dropout must be a probability in [0, 1), got {self.dropout}")


def control_substeps(dt: float, timestep: float) -> int:
    """Number of simulator steps per control period, checking that ``timestep`` divides ``dt``.

    Parameters
    ----------
    dt : float
        Control period (s).
    timestep : float
        Simulator time step (s).

    Returns
    -------
    int

    Raises
    ------
    PlantError
        If ``dt`` is not a positive integer multiple of ``timestep``.
    """
    if not (np.isfinite(dt) and dt > 0):
        raise PlantError(f"control period dt must be a positive number of seconds, got {dt}")
    substeps = round(dt / timestep)
    if substeps < 1 or abs(substeps * timestep - dt) > 1e-9 * dt:
        raise PlantError(
            f"control period dt = {dt} s is not an integer multiple of the MuJoCo timestep "
            f"{timestep} s"
        )
    return substeps


class MujocoPlant(ClosedOnExit):
    """A MuJoCo model driven at a fixed control period; implements ``Plant``.

    Parameters
    ----------
    model : mujoco.MjModel or str
        Compiled model or MJCF XML text.
    bindings : MujocoBindings
        Names of the elements to drive and read.
    dt : float
        Control period (s); must be an integer multiple of the model timestep.
    noise : MeasurementNoise, optional
        Measurement noise, accelerometer bias and dropouts (default: none).
        Drawn from the generator seeded by :meth:`reset`.
    passive_forces : mapping of str to PassiveForceLaw, optional
        Per joint name (a slide or hinge joint), a force law applied through
        ``qfrc_applied`` before every MuJoCo step (see the module docstring).

    Raises
    ------
    PlantError
        If the XML does not compile, a bound element or a joint of
        ``passive_forces`` is missing or has the wrong type, or ``dt`` does
        not fit the timestep.
    """

    def __init__(
        self,
        model: mujoco.MjModel | str,
        bindings: MujocoBindings,
        dt: float,
        noise: MeasurementNoise | None = None,
        passive_forces: Mapping[str, PassiveForceLaw] | None = None,
    ) -> None:
        if isinstance(model, str):
            try:
                model = mujoco.MjModel.from_xml_string(model)
            except ValueError as error:
                raise PlantError(f"MJCF model does not compile: {error}") from error
        self.model = model
        self.model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET
        self.data = mujoco.MjData(model)
        self.bindings = bindings
        self.dt = float(dt)
        self.substeps = control_substeps(self.dt, model.opt.timestep)
        self.noise = noise or MeasurementNoise()
        self._resolve(bindings)
        self._passive = self._resolve_passive(passive_forces or {})
        self._rng = np.random.default_rng()
        self._bias = self.noise.accel_bias
        self._closed = False
        self._diverged: str | None = None
        self.reset()

    # -- set-up ---------------------------------------------------------------------------

    def _id(self, kind: mujoco.mjtObj, name: str | None, what: str) -> int:
        if name is None:
            return -1
        index = mujoco.mj_name2id(self.model, kind, name)
        if index < 0:
            raise PlantError(f"{what} '{name}' is not in the MuJoCo model")
        return index

    def _resolve(self, b: MujocoBindings) -> None:
        obj = mujoco.mjtObj
        model = self.model
        self._body = self._id(obj.mjOBJ_BODY, b.body, "body")
        self._body_joint = self._id(obj.mjOBJ_JOINT, b.body_joint, "body joint")
        self._actuator = self._id(obj.mjOBJ_ACTUATOR, b.thrust_actuator, "thrust actuator")
        self._accel = self._id(obj.mjOBJ_SENSOR, b.accelerometer, "accelerometer")
        self._touch = self._id(obj.mjOBJ_SENSOR, b.touch_sensor, "touch sensor")
        self._foot = self._id(obj.mjOBJ_GEOM, b.foot_geom, "foot geom")
        self._leg_joint = self._id(obj.mjOBJ_JOINT, b.leg_joint, "leg joint")
        self._terrain = self._id(obj.mjOBJ_BODY, b.terrain_body, "terrain body")
        self._range = self._id(obj.mjOBJ_SENSOR, b.range_sensor, "range sensor")
        slide = mujoco.mjtJoint.mjJNT_SLIDE
        for joint, what in ((self._body_joint, "body joint"), (self._leg_joint, "leg joint")):
            if joint >= 0 and model.jnt_type[joint] != slide:
                raise PlantError(f"{what} '{model.joint(joint).name}' must be a slide joint")
        if not np.allclose(model.jnt_axis[self._body_joint], (0.0, 0.0, 1.0)):
            raise PlantError(f"body joint '{b.body_joint}' must slide along +z")
        if model.sensor_type[self._accel] != mujoco.mjtSensor.mjSENS_ACCELEROMETER:
            raise PlantError(f"sensor '{b.accelerometer}' is not an accelerometer")
        if self._touch >= 0 and model.sensor_type[self._touch] != mujoco.mjtSensor.mjSENS_TOUCH:
            raise PlantError(f"sensor '{b.touch_sensor}' is not a touch sensor")
        rangefinder = mujoco.mjtSensor.mjSENS_RANGEFINDER
        if self._range >= 0 and model.sensor_type[self._range] != rangefinder:
            raise PlantError(f"sensor '{b.range_sensor}' is not a rangefinder")
        if self._leg_joint >= 0:
            if model.body_parentid[model.jnt_bodyid[self._leg_joint]] != self._body:
                raise PlantError(
                    f"leg joint '{b.leg_joint}' must join body '{b.body}' to its child"
                )
            self._leg_dof = int(model.jnt_dofadr[self._leg_joint])

    def _resolve_passive(
        self, laws: Mapping[str, PassiveForceLaw]
    ) -> list[tuple[str, int, int, PassiveForceLaw]]:
        """(name, qpos address, dof address, law) of each passive force law."""
        resolved = []
        one_dof = {int(mujoco.mjtJoint.mjJNT_SLIDE), int(mujoco.mjtJoint.mjJNT_HINGE)}
        for name, law in laws.items():
            joint = self._id(mujoco.mjtObj.mjOBJ_JOINT, name, "passive-force joint")
            if int(self.model.jnt_type[joint]) not in one_dof:
                raise PlantError(f"passive-force joint '{name}' must be a slide or hinge joint")
            qpos, dof = int(self.model.jnt_qposadr[joint]), int(self.model.jnt_dofadr[joint])
            resolved.append((name, qpos, dof, law))
        return resolved

    def _apply_passive_forces(self) -> None:
        """Write every law's force at the current state into ``qfrc_applied``."""
        data = self.data
        for name, qpos, dof, law in self._passive:
            force = float(law(float(data.qpos[qpos]), float(data.qvel[dof])))
            if not np.isfinite(force):
                self._diverged = f"non-finite passive force of joint '{name}'"
                raise SimulationDiverged(
                    f"MuJoCo simulation diverged at t = {data.time:.4f} s: {self._diverged}"
                )
            data.qfrc_applied[dof] = force

    # -- Plant protocol -------------------------------------------------------------------

    def reset(
        self, initial: Mapping[str, float] | None = None, seed: int | None = None
    ) -> Measurement:
        """Reset to ``qpos0`` at rest, the body's centre of mass ``initial["z"]`` above the ground.

        Parameters
        ----------
        initial : Mapping of str to float, optional
            ``{"z": height}``: the initial body height above the nominal ground
            (m); default: as in the model.
        seed : int, optional
            Seed of the measurement-noise generator (white noise, bias walk, dropouts).

        Returns
        -------
        Measurement
        """
        self._check_open()
        model, data = self.model, self.data
        mujoco.mj_resetData(model, data)
        mujoco.mj_forward(model, data)
        z0 = initial_state(initial, ("z",), "MujocoPlant").get("z")
        if z0 is not None:
            height = data.xipos[self._body, 2] - self.bindings.ground_height
            data.qpos[model.jnt_qposadr[self._body_joint]] += z0 - height
        self._terrain_rest = data.xpos[self._terrain, 2] if self._terrain >= 0 else 0.0
        self._rng = np.random.default_rng(seed)
        self._bias = self.noise.accel_bias
        self._warnings = self._warning_counts()
        self._diverged = None
        if self._passive:
            self._apply_passive_forces()
        self._refresh(elapsed=0.0)
        return self._measurement

    def step(self, u: float) -> None:
        """Hold the thrust ``u`` (N) for one control period.

        The actuator's control range, if limited in the model, clamps ``u``.

        Raises
        ------
        PlantError
            If ``u`` is not finite or the plant is closed or has diverged.
        SimulationDiverged
            If the simulation became invalid during this period.
        """
        self._check_open()
        if self._diverged is not None:
            raise PlantError(f"the simulation diverged ({self._diverged}); call reset() first")
        u = float(u)
        if not np.isfinite(u):
            raise PlantError(f"thrust command must be finite, got {u}")
        self.data.ctrl[self._actuator] = u
        if self._passive:
            for _ in range(self.substeps):
                self._apply_passive_forces()
                mujoco.mj_step(self.model, self.data)
        else:
            mujoco.mj_step(self.model, self.data, nstep=self.substeps)
        self._check_divergence()
        self._refresh(elapsed=self.dt)

    def continue_from(self, source: MujocoPlant, joints: Sequence[str]) -> None:
        """Take over the run of another plant: a model swapped at a safe point.

        The simulation time, the positions and velocities of ``joints`` (by
        name; each must have the same type in both models), the thrust
        command, the noise generator, the accelerometer bias and the last
        noise draw are copied from ``source``; every other joint stays where
        :meth:`reset` left it (``qpos0``, at rest). The readings are then
        recomputed at the carried-over state with ``source``'s last noise
        draw, so :meth:`observe` differs from ``source``'s only by what the
        other joints change (a terrain at rest instead of a moving one), and
        the next :meth:`step` draws the noise ``source`` would have drawn.
        The terrain deflection is measured from this model's rest (as after
        :meth:`reset`).

        Parameters
        ----------
        source : MujocoPlant
            The plant whose run continues here (left untouched).
        joints : sequence of str
            The joints whose state is carried over (the robot's).

        Raises
        ------
        PlantError
            If either plant is closed, ``source`` has diverged, or a joint is
            missing from either model or differs in type.
        """
        self._check_open()
        source._check_open()
        if source._diverged is not None:
            raise PlantError(f"cannot continue a diverged simulation ({source._diverged})")
        mujoco.mj_resetData(self.model, self.data)
        for name in joints:
            mine = self._id(mujoco.mjtObj.mjOBJ_JOINT, name, "carried-over joint")
            theirs = source._id(mujoco.mjtObj.mjOBJ_JOINT, name, "carried-over joint")
            kind = int(self.model.jnt_type[mine])
            if kind != int(source.model.jnt_type[theirs]):
                raise PlantError(f"carried-over joint '{name}' differs in type between the models")
            nq, nv = _JOINT_WIDTHS.get(kind, (1, 1))
            q, v = int(self.model.jnt_qposadr[mine]), int(self.model.jnt_dofadr[mine])
            sq, sv = int(source.model.jnt_qposadr[theirs]), int(source.model.jnt_dofadr[theirs])
            self.data.qpos[q : q + nq] = source.data.qpos[sq : sq + nq]
            self.data.qvel[v : v + nv] = source.data.qvel[sv : sv + nv]
        self.data.time = source.data.time
        self.data.ctrl[self._actuator] = source.data.ctrl[source._actuator]
        mujoco.mj_forward(self.model, self.data)
        self._rng, self._bias = source._rng, source._bias
        self._warnings = self._warning_counts()
        self._diverged = None
        if self._passive:
            self._apply_passive_forces()
        self._refresh(elapsed=0.0, draws=source._draws)

    def observe(self) -> Measurement:
        """The measurement at the current time (noise drawn once per step)."""
        self._check_open()
        return self._measurement

    def ground_truth(self) -> GroundTruth:
        """Simulator-only quantities at the current time."""
        self._check_open()
        return self._truth

    def close(self) -> None:
        """Mark the plant closed (idempotent); further calls raise :class:`PlantError`."""
        self._closed = True

    @property
    def time(self) -> float:
        """Simulation time (s)."""
        return float(self.data.time)

    # -- internals ------------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._closed:
            raise PlantError("the plant is closed")

    def _warning_counts(self) -> list[int]:
        return [int(self.data.warning[w].number) for w in DIVERGENCE_WARNINGS]

    def _check_divergence(self) -> None:
        data = self.data
        counts = self._warning_counts()
        problem = None
        for warning, before, now in zip(DIVERGENCE_WARNINGS, self._warnings, counts, strict=True):
            if now > before:
                info = int(data.warning[warning].lastinfo)
                problem = f"MuJoCo warning {warning.name} (info {info})"
                break
        if problem is None:
            for name, values in (("qpos", data.qpos), ("qvel", data.qvel), ("qacc", data.qacc)):
                bad = np.flatnonzero(~np.isfinite(values))
                if bad.size:
                    problem = f"non-finite {name}[{bad[0]}]"
                    break
        if problem is not None:
            self._diverged = problem
            raise SimulationDiverged(
                f"MuJoCo simulation diverged at t = {data.time:.4f} s: {problem}; "
                f"reduce the timestep or stiffen less (timestep {self.model.opt.timestep} s)"
            )

    def _draw_noise(self, elapsed: float) -> tuple[np.ndarray, np.ndarray]:
        """One step's noise: the offsets of ``(z, zdot, accel_z)`` and which readings are lost.

        ``elapsed`` (s) is the time since the last draw, over which the
        accelerometer bias walks.
        """
        noise, rng = self.noise, self._rng
        offsets = rng.standard_normal(3) * (noise.position, noise.velocity, noise.acceleration)
        if noise.accel_bias_walk > 0 and elapsed > 0:
            self._bias += noise.accel_bias_walk * np.sqrt(elapsed) * rng.standard_normal()
        lost = rng.random(3) < noise.dropout if noise.dropout > 0 else np.zeros(3, dtype=bool)
        return offsets, lost

    def _refresh(self, elapsed: float, draws: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """Recompute derived quantities at the current state and cache the readings.

        ``elapsed`` (s) is the time since the last refresh, over which the
        accelerometer bias walks; ``draws`` (offsets, lost readings) replaces
        a new noise draw (:meth:`continue_from`).
        """
        model, data = self.model, self.data
        mujoco.mj_forward(model, data)
        velocity = np.zeros(6)
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, self._body, velocity, 0)
        z = float(data.xipos[self._body, 2] - self.bindings.ground_height)
        zdot = float(velocity[5])
        adr = model.sensor_adr[self._accel]
        site = model.sensor_objid[self._accel]
        accel = data.site_xmat[site].reshape(3, 3) @ data.sensordata[adr : adr + 3]
        contact = False
        if self._touch >= 0:
            contact = bool(
                data.sensordata[model.sensor_adr[self._touch]] > self.bindings.contact_threshold
            )
        compression = (
            float(data.qpos[model.jnt_qposadr[self._leg_joint]]) if self._leg_joint >= 0 else 0.0
        )
        channels: dict[str, Reading] = {}
        if self._range >= 0:
            reading = float(data.sensordata[model.sensor_adr[self._range]])
            channels["range_m"] = reading if reading >= 0.0 else np.nan
        if draws is None:
            draws = self._draw_noise(elapsed)
        self._draws = draws
        offsets, lost = draws
        readings = np.array([z, zdot, float(accel[2]) + self._bias]) + offsets
        readings[lost] = np.nan
        channels |= {
            "z": float(readings[0]),
            "zdot": float(readings[1]),
            "accel_z": float(readings[2]),
            "contact": float(contact),
            "leg_compression": compression,
            "attitude": UPRIGHT,  # the adapter drives a body on a vertical slide joint
        }
        self._measurement = Measurement(float(data.time), channels)
        leg_force = self._leg_force() if self._leg_joint >= 0 else 0.0
        deflection = (
            float(self._terrain_rest - data.xpos[self._terrain, 2]) if self._terrain >= 0 else 0.0
        )
        self._truth = GroundTruth(
            time=float(data.time),
            z=z,
            zdot=zdot,
            contact_force=self._foot_contact_force(),
            leg_force=leg_force,
            terrain_deflection=deflection,
            accel_bias=self._bias,
        )

    def _leg_force(self) -> float:
        """Vertical force (N) the leg joint exerts on its parent body."""
        model, data = self.model, self.data
        dof = self._leg_dof
        axial = data.qfrc_passive[dof] + data.qfrc_actuator[dof]
        limit = (data.efc_type == mujoco.mjtConstraint.mjCNSTR_LIMIT_JOINT) & (
            data.efc_id == self._leg_joint
        )
        if limit.any():
            generalized = np.zeros(model.nv)
            mujoco.mj_mulJacTVec(model, data, generalized, np.where(limit, data.efc_force, 0.0))
            axial += generalized[dof]
        return -float(axial * data.xaxis[self._leg_joint, 2])

    def _foot_contact_force(self) -> float:
        """Vertical force (N) the terrain exerts on the foot geom, summed over its contacts."""
        if self._foot < 0:
            return 0.0
        model, data = self.model, self.data
        total = 0.0
        wrench = np.zeros(6)
        for index in range(data.ncon):
            contact = data.contact[index]
            if contact.geom[1] == self._foot:
                sign = 1.0  # the normal points from geom1 to geom2: force on geom2
            elif contact.geom[0] == self._foot:
                sign = -1.0
            else:
                continue
            mujoco.mj_contactForce(model, data, index, wrench)
            total += sign * float(contact.frame.reshape(3, 3)[:, 2] @ wrench[:3])
        return total
