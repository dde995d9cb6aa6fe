"""The simulation loop: a run, period by period, with the controller in MuJoCo's control callback.

:class:`Session` is one run of a scenario on a plant: ``observe`` samples the joint state (and
detects divergence), ``act`` checks a torque, logs the row and applies it through the drive
(delay, saturation, then ``Plant.command``: ``d.ctrl``, which MuJoCo holds until the next sample
(zero-order hold), or the input of the drive's current loop when the scenario has one).
:func:`simulate` drives a session from ``mjcb_control`` (the controller runs inside the simulation,
on the first callback of every control period) and steps each payload segment with one
``mj_step(m, d, nstep)``; the Gymnasium environment drives the same session from its ``step``.
Divergence (non-finite state, |qd| above ``max_velocity``, a MuJoCo warning) and controller faults
end the run at the next sample; the rows up to there are kept.  Callbacks are always restored.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from tt3000.controllers.base import JointState, Reference
from tt3000.runner.config.errors import safe_str
from tt3000.runner.config.scenario import Scenario
from tt3000.runner.sim.actuator import Actuator, Sensor
from tt3000.runner.sim.limits import ENDED_BY_LIMIT, Limits, Stopped, Watchdog
from tt3000.runner.sim.plant import Plant
from tt3000.runner.sim.reference import Trajectory
from tt3000.runner.sim.result import SimResult
from tt3000.runner.sim.runlog import CALL_CPU_LIMIT, ROWS, UPDATE_STARTED, UPDATE_T, RunLog

#: Default CPU-time limit on one controller update, as a multiple of the control period (and at least
#: 1 s of CPU): tt3000.runner.sim.limits, docs/limits.md.  CPU time, so that a loaded machine never trips it.
UPDATE_TIMEOUT_PERIODS = Limits.update_cpu_periods
UPDATE_TIMEOUT_MIN_S = Limits.update_cpu_min_s
#: At most this many telemetry keys (each is an array of the run's length; 20,000 keys took minutes to set up).
MAX_TELEMETRY_KEYS = 1000


def controller_label(controller: Any, name: str | None = None) -> str:
    """How messages name a controller: ``controller 'pd' (module.Class)``."""
    name = name or getattr(controller, "name", "") or type(controller).__name__
    return f"controller '{name}' ({type(controller).__module__}.{type(controller).__qualname__})"


#: metrics.json's ``ended_by`` of a run that did not run to its end, by how it ended (docs/limits.md).
ENDED_BY = {"diverged": "divergence", "failed": "controller"}


class Stop(Exception):
    """Ends a run at once (divergence, a controller fault, a limit): raised inside the control callback.

    ``ended_by``: what ended it, for metrics.json (default: "divergence" or "controller" by status).
    """

    def __init__(self, status: str, message: str, cause: BaseException | None = None,
                 ended_by: str | None = None) -> None:
        super().__init__(message)
        self.status, self.message, self.cause = status, message, cause
        self.ended_by = ended_by or ENDED_BY.get(status)


def _readonly_rows(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=float)
    a.flags.writeable = False
    return a


class Session:
    """One run of a scenario on a plant: the logged rows, the sensor, the drive, divergence checks.

    ``label`` names the controller in messages.  Rows are indexed by ``row``, the next control
    period to sample; ``observe``, ``act`` and ``commit`` follow each other once per period.
    ``log_dir``: log into files there (tt3000.runner.sim.runlog), so the rows outlive this process.
    """

    def __init__(self, scenario: Scenario, plant: Plant | None = None, label: str = "controller",
                 log_dir: Path | None = None) -> None:
        self.scenario = scenario
        self.plant = plant = Plant(scenario) if plant is None else plant
        if list(plant.dof) != [0, 1]:
            raise RuntimeError("the loop assumes the arm's joints are dofs 0 and 1")
        self.label = label
        self.n_ctrl = n_ctrl = scenario.n_control
        self.spc = scenario.steps_per_control
        self.control_dt = float(scenario.control_dt)
        self.sim_dt = float(scenario.sim_dt)
        self.max_velocity = float(scenario.max_velocity)
        self.t_all = np.arange(n_ctrl) * self.control_dt
        # The reference, precomputed for every sample (read-only rows are handed to the controller).
        self.ref_q, self.ref_qd, self.ref_qdd = (_readonly_rows(a) for a in Trajectory(scenario).rows(self.t_all))
        self.log = log = RunLog(n_ctrl, log_dir)
        a = log.arrays
        self.q_log, self.qd_log, self.tau_log = a["q"], a["qd"], a["tau"]
        self.tau_app_log, self.taud_log, self.mass_log = a["tau_applied"], a["tau_d"], a["payload_mass"]
        self.tel_log = log.telemetry
        self._tel_shapes: dict[str, tuple[int, ...]] = {}
        self.sensor = Sensor(scenario.noise, np.random.default_rng(scenario.seed), scenario.sensing, scenario.drive,
                             self.control_dt)
        self.actuator = Actuator(scenario.limits)
        enc_q, enc_v = plant.encoder_qpos, plant.encoder_dof
        self._encoder = None if list(enc_q) == [0, 1] and list(enc_v) == [0, 1] else (enc_q, enc_v)
        self.switches = plant.payload_switches()
        self.n_steps = n_ctrl * self.spc
        self.row = 0
        self.step = 0  # physics steps taken
        self._next_switch = 0
        self.warned: list[str] = []
        self.controller_time = 0.0

    # -- one control period ---------------------------------------------------------------------

    def reset(self) -> None:
        """The plant at the scenario's initial state, the drive's delay line empty, no rows."""
        self.plant.reset()
        self.actuator.reset()
        self.sensor.reset()
        self.plant.data.ctrl[:] = 0.0
        self.row = self.step = self._next_switch = 0
        self.log.state[ROWS] = 0
        self.warned.clear()

    @property
    def done(self) -> bool:
        """Every control period of the scenario has been sampled."""
        return self.row >= self.n_ctrl

    def state(self) -> JointState:
        """The true joint state now (no noise, no checks): for ``reset`` of a controller."""
        d, dof = self.plant.data, self.plant.dof
        return JointState(d.qpos[dof].copy(), d.qvel[dof].copy())

    def observe(self) -> tuple[float, JointState, Reference]:
        """Sample period ``row``: check the state, log it, measure it (noise); (t, state, reference).

        Raises Stop("diverged") on a non-finite state, |qd| > max_velocity, or a MuJoCo warning or
        reset since the last sample.
        """
        row = self.row
        t = self.t_all[row]
        d = self.plant.data
        if self.warned:
            raise Stop("diverged", f"MuJoCo warning before t = {t:.4f} s: {self.warned[0]}")
        if abs(d.time - t) > 0.5 * self.sim_dt:
            # MuJoCo resets the data after a bad-state warning: time jumps back.
            raise Stop("diverged", f"MuJoCo reset the simulation (a bad-state warning) before t = {t:.4f} s")
        qpos, qvel = d.qpos, d.qvel
        q0, q1, v0, v1 = qpos[0], qpos[1], qvel[0], qvel[1]
        if not (math.isfinite(q0) and math.isfinite(q1) and math.isfinite(v0) and math.isfinite(v1)):
            raise Stop("diverged", f"non-finite state at t = {t:.4f} s")
        vmax = self.max_velocity
        if abs(v0) > vmax or abs(v1) > vmax:
            raise Stop("diverged", f"joint velocity {max(abs(v0), abs(v1)):.3g} rad/s exceeds max_velocity = "
                                   f"{vmax:g} at t = {t:.4f} s")
        q = qpos[:2].copy()
        qd = qvel[:2].copy()
        self.q_log[row] = q
        self.qd_log[row] = qd
        self.taud_log[row] = self.plant.disturbance(d.time)
        if self._encoder is not None:  # the encoder reads the elastic joint's rotor
            q, qd = qpos[self._encoder[0]], qvel[self._encoder[1]]
        self.sensor.measure(q, qd)
        q.flags.writeable = False
        qd.flags.writeable = False
        return t, JointState(q, qd), Reference(self.ref_q[row], self.ref_qd[row], self.ref_qdd[row])  # kept, not copied

    def torque(self, out: Any) -> np.ndarray:
        """A controller's output as (2,) real finite N m; Stop("failed") naming the controller otherwise."""
        if type(out) is np.ndarray and out.dtype == np.float64 and out.shape == (2,):
            tau = out
        else:
            try:
                arr = np.asarray(out)
            except Exception:  # noqa: BLE001 - whatever a plug-in returns, the message names it
                arr = None
            if arr is None or arr.dtype.kind not in "fiu":
                kind = type(out).__name__ if arr is None or arr.dtype.kind == "O" else f"{type(out).__name__} of {arr.dtype}"
                raise Stop("failed", f"{self.label} returned {kind}, expected an array of 2 torques (N m), real numbers")
            if arr.shape != (2,):
                raise Stop("failed", f"{self.label} returned torques of shape {arr.shape}, expected (2,)")
            tau = arr.astype(float)
        if not (math.isfinite(tau[0]) and math.isfinite(tau[1])):
            raise Stop("failed", f"{self.label} returned non-finite torques {[float(tau[0]), float(tau[1])]} at "
                                 f"t = {self.t_all[self.row]:.4f} s")
        return tau

    def act(self, tau: np.ndarray) -> None:
        """Log the command of period ``row`` and apply it through the drive (held until the next sample)."""
        row = self.row
        self.tau_log[row] = tau
        self.mass_log[row] = self.plant.payload_mass
        u0, u1 = self.actuator.apply(float(tau[0]), float(tau[1]))
        self.tau_app_log[row, 0] = u0
        self.tau_app_log[row, 1] = u1
        self.plant.command(u0, u1)
        self.row = row + 1

    def commit(self, row: int, tel: Any) -> None:
        """Log the telemetry of period ``row`` and commit the row (it now survives a crash of this process).

        Telemetry is a mapping of names to real numbers or real arrays; the keys and shapes of its first
        call are logged; a value of another type or shape ends the run as failed, naming the key.
        """
        if tel:
            self.record_telemetry(row, tel)
        self.log.state[ROWS] = row + 1

    def record_telemetry(self, row: int, tel: Any) -> None:
        """Log the telemetry of period ``row``; its own code that raises (``__array__``, ``__getitem__``,
        ``__len__`` ...) ends the run as failed, naming the controller."""
        try:
            self._record_telemetry(row, tel)
        except Stop:
            raise
        except Exception as exc:  # noqa: BLE001 - the limits' Stopped is a BaseException: it goes on
            raise Stop("failed", f"{self.label}: its telemetry raised {type(exc).__name__} when read at "
                                 f"t = {self.t_all[row]:.4f} s: {safe_str(exc)}", exc) from None

    def _record_telemetry(self, row: int, tel: Any) -> None:
        log = self.tel_log
        if not self._tel_shapes:
            if not isinstance(tel, Mapping):
                raise Stop("failed", f"{self.label}: telemetry() returned {type(tel).__name__}, expected a mapping of "
                                     "names to numbers or arrays")
            if len(tel) > MAX_TELEMETRY_KEYS:
                raise Stop("failed", f"{self.label}: telemetry() returned {len(tel)} keys, at most "
                                     f"{MAX_TELEMETRY_KEYS} are logged (put related values into one array)")
            shapes: dict[str, tuple[int, ...]] = {}
            for k, v in tel.items():
                a = np.asarray(v) if not isinstance(v, str) else None
                if not isinstance(k, str) or a is None or a.dtype.kind not in "fiub":
                    raise Stop("failed", f"{self.label}: telemetry '{k}' is {type(v).__name__}, expected a real number "
                                         "or an array of real numbers")
                if not k or len(k) > 200 or any(not c.isprintable() or c in ',"' for c in k):
                    raise Stop("failed", f"{self.label}: telemetry key {k[:60]!r} is not a usable column name; a key "
                                         "is 1 to 200 printable characters without a comma or a double quote")
                shapes[k] = a.shape
            columns: dict[str, str] = {}
            for k, shape in shapes.items():  # the time series' columns must not collide (x/0 of x)
                for c in ([k] if shape == () or len(shape) == 0 else [f"{k}/{i}" for i in range(int(np.prod(shape)))]):
                    if c in columns:
                        raise Stop("failed", f"{self.label}: telemetry keys {columns[c]!r} and {k!r} both make the "
                                             f"column {c!r}; rename one")
                    columns[c] = k
            self.log.add_telemetry_all(shapes)
            self._tel_shapes = shapes
        elif not isinstance(tel, Mapping):
            raise Stop("failed", f"{self.label}: telemetry() returned {type(tel).__name__} at t = "
                                 f"{self.t_all[row]:.4f} s, expected a mapping (as at its first call)")
        shapes = self._tel_shapes
        for k, arr in log.items():
            if k in tel:
                v = tel[k]
                shape = shapes[k]
                tv = type(v)
                # the common types first (np.shape dispatches slowly, and this runs every period)
                if tv is float or tv is int:
                    ok = shape == ()
                elif tv is np.ndarray:
                    ok = v.shape == shape and v.dtype.kind in "fiub"
                else:
                    ok = not isinstance(v, (str, bytes, complex)) and np.shape(v) == shape
                try:
                    if not ok:
                        raise ValueError
                    arr[row] = v
                except (TypeError, ValueError):
                    what = f"ndarray of {v.dtype}" if tv is np.ndarray else tv.__name__
                    raise Stop("failed", f"{self.label}: telemetry '{k}' changed from shape {shape} "
                                         f"(real numbers) to {what} of shape {np.shape(v)} at "
                                         f"t = {self.t_all[row]:.4f} s; telemetry keeps the keys and shapes of "
                                         "its first call") from None

    # -- physics ----------------------------------------------------------------------------------

    def advance(self, steps: int) -> None:
        """Step the physics ``steps`` steps (applying payload switches on time); Stop on a MuJoCo warning.

        The callbacks (the plant's passive forces, and the control callback if any) must be installed.
        """
        m, d = self.plant.model, self.plant.data
        end = min(self.step + steps, self.n_steps)
        sw = self.switches
        while self.step < end:
            self.apply_switches()
            stop = end
            if self._next_switch < len(sw):
                stop = min(stop, max(sw[self._next_switch][0], self.step + 1))
            mujoco.mj_step(m, d, nstep=stop - self.step)
            self.step = stop
            for i in range(len(d.warning)):
                if d.warning[i].number or self.warned:
                    what = self.warned[0] if self.warned else mujoco.mjtWarning(i).name
                    raise Stop("diverged", f"MuJoCo warning before t = {d.time:.4f} s: {what}")

    def apply_switches(self) -> None:
        """Apply the payload switches due at the current physics step (``advance`` does so before stepping).

        A caller that advances one control period at a time calls it before sampling, so that the
        period's row logs the payload as ``simulate`` does (a switch acts from its first step on).
        """
        sw = self.switches
        while self._next_switch < len(sw) and sw[self._next_switch][0] <= self.step:
            self.plant.set_payload(sw[self._next_switch][1])
            self._next_switch += 1

    def on_warning(self, text: str) -> None:
        """MuJoCo's warning hook: remembered, acted on at the next sample."""
        self.warned.append(str(text).strip())

    def result(self, status: str, message: str, wall_time: float = 0.0, ended_by: str | None = None) -> SimResult:
        """The committed rows, with how the run ended."""
        return result_of(self.log, self.scenario, status, message, float(self.plant.data.time), wall_time,
                         self.controller_time, rows=min(self.log.rows, self.row), ended_by=ended_by)


