"""``tt3000/ArmTracking-v0``: the plant, scenario and loop of ``tt3000 run`` as a Gymnasium environment.

One ``step`` is ``decimation`` control periods (default 1): the action is turned into joint torques
(by default a normalised action in [-1, 1] times ``action_scale``; ``action="torque"`` takes N m as
they are), added to a base controller's torque in residual mode, applied through the scenario's
drive (delay, saturation) and held while the physics steps through each period, as the runner holds
a controller's output.  The environment drives the runner's own
:class:`~tt3000.runner.sim.loop.Session` (sensor noise, divergence checks, payload switches, the
logged rows), so an episode is a ``tt3000 run`` with the policy in the controller's place: the same
rows, the same metrics.  docs/gym.md is the reference (spaces, reward, seeding, info, rendering).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding

from tt3000 import models
from tt3000.controllers.base import ArmInfo
from tt3000.controllers.policy import OBSERVATION_LABELS, observation
from tt3000.runner.config.errors import InputError
from tt3000.runner.config.scenario import Scenario, load_scenario
from tt3000.runner.results.metrics import run_metrics
from tt3000.runner.sim.loop import Callbacks, Session, Stop
from tt3000.runner.sim.plant import Plant
from tt3000.runner.sim.reference import Trajectory
from tt3000.runner.sim.result import SimResult

#: Action bound (N m) of a joint whose scenario sets no torque limit.  The built-in controllers'
#: largest command on `paper` is 1544 N m (IAFC's initial transient); actions beyond the bound are
#: still applied as given (the bound is for samplers and normalisers, not a saturation).
DEFAULT_TORQUE_BOUND = 2000.0
#: How far past a hard stop q goes per N m pressed against it (rad/(N m)): the model's joint limits
#: are soft constraints.  Measured from rest at constant torque into each stop (any integrator, 3 s,
#: max_velocity out of the way): 0.05 rad at 50 N m, 0.23 at 200, 0.54 at 500, 1.68 at 2000 N m.
STOP_COMPLIANCE = 1.2e-3
#: The observation bounds of q and qd include this many standard deviations of the sensor noise.
NOISE_SIGMAS = 8.0
#: Largest scenario seed (the scenario key 'seed' allows 0 .. 2**63 - 1).
MAX_SEED = 2**63 - 1
#: Torque (N m) of a normalised action of 1 on a joint whose scenario sets no torque limit (where it
#: sets one, the limit).  Slotine-Li's largest command on `paper` is 378 N m; the study's start
#: (1 rad error on T2) is the largest transient of the suite.
DEFAULT_ACTION_SCALE = 400.0
#: The action modes: a normalised float32 action in [-1, 1], or joint torques in N m (float64, exact).
ACTION_MODES = ("normalized", "torque")
OBSERVATION_DTYPES = {"float32": np.float32, "float64": np.float64}
#: Episode length registered with Gymnasium (max_episode_steps): `paper`'s 10 s at one step per period.
MAX_EPISODE_STEPS = 10_000
#: Largest decimation (control periods per step).
MAX_DECIMATION = 1000


def _weight_matrix(value: Any) -> np.ndarray:
    """error_weight as a (2, 2) symmetric positive semi-definite matrix; InputError naming it."""
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"error_weight: expected a number, 2 numbers (a diagonal) or a 2 x 2 matrix, got {value!r}") from None
    if a.ndim == 0:
        a = np.eye(2) * float(a)
    elif a.shape == (2,):
        a = np.diag(a)
    if a.shape != (2, 2) or not np.all(np.isfinite(a)):
        raise InputError(f"error_weight: expected a finite number, 2 numbers (a diagonal) or a 2 x 2 matrix (1/rad^2), "
                         f"got {value!r}")
    if not np.array_equal(a, a.T) or np.linalg.eigvalsh(a).min() < 0.0:
        raise InputError(f"error_weight: {a.tolist()} is not symmetric positive semi-definite")
    return a


def _nonneg(name: str, value: Any, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not math.isfinite(float(value)) or float(value) < 0.0:
        raise InputError(f"{name}: expected a finite number >= 0 ({unit}), got {value!r}")
    return float(value)


def _scale(value: Any) -> np.ndarray:
    """action_scale as (2,) N m > 0: a number or one per joint; InputError naming it."""
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        a = None
    if a is not None and a.ndim == 0:
        a = np.full(2, float(a))
    if a is None or a.shape != (2,) or not np.all(np.isfinite(a)) or np.any(a <= 0.0) or isinstance(value, bool):
        raise InputError(f"action_scale: expected a number > 0 or 2 of them (N m per joint at action 1), got {value!r}")
    return a


class ArmTrackingEnv(gymnasium.Env):
    """The TT-3000 tracking task of a scenario, ``decimation`` control periods per step.

    scenario: a built-in name, a TOML path or a Scenario; overrides: dotted scenario keys, as
    ``--set`` takes them.  action: "normalized" (default: float32 in [-1, 1], clipped, times
    ``action_scale`` N m per joint) or "torque" (N m, float64, applied as given: the exact mode);
    observation_dtype: "float32" (default) or "float64".  decimation: control periods per step (the
    action is held; the loop stays at the scenario's rate).  base_controller (a registered name or
    spec) and base_params: residual mode, the action adds to that controller's torque, computed
    every control period.  error_weight (W, 1/rad^2: a number, a diagonal or a 2 x 2 matrix) and
    torque_weight (c, 1/(N m)^2) price the reward r = -(e^T W e) - c tau^T tau per period; divergence_cost
    (default: W's cost of a pi rad error on both joints) is charged once per control period left when
    the run diverges.  torque_bound (N m): the torque-mode action space's bound where the scenario
    sets no torque limit.  controller_name: how the metrics name the policy (their ``controller`` key).
    render_mode "rgb_array" renders the arm with MuJoCo's Renderer (width x height pixels).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 1000}

    def __init__(
        self,
        scenario: str | Path | Scenario = "paper",
        overrides: dict[str, Any] | None = None,
        *,
        action: str = "normalized",
        action_scale: Any = None,
        observation_dtype: str = "float32",
        decimation: int = 1,
        base_controller: Any = None,
        base_params: dict[str, Any] | None = None,
        error_weight: Any = 1.0,
        torque_weight: float = 1e-8,
        divergence_cost: float | None = None,
        torque_bound: float = DEFAULT_TORQUE_BOUND,
        controller_name: str = "policy",
        render_mode: str | None = None,
        width: int = 480,
        height: int = 480,
    ) -> None:
        super().__init__()
        if render_mode not in (None, "rgb_array"):
            raise InputError(f"render_mode: {render_mode!r} is not supported; use 'rgb_array' (MuJoCo's offscreen "
                             "Renderer) or None")
        if action not in ACTION_MODES:
            raise InputError(f"action: expected one of {', '.join(map(repr, ACTION_MODES))}, got {action!r}")
        if observation_dtype not in OBSERVATION_DTYPES:
            raise InputError(f"observation_dtype: expected 'float32' or 'float64', got {observation_dtype!r}")
        if isinstance(decimation, bool) or not isinstance(decimation, (int, np.integer)) \
                or not 1 <= int(decimation) <= MAX_DECIMATION:
            raise InputError(f"decimation: expected an integer in 1 .. {MAX_DECIMATION} (control periods per step), "
                             f"got {decimation!r}")
        if overrides is not None and not isinstance(overrides, dict):
            raise InputError(f"overrides: expected a dict of dotted scenario keys, got {type(overrides).__name__}")
        if isinstance(scenario, Scenario):
            sc = scenario.with_overrides(overrides) if overrides else scenario
        elif isinstance(scenario, (str, Path)):
            sc = load_scenario(scenario, dict(overrides or {}))
        else:
            raise InputError(f"scenario: expected a built-in name, a .toml path or a Scenario, got {type(scenario).__name__}")
        if not isinstance(controller_name, str) or not controller_name.strip():
            raise InputError(f"controller_name: expected a non-empty string, got {controller_name!r}")
        self.scenario = sc
        self.error_weight = _weight_matrix(error_weight)
        self._w = (float(self.error_weight[0, 0]), float(self.error_weight[0, 1]), float(self.error_weight[1, 1]))
        self.torque_weight = _nonneg("torque_weight", torque_weight, "1/(N m)^2")
        bound = _nonneg("torque_bound", torque_bound, "N m")
        if bound == 0.0:
            raise InputError("torque_bound: expected a number > 0 (N m), got 0")
        if divergence_cost is None:
            divergence_cost = float(np.abs(self.error_weight).sum()) * math.pi**2
        self.divergence_cost = _nonneg("divergence_cost", divergence_cost, "reward units per control period")
        self.controller_name = controller_name
        self.render_mode = render_mode
        self.action_mode = action
        self.observation_dtype = OBSERVATION_DTYPES[observation_dtype]
        self.decimation = int(decimation)

        self.plant = Plant(sc)
        self.arm_info: ArmInfo = self.plant.arm_info()
        self.control_dt = float(sc.control_dt)
        self.n_control = sc.n_control
        #: Steps of an episode that does not diverge (the last one may hold fewer periods).
        self.episode_steps = -(-self.n_control // self.decimation)
        self.metadata = {**type(self).metadata, "render_fps": max(1, round(1.0 / (self.control_dt * self.decimation)))}
        limit = np.array(sc.limits.torque, dtype=float)
        self.torque_bound = np.where(np.isfinite(limit), limit, bound)
        if action_scale is None:
            scale = np.where(np.isfinite(limit), limit, DEFAULT_ACTION_SCALE)
        else:
            scale = _scale(action_scale)
        self.action_scale = scale
        self.action_scale.flags.writeable = False
        if action == "torque":
            if action_scale is not None:
                raise InputError("action_scale: only for action='normalized' (action='torque' takes N m as given)")
            self.action_space = spaces.Box(-self.torque_bound, self.torque_bound, shape=(2,), dtype=np.float64)
        else:
            self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        bounds_torque = self.torque_bound if action == "torque" else scale
        self._base = None
        if base_controller is not None:
            from tt3000.runner.envs.bridge import ControllerPolicy

            self._base = ControllerPolicy(base_controller, self.arm_info, **dict(base_params or {}))
            bounds_torque = np.maximum(bounds_torque, self.torque_bound)  # the base's own torque is unbounded
        elif base_params:
            raise InputError("base_params: give base_controller too (the residual mode's base controller)")
        low, high = self.observation_bounds(sc, bounds_torque)
        self.observation_space = spaces.Box(low.astype(self.observation_dtype), high.astype(self.observation_dtype),
                                            shape=(len(OBSERVATION_LABELS),), dtype=self.observation_dtype)

        self._session: Session | None = None
        self._obs: np.ndarray | None = None
        self._over = True
        self._pending_tel: Any = None
        self._wall0 = 0.0
        self._policy_time = 0.0
        self._step_end = 0.0
        self.last_result: SimResult | None = None
        self._renderer: Any = None
        self._camera: Any = None
        self._size = self._render_size(width, height)  # the renderer itself opens at the first render()

    @property
    def exact(self) -> bool:
        """True in the exact mode: torques in N m, float64 observations, one period per step, no base."""
        return (self.action_mode == "torque" and self.observation_dtype is np.float64 and self.decimation == 1
                and self._base is None)

    # -- spaces -----------------------------------------------------------------------------------

    @staticmethod
    def observation_bounds(sc: Scenario, torque_bound: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) of the observation (10,): joint ranges, max_velocity and the reference's extremes.

        q: models.joint_ranges() widened by STOP_COMPLIANCE x torque_bound (how far the soft hard stops
        give under the largest action) and NOISE_SIGMAS x q_std;
        qd: +-(max_velocity + NOISE_SIGMAS x qd_std) (a larger true |qd| ends the run as diverged);
        q_m, qd_m, qdd_m: the scenario's reference, exactly (cosine: q_m between 0 and 2 A, |qd_m| <= A w,
        |qdd_m| <= A w^2; hold: q0 and zeros).
        """
        lo, hi = (np.array(v, dtype=float) for v in models.joint_ranges())
        q_std = np.array(sc.noise.q_std, dtype=float)
        qd_std = np.array(sc.noise.qd_std, dtype=float)
        margin = STOP_COMPLIANCE * np.asarray(torque_bound, dtype=float) + NOISE_SIGMAS * q_std
        q_lo, q_hi = lo - margin, hi + margin
        v = float(sc.max_velocity) + NOISE_SIGMAS * qd_std
        ref = sc.reference
        if ref.kind == "hold":
            q0 = np.array(sc.q0, dtype=float)
            m_lo = m_hi = q0
            v_m = a_m = np.zeros(2)
        else:
            a = np.radians(np.array(ref.amplitude_deg, dtype=float))
            w = 2.0 * math.pi * float(ref.frequency_hz)
            m_lo, m_hi = np.minimum(0.0, 2.0 * a), np.maximum(0.0, 2.0 * a)
            v_m, a_m = np.abs(a * w), np.abs(a * w**2)
        low = np.concatenate((q_lo, -v, m_lo, -v_m, -a_m))
        high = np.concatenate((q_hi, v, m_hi, v_m, a_m))
        return low, high

    # -- the episode ----------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode at the scenario's initial state; (observation of row 0, info).

        seed: this episode's scenario seed (the same noise as ``--set seed=SEED``), and the seed of
        the environment's ``np_random``; without it, the first episode takes the scenario's seed (and
        seeds ``np_random`` with it) and each later one draws its seed from ``np_random``: one stream
        per environment, so environments seeded differently never share noise.
        """
        if options:
            raise InputError(f"options: the environment takes no reset options, got {sorted(options)}")
        if seed is not None:
            if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= int(seed) <= MAX_SEED:
                raise InputError(f"seed: expected an integer in 0 .. 2**63 - 1, got {seed!r}")
            episode_seed = int(seed)
            super().reset(seed=episode_seed)
        elif self._np_random is None:
            episode_seed = int(self.scenario.seed)
            self._np_random, self._np_random_seed = seeding.np_random(episode_seed)
        else:
            episode_seed = int(self.np_random.integers(0, MAX_SEED, endpoint=True))
        sc = self.scenario if episode_seed == self.scenario.seed else self.scenario.with_overrides({"seed": episode_seed})
        self.episode_scenario = sc
        s = self._session = Session(sc, self.plant, f"policy '{self.controller_name}'")
        s.reset()
        try:
            t, state, ref = s.observe()
        except Stop as stop:  # a valid scenario starts finite and below max_velocity; kept for safety
            raise InputError(f"scenario: the run cannot start: {stop.message}") from None
        self._obs = observation(state, ref)
        self._over = False
        self._pending_tel = None
        self.last_result = None
        if self._base is not None:
            self._base.reset(None, {"t": t, "q_true": s.q_log[0], "qd_true": s.qd_log[0]})
        self._policy_time = 0.0
        self._wall0 = self._step_end = time.perf_counter()
        info = self._info(t, s.q_log[0], s.qd_log[0])
        info["seed"] = episode_seed
        return self._out(self._obs), info

    def _out(self, obs: np.ndarray) -> np.ndarray:
        return obs.astype(self.observation_dtype) if self.observation_dtype is not np.float64 else obs.copy()

    def _action_torque(self, action: Any) -> np.ndarray:
        """The action as joint torques (2,) N m, before the base controller's; InputError naming 'action'."""
        if self.action_mode == "torque":
            try:
                return self._session.torque(action)
            except Stop as stop:
                raise InputError(f"action: {stop.message}") from None
        try:
            a = np.asarray(action)
        except Exception:  # noqa: BLE001 - whatever the agent gives, the message names it
            a = None
        if a is None or a.dtype.kind not in "fiu" or a.shape != (2,):
            what = type(action).__name__ if a is None else f"{type(action).__name__} of {a.dtype}, shape {a.shape}"
            raise InputError(f"action: expected 2 real numbers in [-1, 1] (normalised torques), got {what}")
        a = a.astype(np.float64)
        if not np.all(np.isfinite(a)):
            raise InputError(f"action: non-finite values {a.tolist()}")
        return np.clip(a, -1.0, 1.0) * self.action_scale

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply ``action`` for ``decimation`` control periods (fewer at the episode's end); Gymnasium's 5-tuple.

        The reward is the sum of the periods' rewards; ``info`` holds its parts.
        """
        s = self._session
        if s is None or self._over:
            raise gymnasium.error.ResetNeeded("the episode is over (or never started): call reset() first")
        now = time.perf_counter()
        tau_a = self._action_torque(action)
        self._policy_time += now - self._step_end
        w00, w01, w11 = self._w
        c = self.torque_weight
        base = self._base
        r_err = r_tau = r_div = 0.0
        periods = 0
        status, message = "", ""
        try:
            for _ in range(self.decimation):
                row = s.row
                if base is not None:
                    tau_b = s.torque(base(self._obs))
                    tel = base.telemetry()
                    tau = tau_b + tau_a
                else:
                    tau = tau_a
                    tel, self._pending_tel = self._pending_tel, None
                e0 = float(s.ref_q[row, 0] - s.q_log[row, 0])
                e1 = float(s.ref_q[row, 1] - s.q_log[row, 1])
                u0, u1 = float(tau[0]), float(tau[1])
                r_err -= w00 * e0 * e0 + 2.0 * w01 * e0 * e1 + w11 * e1 * e1
                r_tau -= c * (u0 * u0 + u1 * u1)
                periods += 1
                s.act(tau)
                s.commit(row, tel)  # the row, with the telemetry a ControllerPolicy (or the base) logged for it
                with Callbacks(s):
                    s.advance(s.spc)
                if s.done:
                    break
                s.apply_switches()
                t, state, ref = s.observe()
                self._obs = observation(state, ref)
        except Stop as stop:
            status, message = stop.status, stop.message
            if s.warned and not s.done:
                # A warning is reported at the next sample, as the runner's loop reports it.
                message = f"MuJoCo warning before t = {s.t_all[s.row]:.4f} s: {s.warned[0]}"
        d, dof = self.plant.data, self.plant.dof
        terminated = bool(status)
        truncated = not terminated and s.done
        if terminated:
            r_div = -self.divergence_cost * (s.n_ctrl - s.row)
            obs = self._out(self._obs)  # the last valid observation: the state that diverged is not one
            info = self._info(float(d.time), d.qpos[dof], d.qvel[dof])
        elif truncated:
            obs = self._out(self._final_observation())
            info = self._info(float(d.time), d.qpos[dof], d.qvel[dof])
            status = "ok"
        else:
            info = self._info(float(s.t_all[s.row]), s.q_log[s.row], s.qd_log[s.row])
            obs = self._out(self._obs)
        reward = r_err + r_tau + r_div
        info.update(reward_error=r_err, reward_torque=r_tau, reward_divergence=r_div, periods=periods)
        if terminated or truncated:
            self._over = True
            info.update(self._summary(status, message))
        self._step_end = time.perf_counter()
        return obs, reward, terminated, truncated, info

    def log_telemetry(self, telemetry: Any) -> None:
        """Log a controller's telemetry for the coming step's row (name -> number or fixed-shape array).

        ControllerPolicy does so after each update, so that the episode's rows and metrics (e.g.
        ``supervisor_duty``, from the telemetry ``supervisor``) are those of the controller's own run.
        """
        s = self._session
        if s is None or self._over:
            raise gymnasium.error.ResetNeeded("the episode is over (or never started): call reset() first")
        if self._base is not None:
            raise InputError("log_telemetry: in residual mode the base controller's telemetry is logged")
        self._pending_tel = telemetry

    def _final_observation(self) -> np.ndarray:
        """The measured state at the end of the last period (t = n_control control periods), clipped to the space.

        It belongs to no row of the time series (the run has ended); the noise drawn for it follows
        every draw of the run, so it changes nothing that was logged.
        """
        s = self._session
        d, dof = self.plant.data, self.plant.dof
        q, qd = d.qpos[dof].copy(), d.qvel[dof].copy()
        s.sensor.measure(q, qd)
        t_end = np.array([self.n_control * self.control_dt])
        q_m, qd_m, qdd_m = (r[0] for r in Trajectory(s.scenario).rows(t_end))
        obs = np.concatenate((q, qd, q_m, qd_m, qdd_m))
        space = self.observation_space
        return np.clip(np.nan_to_num(obs, nan=0.0), space.low, space.high)

    def _info(self, t: float, q: np.ndarray, qd: np.ndarray) -> dict[str, Any]:
        return {"t": float(t), "q_true": np.array(q, dtype=float), "qd_true": np.array(qd, dtype=float)}

    def _summary(self, status: str, message: str) -> dict[str, Any]:
        """The end of an episode: status, message and the run's metrics, as metrics.json holds them."""
        s = self._session
        wall = time.perf_counter() - self._wall0
        result = s.result(status, message, wall)
        result.controller_time = self._policy_time
        sc = s.scenario
        metrics = run_metrics(result, sc, self.controller_name)  # as metrics.json (tests/test_gym.py compares)
        self.last_result = result
        return {"status": status, "message": message, "metrics": metrics}

    def result(self) -> SimResult:
        """The rows of the current episode so far (status "running") or of the last one, as ``tt3000 run`` logs them."""
        s = self._session
        if s is None:
            raise gymnasium.error.ResetNeeded("no episode yet: call reset() first")
        if self.last_result is not None:
            return self.last_result
        return s.result("running", "")

    # -- rendering --------------------------------------------------------------------------------

    def _render_size(self, width: Any, height: Any) -> tuple[int, int]:
        m = self.plant.model
        for name, value, most in (("width", width, int(m.vis.global_.offwidth)),
                                  ("height", height, int(m.vis.global_.offheight))):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 16 <= int(value) <= most:
                raise InputError(f"{name}: expected an integer in 16 .. {most} pixels (the model's offscreen buffer), "
                                 f"got {value!r}")
        return int(width), int(height)

    def _open_renderer(self) -> None:
        import mujoco

        width, height = self._size
        try:
            self._renderer = mujoco.Renderer(self.plant.model, height, width)
        except Exception as exc:  # noqa: BLE001 - no OpenGL backend: say how to get one
            import os

            raise InputError(f"render_mode 'rgb_array': MuJoCo's Renderer cannot start ({type(exc).__name__}: {exc}); "
                             f"it needs an offscreen OpenGL backend: set MUJOCO_GL=egl or MUJOCO_GL=osmesa before "
                             f"importing mujoco (MUJOCO_GL is {os.environ.get('MUJOCO_GL')!r})") from None
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = (0.15, 0.0, 0.35)
        cam.distance, cam.azimuth, cam.elevation = 1.9, 90.0, -55.0
        self._camera = cam

    def render(self) -> np.ndarray | None:
        """The arm as it is now, an RGB image (height, width, 3) uint8 (render_mode 'rgb_array'); else None."""
        if self.render_mode is None:
            gymnasium.logger.warn("render(): the environment was made without render_mode='rgb_array'")
            return None
        if self._renderer is None:
            self._open_renderer()
        self._renderer.update_scene(self.plant.data, camera=self._camera)
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()
