"""Any controller plug-in as a policy of ``tt3000/ArmTracking-v0``: observations in, its torques out.

:class:`ControllerPolicy` configures the controller with the environment's ArmInfo (what
``tt3000 run`` gives it), resets it with the episode's initial true state as the runner does, and
on every call turns the observation back into the ``JointState`` and ``Reference`` of that control
period and returns ``update``'s torque, with t = k x control_dt at the k-th call since ``reset``.
Imports neither gymnasium nor MuJoCo.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from tt3000.controllers.base import ArmInfo, ConfigError, JointState, Reference
from tt3000.controllers.policy import OBSERVATION_LABELS
from tt3000.runner.config.errors import InputError
from tt3000.runner.config.registry import controller_instance

N_OBS = len(OBSERVATION_LABELS)


def _arm_of(env_or_arm: Any) -> tuple[ArmInfo, Any]:
    """(the ArmInfo, the unwrapped environment or None)."""
    if isinstance(env_or_arm, ArmInfo):
        return env_or_arm, None
    env = getattr(env_or_arm, "unwrapped", env_or_arm)
    arm = getattr(env, "arm_info", None)
    if not isinstance(arm, ArmInfo):
        raise InputError(f"env: expected a tt3000/ArmTracking-v0 environment (or an ArmInfo), got "
                         f"{type(env_or_arm).__name__}")
    if not getattr(env, "exact", False):
        raise InputError("env: a controller as a policy needs the exact mode, gymnasium.make(..., action='torque', "
                         "observation_dtype='float64') with decimation 1 and no base_controller (it returns N m "
                         "for every control period and reads float64 observations)")
    return arm, env


class ControllerPolicy:
    """A controller as a policy: ``policy(obs) -> tau`` (2,) N m, for one environment.

    controller: a registered name or spec (``"pd"``, ``"module:Class"``, ``"path/file.py:Class"``), a
    controller class (constructed with ``params``) or an instance (``params`` must be empty).
    env: the environment in the exact mode (``action="torque"``, ``observation_dtype="float64"``;
    its ``unwrapped.arm_info`` is used, and the controller's telemetry is logged into its episode, as
    the runner logs it) or an ArmInfo.  Call ``reset(obs, info)`` with what
    ``env.reset`` returned at the start of every episode, then ``policy(obs)`` once per step.
    """

    def __init__(self, controller: Any, env: Any, /, **params: Any) -> None:
        arm, self._env = _arm_of(env)
        instance, name, _origin = controller_instance(controller, params)
        try:
            instance.configure(arm)
        except (ConfigError, ValueError) as exc:
            raise InputError(f"controller {name!r}: {exc}") from None
        self.controller, self.name, self.arm = instance, name, arm
        self.dt = float(arm.control_dt)
        self._k: int | None = None
        self._telemetry: Mapping[str, Any] = {}

    def reset(self, obs: np.ndarray | None = None, info: Mapping[str, Any] | None = None) -> None:
        """Start of an episode: the controller's ``reset(t0, state)`` with the runner's initial state.

        The runner resets a controller with the true state at t = 0 (``info["q_true"]``,
        ``info["qd_true"]`` of ``env.reset``); without info, the observation's measured q, qd (the
        same when the scenario has no sensor noise).
        """
        if info is not None and "q_true" in info and "qd_true" in info:
            q, qd = info["q_true"], info["qd_true"]
        elif obs is not None:
            o = self._check(obs)
            q, qd = o[0:2], o[2:4]
        else:
            raise InputError("reset: give the observation and/or the info that env.reset() returned")
        t0 = float(info.get("t", 0.0)) if info is not None else 0.0
        self.controller.reset(t0, JointState(q, qd))
        self._t0 = t0
        self._k = 0

    def _check(self, obs: Any) -> np.ndarray:
        o = np.asarray(obs, dtype=float)
        if o.shape != (N_OBS,):
            raise InputError(f"obs: expected the observation of shape ({N_OBS},), got {o.shape}")
        return o

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """The controller's torques (2,) N m for this control period's observation."""
        if self._k is None:
            raise RuntimeError(f"ControllerPolicy({self.name!r}): call reset(obs, info) at the start of the episode")
        o = self._check(obs)
        t = self._t0 + self._k * self.dt if self._t0 else self._k * self.dt
        tau = self.controller.update(t, self.dt, JointState(o[0:2], o[2:4]), Reference(o[4:6], o[6:8], o[8:10]))
        self._telemetry = self.controller.telemetry()
        if self._env is not None:
            self._env.log_telemetry(self._telemetry)  # the run's tel:* columns and telemetry metrics
        self._k += 1
        return np.asarray(tau, dtype=float)

    def telemetry(self) -> Mapping[str, Any]:
        """The controller's telemetry after the last call."""
        return self._telemetry
