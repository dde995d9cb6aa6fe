"""Linear active disturbance rejection control (Gao 2003; Han 2009), one extended state observer per joint.

Each joint is treated as qdd_i = f_i + b0_i u_i, with f_i everything else (coupling, friction,
disturbance, model error).  A third-order ESO on the measured position estimates (q_i, qd_i, f_i), its
error poles at -w_o (triple: gains 3 w_o, 3 w_o^2, w_o^3, Gao's bandwidth parameterisation), and

    u = w_c^2 (q_m - z1) + 2 w_c (qd_m - z2) + qdd_m - z3,   tau = u / b0   (or M0(q) u: b0 = 'matrix')

Sampled at the control period: by default the exact (ZOH) discrete model with a current estimator whose
error poles are exp(-w_o dt) (triple); 'euler' integrates the continuous ESO by explicit Euler (poles at
1 - w_o dt, stable for w_o dt < 2).  The default b0 = 'matrix' decouples the joints with eq. 4.2's M(q)
(eigenvalues floored), a deviation from Gao's per-joint constant b0 that the arm's coupling needs.
Equations, deviations from the sources, measurements: docs/ladrc.md.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from tt3000.controllers.base import ArmInfo, ConfigError, ControllerBase, JointState, Param, Reference
from tt3000.controllers.computed_torque import _eigen_floor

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
        "wc": Param(60.0, "controller bandwidth w_c, rad/s: kp = w_c^2, kd = 2 w_c (one or per joint)",
                    kind="vector", low=0.0, high=1e4, tune=(5.0, 150.0)),
        "wo": Param(800.0, "observer bandwidth w_o, rad/s: ESO poles at -w_o, triple (one or per joint)",
                    kind="vector", low=1e-3, high=1e5, tune=(30.0, 3000.0)),
        "discretisation": Param("zoh", "ESO in discrete time: 'zoh' (exact model, current estimator, poles "
                                "exp(-w_o dt)) or 'euler' (continuous ESO by explicit Euler, needs w_o dt < 2)",
                                kind="str", choices=("zoh", "euler")),
        "b0": Param("matrix", "b0 = 1 / inertia: 'constant' (nominal M diagonal at q2 = b0_q2, as Gao), "
                    "'online' (nominal M(q) diagonal at the measured q) or 'matrix' (tau = M_hat(q) (u0 - z3), "
                    "the nominal M(q) with its eigenvalues floored: decoupling); floored at inertia_floor",
                    kind="str", choices=("constant", "online", "matrix")),
        "b0_q2": Param(math.pi / 4.0, "q2 at which the nominal M diagonal gives a constant b0, rad",
                       low=-math.pi, high=math.pi),
        "b0_scale": Param(1.0, "factor on the nominal inertia used for b0 (b0 = 1 / (b0_scale M_ii)), dimensionless",
                          low=0.05, high=20.0, tune=(0.5, 3.0)),
        "inertia_floor": Param(0.05, "lower bound of the inertia M_ii (or of M_hat's eigenvalues, 'matrix') used "
                               "for b0, kg m^2 (eq. 4.2's M is indefinite for |q2| < 25.4 deg)", low=1e-4, high=10.0),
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
        self._online = self.p["b0"] != "constant"
        self._matrix = self.p["b0"] == "matrix"
        self.M0 = np.eye(n)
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
        M = self._model.mass_matrix(q) * self._scale
        if self.p["b0"] == "matrix":
            self.M0 = _eigen_floor(M, self._floor)
            return 1.0 / np.diag(self.M0)
        return 1.0 / np.maximum(np.diag(M), self._floor)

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
        if self._matrix:
            v = u0 - z[2]
            tau = self.M0 @ v
            if self._limit is not None:  # the ESO must see the torque actually applied
                tau = np.clip(tau, -self._limit, self._limit)
                v = np.linalg.solve(self.M0, tau)
        else:
            tau = (u0 - z[2]) / b0
            if self._limit is not None:
                tau = np.clip(tau, -self._limit, self._limit)
            v = b0 * tau
        a = z[2] + v  # the acceleration the model predicts over the period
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
        f = self.M0 @ z[2] if self._matrix else z[2] / self.b0
        return {"z1": z[0].copy(), "z2": z[1].copy(), "z3": z[2].copy(), "f_torque": f,
                "b0": self.b0.copy()}
