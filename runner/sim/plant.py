"""The simulated TT-3000: MuJoCo model and data, friction, payload, disturbance, passive callback.

The friction law (tt3000.controllers.base.FrictionLaw, eq. 4.2) is applied in the parts MuJoCo
integrates robustly (FrictionLaw.parts): the symmetric viscous part as joint ``damping`` (implicit
in every integrator), the symmetric Coulomb part as ``frictionloss`` (a constraint: real stiction),
and the asymmetric remainder d |qd| + o in the passive callback at every physics step; o also shifts
the stiction window to exactly [f_c-, f_c+].  The MJCF carries the symmetric parts and the whole
table (custom numerics ``friction_t1``, ``friction_t2``); the plant checks that they agree.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from tt3000 import models
from tt3000.controllers.base import ArmInfo, FrictionLaw, NominalModel
from tt3000.runner.config.scenario import Scenario
from tt3000.runner.sim.actuator import lag_torque, ripple_torque, stribeck_excess

JOINTS = models.JOINTS


class PlantError(RuntimeError):
    """The model file is inconsistent (for example its damping disagrees with its friction table)."""


def load_model() -> mujoco.MjModel:
    """The MJCF model as shipped (no scenario applied)."""
    return mujoco.MjModel.from_xml_path(str(models.MODEL_PATH))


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


def nominal_model(m: mujoco.MjModel | None = None) -> NominalModel:
    """The designer's knowledge: eq. 4.2 with its identified friction and the arm's link lengths."""
    m = load_model() if m is None else m
    fr = np.array([models.EQ42_FRICTION[j] for j in JOINTS])
    l1, l2 = _numeric(m, "link_lengths")
    return NominalModel(
        a1=models.EQ42["a1"],
        a2=models.EQ42["a2"],
        a3=models.EQ42["a3"],
        a4=models.EQ42["a2"],
        friction=FrictionLaw(fr[:, 0], fr[:, 1], fr[:, 2], fr[:, 3]),
        link_lengths=(float(l1), float(l2)),
    )


class Plant:
    """MjModel/MjData of the arm with a scenario applied: step, integrator, friction, mismatch, payload."""

    def __init__(self, scenario: Scenario, model: mujoco.MjModel | None = None) -> None:
        self.scenario = scenario
        m = load_model() if model is None else model
        self.model = m
        m.opt.timestep = scenario.sim_dt
        m.opt.integrator = int(mujoco.mjtIntegrator.__members__[f"mjINT_{scenario.integrator.upper()}"])
        self.joint_ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in JOINTS]
        self.dof = np.array([m.jnt_dofadr[j] for j in self.joint_ids])
        self.payload_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "payload")
        self.tool_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tool")
        self.link_ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in ("link1", "link2")]

        law = model_friction(m)
        self._check_symmetric_parts(law)
        self.friction = law.scaled(scenario.plant.friction_scale)
        parts = self.friction.parts()
        # Stribeck (scenario [friction]): the constraint and the offset hold the static levels F_s = ratio F_c,
        # the passive callback adds the decay to F_c while sliding (stribeck_excess).
        ratio = np.array(scenario.friction.static_ratio, dtype=float)
        self.stribeck = bool(np.any(ratio != 1.0))
        m.dof_damping[self.dof] = parts.viscous
        m.dof_frictionloss[self.dof] = parts.coulomb * ratio if self.stribeck else parts.coulomb
        # The asymmetric remainder, applied in the passive callback, as plain floats (hot path).
        self._dv = (float(parts.viscous_asym[0]), float(parts.viscous_asym[1]))
        off = parts.offset * ratio if self.stribeck else parts.offset
        self._off = (float(off[0]), float(off[1]))
        self._excess_plus = (ratio - 1.0) * self.friction.fc_plus
        self._excess_minus = (ratio - 1.0) * self.friction.fc_minus
        self._v_s = np.array(scenario.friction.stribeck_velocity, dtype=float)
        self._d0, self._d1 = int(self.dof[0]), int(self.dof[1])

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
        # the motor's angle on the joint scale (the joint's own in the rigid model)
        self.motor_qpos = np.array([self.model.jnt_qposadr[j] for j in self.joint_ids])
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
            tau = ripple_torque(tau, d.qpos[self.motor_qpos], self._ripple_fraction, self._ripple_nm,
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

        Adds the asymmetric remainder of the friction law to qfrc_passive, writes the external
        disturbance tau_d(t) to qfrc_applied and, with drive dynamics, the drive's torque to ctrl.  Hot path: plain floats, cached array views.
        """
        if d is not self._views_of:
            self._bind_views(d)
        d0, d1 = self._d0, self._d1
        qvel, qfrc = self._qvel, self._qfrc_passive
        qfrc[d0] -= self._dv[0] * abs(qvel[d0]) + self._off[0]
        qfrc[d1] -= self._dv[1] * abs(qvel[d1]) + self._off[1]
        if self.stribeck:
            dec = stribeck_excess(np.array([qvel[d0], qvel[d1]]), self._excess_plus, self._excess_minus, self._v_s)
            qfrc[d0] += dec[0]
            qfrc[d1] += dec[1]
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
        rating = float(_numeric(m, "payload_rating")[0])
        return ArmInfo(
            joint_names=JOINTS,
            control_dt=sc.control_dt,
            torque_limit=np.array(sc.limits.torque, dtype=float),
            q_range=np.array([m.jnt_range[j] for j in self.joint_ids], dtype=float),
            qd_max=np.full(len(JOINTS), 2.0 * math.pi),
            nominal=nominal_model(m),
            payload_rating=rating,
        )

    # -- truth, for tests and reports (never given to controllers) ------------------------------

    def mass_matrix(self) -> np.ndarray:
        """The true M at the current state (mj_fullM, includes armature), (2, 2) kg m^2."""
        M = np.zeros((self.model.nv, self.model.nv))
        mujoco.mj_fullM(self.model, self.data, M)
        return M[np.ix_(self.dof, self.dof)]
