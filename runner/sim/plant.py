"""The simulated TT-3000: MuJoCo model and data, friction, payload, disturbance, passive callback.

The friction law (tt3000.controllers.base.FrictionLaw, eq. 4.2) is applied in the parts MuJoCo
integrates robustly (FrictionLaw.parts): the symmetric viscous part as joint ``damping`` (implicit
in every integrator), the symmetric Coulomb part as ``frictionloss`` (a constraint: real stiction),
and the asymmetric remainder d |qd| + o in the passive callback at every physics step; o also shifts
the stiction window to exactly [f_c-, f_c+].  The MJCF carries the symmetric parts and the whole
table (custom numerics ``friction_t1``, ``friction_t2``); the plant checks that they agree.

The scenario's unmodelled effects (docs/plant.md) act here too: Stribeck friction, the drive's
current loop and torque ripple (``command``), and elastic joints, for which the plant builds a
two-mass model (``elastic_model``) and puts the drive's friction on the rotors.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from tt3000 import models
from tt3000.controllers.base import ArmInfo, FrictionLaw, NominalModel
from tt3000.runner.config import arm as designer
from tt3000.runner.config.scenario import Scenario
from tt3000.runner.sim.actuator import lag_torque, ripple_torque, stribeck_excess

JOINTS = models.JOINTS


class PlantError(RuntimeError):
    """The model file is inconsistent (for example its damping disagrees with its friction table)."""


def load_model() -> mujoco.MjModel:
    """The MJCF model as shipped (no scenario applied)."""
    return mujoco.MjModel.from_xml_path(str(models.MODEL_PATH))


#: Mass of a rotor body (kg): it sits on its axis, so only its inertia about the axis acts (no gravity torque).
ROTOR_MASS = 1e-3


def elastic_joints(scenario: Scenario) -> list[int]:
    """Indices of the joints with a finite gear stiffness (scenario [elasticity]): they get a rotor."""
    return [i for i, k in enumerate(scenario.elasticity.stiffness) if math.isfinite(k)]


def elastic_model(scenario: Scenario) -> mujoco.MjModel:
    """The MJCF with a two-mass joint for each elastic joint: an MjSpec edit of the shipped model.

    Each elastic joint j gets a body ``rotor_<j>`` on the world's z axis (its dofs come after the
    links', so the links stay dofs 0 and 1) with a hinge ``rotor_<j>`` of inertia rotor_inertia, a
    fixed tendon ``gear_<j>`` of length rotor angle - link angle carrying the gear's stiffness and
    damping (its spring length is the dead zone [-backlash/2, backlash/2]), and the motor ``j`` moved
    to the rotor.  The rotor's inertia is taken from the link joint's armature, and for T1 (which has
    none) from link 1's own inertia, so the rigid limit has the rigid model's mass matrix.  The rotor
    angle is on the joint's scale (the motor shaft turns gear_ratio times as far).
    """
    spec = mujoco.MjSpec.from_file(str(models.MODEL_PATH))
    el = scenario.elasticity
    for i in elastic_joints(scenario):
        j = JOINTS[i]
        jm = float(el.rotor_inertia[i])
        rotor = spec.worldbody.add_body(name=f"rotor_{j}", mass=ROTOR_MASS, inertia=[jm, jm, jm])
        rotor.add_joint(name=f"rotor_{j}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1],
                        limited=mujoco.mjtLimited.mjLIMITED_FALSE)
        half = 0.5 * float(el.backlash[i])
        gear = spec.add_tendon(name=f"gear_{j}", stiffness=[float(el.stiffness[i]), 0.0, 0.0],
                               damping=[float(el.damping[i]), 0.0, 0.0], springlength=[-half, half])
        gear.wrap_joint(f"rotor_{j}", 1.0)
        gear.wrap_joint(j, -1.0)
        spec.actuator(j).target = f"rotor_{j}"
        link_joint = spec.joint(j)
        take = min(jm, float(link_joint.armature))
        link_joint.armature = float(link_joint.armature) - take
        if jm > take:
            body = spec.body(link_joint.parent.name)
            inertia = np.array(body.inertia, dtype=float)
            inertia[2] -= jm - take
            body.inertia = inertia
    return spec.compile()


def _numeric(m: mujoco.MjModel, name: str) -> np.ndarray:
    nid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_NUMERIC, name)
    if nid < 0:
        raise PlantError(f"model {models.MODEL_PATH}: custom numeric '{name}' is missing")
    adr, size = m.numeric_adr[nid], m.numeric_size[nid]
    return np.array(m.numeric_data[adr : adr + size], dtype=float)


def model_friction(m: mujoco.MjModel) -> FrictionLaw:
    """The friction law written in the model's custom numerics (f_v-, f_v+, f_c-, f_c+ per joint)."""
    rows = np.array([_numeric(m, f"friction_{j}") for j in JOINTS])
    return FrictionLaw(rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 3])