def result_of(log: RunLog, scenario: Scenario, status: str, message: str, t_end: float | None = None,
              wall_time: float = 0.0, controller_time: float = 0.0, rows: int | None = None,
              ended_by: str | None = None) -> SimResult:
    """A SimResult of the committed rows of a run log (also of a log a dead process left behind)."""
    n = log.rows if rows is None else rows
    # The reference of every row as the session computed it (the whole run at once: the same bits).
    t_all = np.arange(log.n_ctrl) * float(scenario.control_dt)
    t = t_all[:n].copy()
    qref, qdref, qddref = (x[:n].copy() for x in Trajectory(scenario).rows(t_all))
    a = log.arrays

    def rows_of(x: np.ndarray) -> np.ndarray:
        return np.array(x[:n], dtype=float)

    return SimResult(
        t=t, q=rows_of(a["q"]), qd=rows_of(a["qd"]), qref=qref, qdref=qdref, qddref=qddref, tau=rows_of(a["tau"]),
        tau_applied=rows_of(a["tau_applied"]), tau_d=rows_of(a["tau_d"]), payload_mass=rows_of(a["payload_mass"]),
        telemetry={k: rows_of(v) for k, v in log.telemetry.items()}, status=status, message=message,
        t_end=float(t_end) if t_end is not None else (float(t[-1]) if n else 0.0),
        wall_time=wall_time, controller_time=controller_time,
        ended_by=ended_by if ended_by is not None or status == "ok" else ENDED_BY.get(status, "controller"),
    )


