"""The simulation loop: the controller in MuJoCo's control callback, zero-order hold, divergence.

Per physics step MuJoCo calls ``mjcb_passive`` (the asymmetric friction remainder, see plant.py)
and ``mjcb_control``.  The control callback writes the held torque and the disturbance at every
call (every physics step, every RK4 stage at its own time); once per control period, on the first
call of the period's first step (the measured state, for every integrator), it samples the joint
state, asks the controller for a new torque and logs one row.  The Python loop steps one control
period at a time with ``mj_step(m, d, nstep)``, splitting a period where a payload switch falls, and
checks for divergence after each period: non-finite state, |qd| above ``max_velocity``, or any
MuJoCo warning.  A diverged run stops there and keeps its rows; callbacks are always cleared.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from controllers.base import JointState, Reference
from runner.plant import Plant
from runner.scenario import Scenario

#: Default limit on one controller update, as a multiple of the control period (and at least 0.25 s).
UPDATE_TIMEOUT_PERIODS = 250.0


@dataclass
class SimResult:
    """The logged run, one row per control period (arrays (N, ...)), and how it ended.

    t: (N,) s.  q, qd: (N, 2) measured rad, rad/s (true state, before sensor noise).
    qref, qdref, qddref: (N, 2) reference.  tau: (N, 2) N m, the controller's command.
    tau_applied: (N, 2) N m, after delay and saturation.  tau_d: (N, 2) N m, disturbance at t.
    payload_mass: (N,) kg.  telemetry: name -> (N, ...) arrays of the controller's telemetry.
    status: "ok", "diverged" or "failed"; message says why; t_end: s, last simulated time.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qref: np.ndarray
    qdref: np.ndarray
    qddref: np.ndarray
    tau: np.ndarray
    tau_applied: np.ndarray
    tau_d: np.ndarray
    payload_mass: np.ndarray
    telemetry: dict[str, np.ndarray] = field(default_factory=dict)
    status: str = "ok"
    message: str = ""
    t_end: float = 0.0
    wall_time: float = 0.0
    controller_time: float = 0.0

    @property
    def n_rows(self) -> int:
        return int(self.t.shape[0])


class Reference_:
    """The scenario's desired trajectory q_m(t), qd_m(t), qdd_m(t)."""

    def __init__(self, scenario: Scenario) -> None:
        ref = scenario.reference
        self.kind = ref["kind"]
        self.amp = np.radians(np.array(ref["amplitude_deg"], dtype=float))
        self.w = 2.0 * math.pi * float(ref["frequency_hz"])
        self.q0 = np.array(scenario.q0, dtype=float)

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self.kind == "hold":
            z = np.zeros_like(self.q0)
            return self.q0.copy(), z, z.copy()
        c, s = math.cos(self.w * t), math.sin(self.w * t)
        a = self.amp
        return a * (1.0 - c), a * (self.w * s), a * (self.w * self.w * c)


