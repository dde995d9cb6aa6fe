"""Linear active disturbance rejection control (Gao 2003; Han 2009), one extended state observer per joint.

Each joint is treated as qdd_i = f_i + b0_i tau_i, with f_i everything else (coupling, friction,
disturbance, model error).  A third-order ESO on the measured position estimates (q_i, qd_i, f_i):

    ESO error poles at -w_o (triple), i.e. gains (3 w_o, 3 w_o^2, w_o^3) (bandwidth parameterisation)
    u0 = w_c^2 (q_m - z1) + 2 w_c (qd_m - z2) + qdd_m,   tau = (u0 - z3) / b0

Sampled at the control period: by default the exact (ZOH) discrete model with a current estimator whose
error poles are exp(-w_o dt) (triple); 'euler' integrates the continuous ESO by explicit Euler (poles at
1 - w_o dt, stable for w_o dt < 2).  Equations, deviations from the sources, measurements: docs/ladrc.md.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from tt3000.controllers.base import ArmInfo, ConfigError, ControllerBase, JointState, Param, Reference

__all__ = ["LADRC", "current_estimator_gains", "euler_gains"]


def current_estimator_gains(w_o: np.ndarray, dt: float) -> np.ndarray:
    """Gains (3, n) of the ZOH current estimator whose error matrix Phi (I - L H) has the triple pole exp(-w_o dt).

    The closed form of Miklosovic, Radke and Gao (ACC 2006) for the third-order ESO.
    """
    beta = np.exp(-np.asarray(w_o, dtype=float) * dt)
    return np.array([1.0 - beta**3, 1.5 * (1.0 - beta) ** 2 * (1.0 + beta) / dt, (1.0 - beta) ** 3 / (dt * dt)])


def euler_gains(w_o: np.ndarray) -> np.ndarray:
    """Gao's continuous gains (3 w_o, 3 w_o^2, w_o^3), (3, n): the ESO error poles at -w_o (triple)."""
    w = np.asarray(w_o, dtype=float)
    return np.array([3.0 * w, 3.0 * w * w, w**3])


class LADRC(ControllerBase):
    """Linear ADRC: per-joint third-order ESO on position, bandwidth-parameterised gains."""

    name = "ladrc"
    description = "linear ADRC (Gao): per-joint extended state observer, bandwidth-parameterised gains"
    params: ClassVar[dict[str, Param]] = {
        "wc": Param(40.0, "controller bandwidth w_c, rad/s: kp = w_c^2, kd = 2 w_c (one or per joint)",
                    kind="vector", low=0.0, high=1e4, tune=(5.0, 150.0)),
        "wo": Param(400.0, "observer bandwidth w_o, rad/s: ESO poles at -w_o, triple (one or per joint)",
                    kind="vector", low=1e-3, high=1e5, tune=(30.0, 3000.0)),
        "discretisation": Param("zoh", "ESO in discrete time: 'zoh' (exact model, current estimator, poles "
                                "exp(-w_o dt)) or 'euler' (continuous ESO by explicit Euler, needs w_o dt < 2)",
                                kind="str", choices=("zoh", "euler")),
        "b0": Param("constant", "b0 = 1 / inertia: 'constant' (nominal M diagonal at q2 = b0_q2, as Gao) or "
                    "'online' (nominal M(q) diagonal at the measured q, floored at inertia_floor)",
                    kind="str", choices=("constant", "online")),
        "b0_q2": Param(math.pi / 4.0, "q2 at which the nominal M diagonal gives a constant b0, rad",
                       low=-math.pi, high=math.pi),
        "b0_scale": Param(1.0, "factor on the nominal inertia used for b0 (b0 = 1 / (b0_scale M_ii)), dimensionless",
                          low=0.05, high=20.0, tune=(0.5, 3.0)),
        "inertia_floor": Param(0.05, "lower bound of the inertia M_ii used for b0, kg m^2 (eq. 4.2's M11 can "
                               "reach -0.02 at q2 = 180 deg)", low=1e-4, high=10.0),
    }

    def __init__(self, **params: Any) -> None:
        super().__init__(**params)
        self._dt = math.nan

    def configure(self, arm: ArmInfo) -> None:
        super().configure(arm)
        if arm.n != 2:
            raise ConfigError(f"LADRC: b0 comes from the two-link eq. 4.2 model (2 joints), got {arm.n}")
        n = arm.n
        self.wc = self.vector("wc", n)
        self.wo = self.vector("wo", n)
        self.kp = self.wc * self.wc
        self.kd = 2.0 * self.wc
        self._euler = self.p["discretisation"] == "euler"
        self._online = self.p["b0"] == "online"
        self._model = arm.nominal
        self._scale = self.p["b0_scale"]
        self._floor = self.p["inertia_floor"]
        self.b0 = self._b0(np.array([0.0, self.p["b0_q2"]]))
        lim = np.asarray(arm.torque_limit, dtype=float)
        self._limit = lim if np.any(np.isfinite(lim)) else None
        self._set_dt(arm.control_dt)
        self.z = np.zeros((3, n))
        self._zc = self.z
        self._tau = np.zeros(n)

    def _b0(self, q: np.ndarray) -> np.ndarray:
        inertia = np.diag(self._model.mass_matrix(q)) * self._scale
        return 1.0 / np.maximum(inertia, self._floor)

    def _set_dt(self, dt: float) -> None:
        if self._euler and np.any(self.wo * dt >= 2.0):
            raise ConfigError(f"parameter 'wo': the Euler ESO is unstable for w_o dt >= 2 (w_o = {self.wo.tolist()} "
                              f"rad/s, dt = {dt:g} s); lower wo below {2.0 / dt:g} or use discretisation = 'zoh'")
        self._dt = dt
        self.L = euler_gains(self.wo) if self._euler else current_estimator_gains(self.wo, dt)

    def reset(self, t: float, state: JointState) -> None:
        # Initial estimate: the measured position and velocity, no disturbance.
        self.z = np.array([state.q, state.qd, np.zeros_like(state.q)], dtype=float)
        self._tau = np.zeros_like(self.z[0])
        self._zc = self.z
        if self._online:
            self.b0 = self._b0(state.q)

    def update(self, t: float, dt: float, state: JointState, ref: Reference) -> np.ndarray:
        if dt != self._dt:
            self._set_dt(dt)
        if self._online:
            self.b0 = self._b0(state.q)
        b0, L, z = self.b0, self.L, self.z
        innov = state.q - z[0]
        if not self._euler:  # current estimator: correct the prediction with this period's measurement
            z = z + L * innov
        u0 = self.kp * (ref.q_m - z[0]) + self.kd * (ref.qd_m - z[1]) + ref.qdd_m
        tau = (u0 - z[2]) / b0
        if self._limit is not None:  # the ESO must see the torque actually applied
            tau = np.clip(tau, -self._limit, self._limit)
        a = z[2] + b0 * tau  # the acceleration the model predicts over the period
        if self._euler:
            nz = np.array([z[0] + dt * (z[1] + L[0] * innov), z[1] + dt * (a + L[1] * innov), z[2] + dt * L[2] * innov])
        else:
            nz = np.array([z[0] + dt * z[1] + 0.5 * dt * dt * a, z[1] + dt * a, z[2]])
        self._zc = z  # the estimate this period's torque was computed from
        self.z = nz
        self._tau = tau
        return tau

    def telemetry(self) -> dict[str, Any]:
        z = self._zc
        return {"z1": z[0].copy(), "z2": z[1].copy(), "z3": z[2].copy(), "f_torque": z[2] / self.b0,
                "b0": self.b0.copy()}