class Callbacks:
    """MuJoCo's process-global callbacks and warning hook for one session, restored on exit."""

    def __init__(self, session: Session, control: Callable[[Any, Any], None] | None = None) -> None:
        self.session, self.control = session, control

    def __enter__(self) -> Callbacks:
        self._previous_warning = mujoco.get_mju_user_warning()
        mujoco.set_mju_user_warning(self.session.on_warning)
        mujoco.set_mjcb_passive(self.session.plant.passive)
        mujoco.set_mjcb_control(self.control)
        return self

    def __exit__(self, *exc: Any) -> None:
        mujoco.set_mjcb_control(None)
        mujoco.set_mjcb_passive(None)
        mujoco.set_mju_user_warning(self._previous_warning)


class _CtrlC:
    """Tells a real Ctrl-C (SIGINT) apart from a KeyboardInterrupt that a plug-in raises itself.

    While active, in the main thread of a process whose SIGINT handler is Python's default, SIGINT
    sets a flag before raising.  Where SIGINT is ignored (a worker process), no KeyboardInterrupt can
    be a Ctrl-C.  Any other handler is left alone, and a KeyboardInterrupt then counts as real.
    """

    def __init__(self) -> None:
        self.seen = False
        self.mode = "other"
        self._previous: Any = None

    def _handler(self, signum: int, frame: Any) -> None:
        self.seen = True
        raise KeyboardInterrupt

    def __enter__(self) -> _CtrlC:
        import signal
        import threading

        if threading.current_thread() is not threading.main_thread():
            self.mode = "ignored"  # Python raises a Ctrl-C's KeyboardInterrupt in the main thread only
            return self
        current = signal.getsignal(signal.SIGINT)
        if current is signal.default_int_handler:
            self._previous = signal.signal(signal.SIGINT, self._handler)
            self.mode = "ours"
        elif current == signal.SIG_IGN:
            self.mode = "ignored"
        return self

    def __exit__(self, *exc: Any) -> None:
        if self.mode == "ours":
            import signal

            signal.signal(signal.SIGINT, self._previous)
            self.mode = "other"

    def real(self, exc: BaseException) -> bool:
        """Whether ``exc`` is a real Ctrl-C (True) or the plug-in's own exception (False)."""
        if not isinstance(exc, KeyboardInterrupt):
            return False
        if self.mode == "ours":
            return self.seen
        return self.mode != "ignored"