def reference(scenario: Scenario, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The reference at the times t (N,), vectorised: three (N, 2) arrays."""
    r = Reference_(scenario)
    t = np.asarray(t, dtype=float)[:, None]
    if r.kind == "hold":
        z = np.zeros((t.shape[0], r.q0.size))
        return z + r.q0, z, z.copy()
    return r.amp * (1.0 - np.cos(r.w * t)), r.amp * r.w * np.sin(r.w * t), r.amp * r.w**2 * np.cos(r.w * t)


class _Aborted(Exception):
    pass


def controller_label(controller: Any) -> str:
    name = getattr(controller, "name", "") or type(controller).__name__
    return f"controller '{name}' ({type(controller).__module__}.{type(controller).__qualname__})"


def simulate(
    scenario: Scenario,
    controller: Any,
    *,
    plant: Plant | None = None,
    configure: bool = True,
    progress: Callable[[float], None] | None = None,
    update_timeout: float | None = None,
) -> SimResult:
    """Run one scenario with one controller; return the logged arrays and the status.

    The controller is configured with the plant's ArmInfo (unless ``configure`` is False) and reset
    at t = 0.  ``progress(t)`` is called every 0.1 s of simulated time.  Exceptions raised by the
    controller end the run as "failed" with a message naming it; KeyboardInterrupt is re-raised
    after the callbacks are cleared (the partial data is attached to the exception as ``result``).
    """
    wall0 = time.perf_counter()
    plant = Plant(scenario) if plant is None else plant
    m, d = plant.model, plant.data
    n = 2
    n_ctrl = scenario.n_control
    spc = scenario.steps_per_control
    control_dt = float(scenario.control_dt)
    sim_dt = float(scenario.sim_dt)
    label = controller_label(controller)
    timeout = update_timeout if update_timeout is not None else max(0.25, UPDATE_TIMEOUT_PERIODS * control_dt)

    # Logged arrays, one row per control period.
    t_log = np.zeros(n_ctrl)
    q_log = np.zeros((n_ctrl, n))
    qd_log = np.zeros((n_ctrl, n))
    ref_log = np.zeros((3, n_ctrl, n))
    tau_log = np.zeros((n_ctrl, n))
    tau_app_log = np.zeros((n_ctrl, n))
    taud_log = np.zeros((n_ctrl, n))
    mass_log = np.zeros(n_ctrl)
    tel_log: dict[str, np.ndarray] = {}

    ref_fn = Reference_(scenario)
    rng = np.random.default_rng(scenario.seed)
    q_std = np.array(scenario.noise["q_std"], dtype=float)
    qd_std = np.array(scenario.noise["qd_std"], dtype=float)
    noisy = bool(np.any(q_std > 0) or np.any(qd_std > 0))
    limit = np.array(scenario.limits["torque"], dtype=float)
    limited = bool(np.any(np.isfinite(limit)))
    delay = int(scenario.limits["control_delay"])
    delay_buf = np.zeros((delay + 1, n))
    max_vel = float(scenario.max_velocity)
    dof = plant.dof

    # Payload switches as physics-step indices: a switch at time ts acts from the first step at or
    # after ts (exactly at ts when ts is a multiple of sim_dt).
    switches = [(int(math.ceil(ts / sim_dt - 1e-9)), mass) for ts, mass in scenario.payload["schedule"] if ts > 0.0]

    plant.reset()
    if configure:
        controller.configure(plant.arm_info())
    controller.reset(0.0, JointState(d.qpos[plant.dof].copy(), d.qvel[plant.dof].copy()))

    state = {"pending": False, "row": 0, "error": None, "ctrl_time": 0.0}
    hold = [0.0, 0.0]

    def sample(dd: mujoco.MjData) -> None:
        row = state["row"]
        t = row * control_dt
        q = dd.qpos[dof].copy()
        qd = dd.qvel[dof].copy()
        q_log[row] = q
        qd_log[row] = qd
        if noisy:
            q = q + rng.normal(0.0, 1.0, n) * q_std
            qd = qd + rng.normal(0.0, 1.0, n) * qd_std
        qm, qdm, qddm = ref_fn(t)
        ref_log[0, row], ref_log[1, row], ref_log[2, row] = qm, qdm, qddm
        t0 = time.perf_counter()
        out = controller.update(t, control_dt, JointState(q, qd), Reference(qm, qdm, qddm))
        tel = controller.telemetry()
        elapsed = time.perf_counter() - t0
        state["ctrl_time"] += elapsed
        try:
            tau = np.asarray(out, dtype=float)
        except (TypeError, ValueError):
            raise _Aborted(f"{label} returned {type(out).__name__}, expected an array of {n} torques (N m)") from None
        if tau.shape != (n,):
            raise _Aborted(f"{label} returned torques of shape {tau.shape}, expected ({n},)")
        if not np.all(np.isfinite(tau)):
            raise _Aborted(f"{label} returned non-finite torques {tau.tolist()} at t = {t:.4f} s")
        if elapsed > timeout:
            raise _Aborted(
                f"{label} took {elapsed:.3f} s for one update at t = {t:.4f} s, far longer than its control "
                f"period {control_dt:g} s (limit {timeout:g} s)"
            )
        t_log[row] = t
        tau_log[row] = tau
        mass_log[row] = plant.payload_mass
        if tel:
            if not tel_log:
                for k, v in tel.items():
                    tel_log[k] = np.zeros((n_ctrl, *np.shape(v)))
            for k, arr in tel_log.items():
                if k in tel:
                    arr[row] = tel[k]
        applied = tau
        if delay:
            delay_buf[:-1] = delay_buf[1:]
            delay_buf[-1] = tau
            applied = delay_buf[0]
        if limited:
            applied = np.clip(applied, -limit, limit)
        tau_app_log[row] = applied
        hold[0], hold[1] = float(applied[0]), float(applied[1])
        td = plant.disturbance(t)
        taud_log[row] = td
        state["row"] = row + 1

    d0, d1 = int(dof[0]), int(dof[1])
    a0, a1 = plant._dist_amp
    w, ph = plant._dist_w, plant._dist_phase
    ctrl = d.ctrl
    applied_frc = d.qfrc_applied

    def control_cb(mm: mujoco.MjModel, dd: mujoco.MjData) -> None:
        if state["pending"]:
            state["pending"] = False
            try:
                sample(dd)
            except BaseException as exc:  # noqa: BLE001 - reported by the loop after the step
                state["error"] = exc
                hold[0] = hold[1] = 0.0
        ctrl[0] = hold[0]
        ctrl[1] = hold[1]
        s = math.sin(w * dd.time + ph)
        applied_frc[d0] = a0 * s
        applied_frc[d1] = a1 * s

    status, message = "ok", ""
    result_rows = 0
    next_progress = 0.1
    warning_types = list(range(len(d.warning)))
    mujoco.set_mjcb_passive(plant.passive)
    mujoco.set_mjcb_control(control_cb)
    try:
        step = 0
        sw = 0
        for _row in range(n_ctrl):
            state["pending"] = True
            end = step + spc
            while step < end:
                while sw < len(switches) and switches[sw][0] <= step:
                    plant.set_payload(switches[sw][1])
                    sw += 1
                seg_end = min(end, switches[sw][0]) if sw < len(switches) else end
                if seg_end <= step:
                    seg_end = end
                mujoco.mj_step(m, d, nstep=seg_end - step)
                step = seg_end
            err = state["error"]
            if err is not None:
                if isinstance(err, KeyboardInterrupt):
                    raise err
                status = "failed"
                message = str(err) if isinstance(err, _Aborted) else f"{label} raised {type(err).__name__}: {err}"
                result_rows = state["row"]
                break
            result_rows = state["row"]
            qp, qv = d.qpos, d.qvel
            if not (math.isfinite(qp[d0]) and math.isfinite(qp[d1]) and math.isfinite(qv[d0]) and math.isfinite(qv[d1])):
                status, message = "diverged", f"non-finite state at t = {d.time:.4f} s"
                break
            if abs(qv[d0]) > max_vel or abs(qv[d1]) > max_vel:
                status = "diverged"
                message = f"joint velocity {max(abs(qv[d0]), abs(qv[d1])):.3g} rad/s exceeds max_velocity = {max_vel:g} at t = {d.time:.4f} s"
                break
            for i in warning_types:
                if d.warning[i].number:
                    status = "diverged"
                    message = f"MuJoCo warning {mujoco.mjtWarning(i).name} at t = {d.time:.4f} s"
                    break
            if status != "ok":
                break
            if progress is not None and d.time >= next_progress:
                progress(d.time)
                next_progress += 0.1
    except KeyboardInterrupt as exc:
        result_rows = state["row"]
        exc.result = _make_result(  # type: ignore[attr-defined]
            result_rows, t_log, q_log, qd_log, ref_log, tau_log, tau_app_log, taud_log, mass_log, tel_log, scenario,
            "failed", "interrupted (Ctrl-C)", float(d.time), time.perf_counter() - wall0, state["ctrl_time"],
        )
        raise
    finally:
        mujoco.set_mjcb_control(None)
        mujoco.set_mjcb_passive(None)
    return _make_result(
        result_rows, t_log, q_log, qd_log, ref_log, tau_log, tau_app_log, taud_log, mass_log, tel_log, scenario,
        status, message, float(d.time), time.perf_counter() - wall0, state["ctrl_time"],
    )


def _make_result(
    rows: int,
    t_log: np.ndarray,
    q_log: np.ndarray,
    qd_log: np.ndarray,
    ref_log: np.ndarray,
    tau_log: np.ndarray,
    tau_app_log: np.ndarray,
    taud_log: np.ndarray,
    mass_log: np.ndarray,
    tel_log: Mapping[str, np.ndarray],
    scenario: Scenario,
    status: str,
    message: str,
    t_end: float,
    wall: float,
    ctrl_time: float,
) -> SimResult:
    t = t_log[:rows].copy()
    qref, qdref, qddref = (ref_log[i, :rows].copy() for i in range(3))
    return SimResult(
        t=t,
        q=q_log[:rows].copy(),
        qd=qd_log[:rows].copy(),
        qref=qref,
        qdref=qdref,
        qddref=qddref,
        tau=tau_log[:rows].copy(),
        tau_applied=tau_app_log[:rows].copy(),
        tau_d=taud_log[:rows].copy(),
        payload_mass=mass_log[:rows].copy(),
        telemetry={k: v[:rows].copy() for k, v in tel_log.items()},
        status=status,
        message=message,
        t_end=t_end,
        wall_time=wall,
        controller_time=ctrl_time,
    )