def nominal_model() -> NominalModel:
    """The designer's knowledge: eq. 4.2 with its identified friction and the arm's link lengths."""
    return designer.nominal_model()


class Plant:
    """MjModel/MjData of the arm with a scenario applied: step, integrator, friction, mismatch, payload."""

    def __init__(self, scenario: Scenario, model: mujoco.MjModel | None = None) -> None:
        self.scenario = scenario
        self.elastic = elastic_joints(scenario)
        if self.elastic and model is not None:
            raise PlantError("an elastic scenario builds its own model (elastic_model); do not pass one")
        m = elastic_model(scenario) if self.elastic else (load_model() if model is None else model)
        self.model = m
        m.opt.timestep = scenario.sim_dt
        m.opt.integrator = int(mujoco.mjtIntegrator.__members__[f"mjINT_{scenario.integrator.upper()}"])
        self.joint_ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in JOINTS]
        self.dof = np.array([m.jnt_dofadr[j] for j in self.joint_ids])
        self.payload_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "payload")
        self.tool_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tool")
        self.link_ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in ("link1", "link2")]
        # The rotor of each joint: its own hinge in the elastic model, the joint itself when rigid.  The
        # drive's friction acts there, and a motor-side encoder reads it.
        rotor_jnt = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"rotor_{j}") if i in self.elastic else jid
                     for i, (j, jid) in enumerate(zip(JOINTS, self.joint_ids))]
        self.rotor_ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"rotor_{JOINTS[i]}") for i in self.elastic]
        self.rotor_dof = np.array([m.jnt_dofadr[j] for j in rotor_jnt])
        self.rotor_qpos = np.array([m.jnt_qposadr[j] for j in rotor_jnt])
        motor_side = scenario.sensing.encoder_side == "motor"
        self.encoder_qpos = self.rotor_qpos if motor_side else np.array([m.jnt_qposadr[j] for j in self.joint_ids])
        self.encoder_dof = self.rotor_dof if motor_side else self.dof

        law = model_friction(m)
        self._check_symmetric_parts(law)
        self.friction = law.scaled(scenario.plant.friction_scale)
        parts = self.friction.parts()
        # Stribeck (scenario [friction]): the constraint and the offset hold the static levels F_s = ratio F_c,
        # the passive callback adds the decay to F_c while sliding (stribeck_excess).
        ratio = np.array(scenario.friction.static_ratio, dtype=float)
        self.stribeck = bool(np.any(ratio != 1.0))
        m.dof_damping[self.dof] = 0.0
        m.dof_frictionloss[self.dof] = 0.0
        m.dof_damping[self.rotor_dof] = parts.viscous
        m.dof_frictionloss[self.rotor_dof] = parts.coulomb * ratio if self.stribeck else parts.coulomb
        # The asymmetric remainder, applied in the passive callback, as plain floats (hot path).
        self._dv = (float(parts.viscous_asym[0]), float(parts.viscous_asym[1]))
        off = parts.offset * ratio if self.stribeck else parts.offset
        self._off = (float(off[0]), float(off[1]))
        self._excess_plus = (ratio - 1.0) * self.friction.fc_plus
        self._excess_minus = (ratio - 1.0) * self.friction.fc_minus
        self._v_s = np.array(scenario.friction.stribeck_velocity, dtype=float)
        self._d0, self._d1 = int(self.dof[0]), int(self.dof[1])  # the links: the disturbance acts there
        self._f0, self._f1 = int(self.rotor_dof[0]), int(self.rotor_dof[1])  # the drive's friction

        self._apply_mismatch()
        self.data = mujoco.MjData(m)
        mujoco.mj_setConst(m, self.data)

        pay = scenario.payload
        self.payload_radius = float(pay.radius)
        self.payload_offset = np.array(pay.offset, dtype=float)
        self.payload_mass = 0.0
        self.set_payload(self.initial_payload())

        dist = scenario.disturbance
        self._dist_amp = (float(dist.amplitude[0]), float(dist.amplitude[1]))
        self._dist_w = 2.0 * math.pi * float(dist.frequency_hz)
        self._dist_phase = math.radians(float(dist.phase_deg))
        self._disturbed = any(a != 0.0 for a in self._dist_amp)
        self._views_of: mujoco.MjData | None = None
        self._setup_drive()

    # -- set-up -------------------------------------------------------------------------------

    def _check_symmetric_parts(self, law: FrictionLaw) -> None:
        m = self.model
        parts = law.parts()
        damping, loss = parts.viscous, parts.coulomb
        if not (np.allclose(m.dof_damping[self.dof], damping, rtol=1e-5) and np.allclose(m.dof_frictionloss[self.dof], loss, rtol=1e-5)):
            raise PlantError(
                f"model {models.MODEL_PATH}: joint damping {m.dof_damping[self.dof]} / frictionloss "
                f"{m.dof_frictionloss[self.dof]} disagree with the friction table (expected {damping} / {loss}); "
                "edit both together"
            )

    def _setup_drive(self) -> None:
        """The drive's dynamics (scenario [drive]): the current loop's lag and the torque ripple.

        When either is on, the torque is no longer the held command: ``command`` starts a segment of
        the lag at each sample and the passive callback writes the drive's torque to ``ctrl`` at every
        physics step (every RK4 stage), before MuJoCo's actuation reads it.
        """
        drv = self.scenario.drive
        self._omega = 2.0 * math.pi * float(drv.current_bandwidth_hz)
        self._ripple_fraction = float(drv.ripple_fraction)
        self._ripple_nm = np.array(drv.ripple_nm, dtype=float)
        self._ripple_periods = float(drv.ripple_per_rev) * float(drv.gear_ratio)
        self._rippled = self._ripple_fraction > 0.0 or bool(np.any(self._ripple_nm > 0.0))
        self.drive_dynamics = math.isfinite(self._omega) or self._rippled
        self._reset_drive()

    def _reset_drive(self) -> None:
        self._seg_t = 0.0
        self._seg_tau0 = np.zeros(len(JOINTS))
        self._seg_u = np.zeros(len(JOINTS))

    def _apply_mismatch(self) -> None:
        """Scale the true inertial parameters (scenario [plant]); nominal knowledge is unchanged."""
        m, p = self.model, self.scenario.plant
        b1, b2 = self.link_ids
        m.body_inertia[b1] *= p.link1_inertia_scale
        m.body_mass[b2] *= p.link2_mass_scale
        m.body_inertia[b2] *= p.link2_mass_scale
        m.body_ipos[b2] *= p.link2_com_scale
        m.dof_armature[self.dof] *= p.armature_scale
        for b in self.rotor_ids:
            m.body_inertia[b] *= p.armature_scale

    # -- run-time -----------------------------------------------------------------------------

    def initial_payload(self) -> float:
        """The payload mass at t = 0 (kg): the schedule's first entry if it starts at 0, else none."""
        t0, mass = self.scenario.payload.schedule[0]
        return mass if t0 <= 0.0 else 0.0

    def payload_switches(self) -> list[tuple[int, float]]:
        """(physics-step index, mass kg) of every payload change after t = 0.

        A switch at time ts acts from the first physics step at or after ts (exactly at ts when ts
        is a multiple of sim_dt).
        """
        sim_dt = float(self.scenario.sim_dt)
        return [(int(math.ceil(ts / sim_dt - 1e-9)), mass) for ts, mass in self.scenario.payload.schedule if ts > 0.0]

    def reset(self) -> None:
        """State to the scenario's q0, qd0 at t = 0 and the payload to its value at t = 0."""
        d = self.data
        mujoco.mj_resetData(self.model, d)
        self.set_payload(self.initial_payload())
        d.qpos[self.dof] = self.scenario.q0
        d.qvel[self.dof] = self.scenario.qd0
        for i in self.elastic:  # the rotor at the link's angle: the gear unloaded
            d.qpos[self.rotor_qpos[i]] = self.scenario.q0[i]
            d.qvel[self.rotor_dof[i]] = self.scenario.qd0[i]
        self._reset_drive()
        mujoco.mj_forward(self.model, d)

    def command(self, u0: float, u1: float) -> None:
        """The drive's input for the coming control period (N m, after delay and saturation).

        Without drive dynamics it is the actuators' ``ctrl``, held until the next sample (zero-order
        hold).  With them, a new segment of the current loop's lag starts now from the torque the
        drive has now (the lag's state is continuous), and ``ctrl`` is the drive's torque.
        """
        d = self.data
        if not self.drive_dynamics:
            d.ctrl[0] = u0
            d.ctrl[1] = u1
            return
        t = float(d.time)
        self._seg_tau0 = lag_torque(self._seg_tau0, self._seg_u, self._omega, t - self._seg_t)
        self._seg_u = np.array([u0, u1], dtype=float)
        self._seg_t = t
        self._write_drive(d)

    def drive_torque(self, d: mujoco.MjData) -> np.ndarray:
        """The torque (N m per joint) the drive delivers at d's time and motor angle."""
        tau = lag_torque(self._seg_tau0, self._seg_u, self._omega, float(d.time) - self._seg_t)
        if self._rippled:
            tau = ripple_torque(tau, d.qpos[self.rotor_qpos], self._ripple_fraction, self._ripple_nm,
                                self._ripple_periods)
        return tau

    def _write_drive(self, d: mujoco.MjData) -> None:
        d.ctrl[:2] = self.drive_torque(d)

    def set_payload(self, mass: float) -> None:
        """Payload mass (kg): a solid sphere at the scenario's offset from the tool site.

        Takes effect at the next step (M and bias forces); mj_setConst refreshes the derived
        constants (subtree mass, constraint inverse weights) and the integration state is restored
        around it (it would reset qpos to qpos0).
        """
        m, d = self.model, self.data
        mass = float(mass)
        i = 0.4 * mass * self.payload_radius**2
        m.body_mass[self.payload_id] = mass
        m.body_inertia[self.payload_id] = (i, i, i)
        m.body_ipos[self.payload_id] = self.payload_offset
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(m, spec))
        mujoco.mj_getState(m, d, state, spec)
        mujoco.mj_setConst(m, d)
        mujoco.mj_setState(m, d, state, spec)
        self.payload_mass = mass

    def passive(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        """mjcb_passive, the plant's own forces at every physics step (every RK4 stage at its time).

        Adds the asymmetric remainder of the friction law (and Stribeck's decay) to qfrc_passive, writes
        the external disturbance tau_d(t) to qfrc_applied and, with drive dynamics, the drive's torque
        to ctrl.  Hot path: plain floats, cached array views.
        """
        if d is not self._views_of:
            self._bind_views(d)
        f0, f1 = self._f0, self._f1
        qvel, qfrc = self._qvel, self._qfrc_passive
        qfrc[f0] -= self._dv[0] * abs(qvel[f0]) + self._off[0]
        qfrc[f1] -= self._dv[1] * abs(qvel[f1]) + self._off[1]
        if self.stribeck:
            dec = stribeck_excess(np.array([qvel[f0], qvel[f1]]), self._excess_plus, self._excess_minus, self._v_s)
            qfrc[f0] += dec[0]
            qfrc[f1] += dec[1]
        d0, d1 = self._d0, self._d1
        if self.drive_dynamics:
            self._write_drive(d)
        if self._disturbed:
            s = math.sin(self._dist_w * d.time + self._dist_phase)
            self._qfrc_applied[d0] = self._dist_amp[0] * s
            self._qfrc_applied[d1] = self._dist_amp[1] * s

    def disturbance(self, t: float) -> tuple[float, float]:
        """tau_d(t) (N m per joint), exactly as the passive callback applies it at time t."""
        if not self._disturbed:
            return 0.0, 0.0
        s = math.sin(self._dist_w * t + self._dist_phase)
        return self._dist_amp[0] * s, self._dist_amp[1] * s

    def _bind_views(self, d: mujoco.MjData) -> None:
        self._views_of = d
        self._qvel = d.qvel
        self._qfrc_passive = d.qfrc_passive
        self._qfrc_applied = d.qfrc_applied

    def arm_info(self) -> ArmInfo:
        """What a designer knows: joints, rates, limits, ranges and the nominal (eq. 4.2) model."""
        m, sc = self.model, self.scenario
        return designer.designer_arm(sc.control_dt, sc.limits.torque, [m.jnt_range[j] for j in self.joint_ids])

    # -- truth, for tests and reports (never given to controllers) ------------------------------

    def mass_matrix(self) -> np.ndarray:
        """The true M at the current state (mj_fullM, includes armature), (2, 2) kg m^2."""
        M = np.zeros((self.model.nv, self.model.nv))
        mujoco.mj_fullM(self.model, self.data, M)
        return M[np.ix_(self.dof, self.dof)]