def _describe(label: str, control_dt: float, limits: Limits) -> Callable[[list[Any], str, float], str]:
    """The message of a call that a limit stopped (Watchdog's ``describe``)."""

    def describe(call: list[Any], kind: str, used: float) -> str:
        what, t = call[3], call[1]
        at = f" at t = {t:.4f} s" if "update" in what else ""
        if kind == "cpu":
            if what == "update":
                rule = (f"{limits.update_cpu_periods:g} control periods of {control_dt:g} s, at least "
                        f"{limits.update_cpu_min_s:g} s")
            else:
                rule = "the allowance for imports and loading"
            return (f"{label} used over {call[2]:g} s of CPU time in one {what}{at} (stopped; the limit: {rule}; "
                    "docs/limits.md)")
        return (f"{label} did not return from one {what}{at} within {used:.0f} s (stopped; the hang limit of "
                f"{limits.hang_s:g} s of wall-clock time, for a call that sleeps or blocks; docs/limits.md)")

    return describe


def simulate(
    scenario: Scenario,
    controller: Any,
    *,
    plant: Plant | None = None,
    configure: bool = True,
    progress: Callable[[float], None] | None = None,
    update_timeout: float | None = None,
    name: str | None = None,
    log_dir: Path | None = None,
    limits: Limits | None = None,
) -> SimResult:
    """Run one scenario with one controller; return the logged arrays and the status.

    ``name`` is how messages name the controller (default: its ``name`` attribute or class).

    The controller is configured with the plant's ArmInfo (unless ``configure`` is False) and reset
    at t = 0.  ``progress(t)`` is called every 0.1 s of simulated time.  Exceptions raised by the
    controller end the run as "failed" with a message naming it, and so does a KeyboardInterrupt
    that the controller raises itself; a real Ctrl-C is re-raised after the callbacks are cleared
    (the partial data is attached to the exception as ``result``).  ``log_dir``: log the rows into
    files there, so that they outlive this process (a supervising process reads them back).

    Limits (tt3000.runner.sim.limits, docs/limits.md; default ``Limits.from_env()``): each update,
    with its telemetry and the conversion of both, may use ``limits.update_cpu(control_dt)`` s of CPU
    time (``update_timeout`` overrides it); configure, reset and the first update ``load_cpu_s``;
    any call ``hang_s`` of wall-clock time.  A run a limit ended is failed with ``ended_by`` "limit".
    """
    wall0 = time.perf_counter()
    limits = limits or Limits.from_env()
    label = controller_label(controller, name)
    s = Session(scenario, plant, label, log_dir)
    control_dt = s.control_dt
    timeout = update_timeout if update_timeout is not None else limits.update_cpu(control_dt)
    calls_per_period = s.spc * (4 if scenario.integrator == "RK4" else 1)
    progress_every = max(1, int(round(0.1 / control_dt)))
    state = s.log.state
    dog = Watchdog(limits, _describe(label, control_dt, limits))
    call = dog.call  # [perf_counter() at the start of the running plug-in call (0: none), its t, CPU limit, name]

    s.reset()
    ctrl_c = _CtrlC()
    status, message, ended_by = "ok", "", None
    try:
        with ctrl_c, dog:
            dog.start(min(timeout, limits.load_cpu_s, limits.hang_s))
            try:
                state[CALL_CPU_LIMIT] = call[2] = limits.load_cpu_s
                call[3] = "configure" if configure else "reset"
                call[0] = time.perf_counter()
                state[UPDATE_STARTED] = time.monotonic()
                if configure:
                    controller.configure(s.plant.arm_info())
                call[3] = "reset"
                controller.reset(0.0, s.state())
            finally:
                call[0] = 0.0
                state[UPDATE_STARTED] = 0.0
            if dog.tripped:  # the plug-in caught the watchdog's exception and returned all the same
                raise Stopped(dog.tripped)
    except Stopped as exc:
        return s.result("failed", exc.message, time.perf_counter() - wall0, ended_by=ENDED_BY_LIMIT)
    except BaseException as exc:  # noqa: BLE001 - a faulty plug-in ends its own run, nothing else
        if ctrl_c.real(exc):
            raise
        stage = "configure/reset" if configure else "reset"
        return s.result("failed", f"{label} raised {type(exc).__name__} in {stage}: {safe_str(exc)}", time.perf_counter() - wall0)

    update, telemetry = controller.update, controller.telemetry
    observe, check, act, record = s.observe, s.torque, s.act, s.record_telemetry
    monotonic = time.monotonic
    perf = time.perf_counter
    thread_time = time.thread_time
    countdown = 0  # callback calls until the next sample

    def sample() -> None:
        row = s.row
        if row >= s.n_ctrl:
            return
        t, measured, ref = observe()
        if not row:  # the first update may import and load: the load allowance
            call[2], call[3] = limits.load_cpu_s, "first update"
        elif row == 1:
            state[CALL_CPU_LIMIT] = call[2] = timeout
            call[3] = "update"
        c0 = 0.0 if dog.active else thread_time()  # off the main thread: the CPU time is checked on return
        t0 = perf()
        call[0], call[1] = t0, t
        state[UPDATE_T], state[UPDATE_STARTED] = t, monotonic()  # the heartbeat a supervising process reads
        try:
            # The plug-in's calls, and the conversion of what they return (which may call its code).
            out = update(t, control_dt, measured, ref)
            tel = telemetry()
            elapsed = perf() - t0
            tau = check(out)
            if tel:
                record(row, tel)
        except Stop:
            raise
        except Stopped as exc:
            raise Stop("failed", exc.message, ended_by=ENDED_BY_LIMIT) from None
        except BaseException as exc:  # noqa: BLE001 - any failure of the plug-in ends its run
            if ctrl_c.real(exc):
                raise
            what = " (not a Ctrl-C: the controller raised it itself)" if isinstance(exc, KeyboardInterrupt) else ""
            raise Stop("failed", f"{label} raised {type(exc).__name__}{what}: {safe_str(exc)}", exc) from None
        finally:
            call[0] = 0.0
            state[UPDATE_STARTED] = 0.0
        s.controller_time += elapsed
        if c0 and thread_time() - c0 > call[2]:
            raise Stop("failed", _describe(label, control_dt, limits)(call, "cpu", thread_time() - c0),
                       ended_by=ENDED_BY_LIMIT)
        if dog.tripped:  # the plug-in caught the watchdog's exception and returned all the same
            raise Stop("failed", dog.tripped, ended_by=ENDED_BY_LIMIT)
        act(tau)
        state[ROWS] = row + 1  # the row is committed: it now survives a crash of this process
        if progress is not None and row % progress_every == 0:
            progress(t)

    def control_cb(mm: mujoco.MjModel, dd: mujoco.MjData) -> None:
        nonlocal countdown
        if countdown:
            countdown -= 1
            return
        countdown = calls_per_period - 1
        sample()

    try:
        with ctrl_c, Callbacks(s, control_cb), dog:
            dog.start(min(timeout, limits.load_cpu_s, limits.hang_s))
            s.advance(s.n_steps)
    except Stop as stop:
        status, message, ended_by = stop.status, stop.message, stop.ended_by
    except Stopped as exc:  # a tick that landed in the loop's own code just as a call over its limit returned
        status, message, ended_by = "failed", exc.message, ENDED_BY_LIMIT
    except KeyboardInterrupt as exc:
        exc.result = s.result("failed", "interrupted (Ctrl-C)", time.perf_counter() - wall0,  # type: ignore[attr-defined]
                              ended_by="interrupt")
        raise
    if status == "ok" and s.row < s.n_ctrl:  # e.g. the plug-in unhooked MuJoCo's control callback
        status, message, ended_by = "failed", (f"{label}: only {s.row} of {s.n_ctrl} control periods ran (the control "
                                               "callback was not called; did the controller call "
                                               "mujoco.set_mjcb_control?)"), "controller"
    return s.result(status, message, time.perf_counter() - wall0, ended_by=ended_by)
