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
from tt3000.controllers.linalg import floor_sym2

__all__ = ["LADRC", "current_estimator_gains", "euler_gains", "reduced_gains"]


def current_estimator_gains(w_o: np.ndarray, dt: float) -> np.ndarray:
    """Gains (3, n) of the ZOH current estimator whose error matrix Phi (I - L H) has the triple pole exp(-w_o dt).

    The closed form of Miklosovic, Radke and Gao (ACC 2006) for the third-order ESO.
    """
    beta = np.exp(-np.asarray(w_o, dtype=float) * dt)
    return np.array([1.0 - beta**3, 1.5 * (1.0 - beta) ** 2 * (1.0 + beta) / dt, (1.0 - beta) ** 3 / (dt * dt)])


def reduced_gains(w_o: np.ndarray, dt: float, euler: bool) -> np.ndarray:
    """Gains (3, n) of the reduced-order ESO on (qd, f) from the measured velocity (row 0, position, is 0).

    Error poles at -w_o (double): continuous (2 w_o, w_o^2) for 'euler'; for 'zoh' the current estimator
    (1 - beta^2, (1 - beta)^2 / dt), beta = exp(-w_o dt), whose error matrix has the double pole beta.
    """
    w = np.asarray(w_o, dtype=float)
    if euler:
        return np.array([np.zeros_like(w), 2.0 * w, w * w])
    beta = np.exp(-w * dt)
    return np.array([np.zeros_like(w), 1.0 - beta**2, (1.0 - beta) ** 2 / dt])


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
        "eso": Param("full", "'full': third-order ESO on the measured position (Gao); 'reduced': second-order ESO "
                     "on (qd, f) from the measured velocity, the position measured", kind="str",
                     choices=("full", "reduced")),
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
                          low=0.05, high=20.0, tune=(0.2, 2.0)),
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
        self._kp, self._kd = tuple(self.kp.tolist()), tuple(self.kd.tolist())
        self._euler = self.p["discretisation"] == "euler"
        self._reduced = self.p["eso"] == "reduced"
        self._online = self.p["b0"] != "constant"
        self._matrix = self.p["b0"] == "matrix"
        nom = arm.nominal
        sc = self.p["b0_scale"]
        self._a = (sc * nom.a1, sc * nom.a2, sc * nom.a3, sc * nom.a4)
        self._floor = self.p["inertia_floor"]
        self._set_inertia(self.p["b0_q2"])
        lim = np.asarray(arm.torque_limit, dtype=float)
        self._limit = tuple(lim.tolist()) if np.any(np.isfinite(lim)) else None
        self._set_dt(arm.control_dt)
        self._zl = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]  # per joint (z1, z2, z3): the prediction for this period
        self._zcl = [list(z) for z in self._zl]  # the estimate the last torque was computed from

    def _set_inertia(self, q2: float) -> None:
        """The inertia the input gain is built from, at q2: M0 (matrix) or diag(M_hat) floored; b0, M0 arrays."""
        a1, a2, a3, a4 = self._a
        c = math.cos(q2)
        m11, m12, m22 = a1 + 2.0 * a3 * c, a2 + a3 * c, a4
        fl = self._floor
        if self._matrix:
            m11, m12, m22 = floor_sym2(m11, m12, m22, fl)
        else:
            m11, m12, m22 = max(m11, fl), 0.0, max(m22, fl)
        self._m = (m11, m12, m22)
        self.M0 = np.array([[m11, m12], [m12, m22]])
        self.b0 = np.array([1.0 / m11, 1.0 / m22])

    def _set_dt(self, dt: float) -> None:
        if self._euler and np.any(self.wo * dt >= 2.0):
            raise ConfigError(f"parameter 'wo': the Euler ESO is unstable for w_o dt >= 2 (w_o = {self.wo.tolist()} "
                              f"rad/s, dt = {dt:g} s); lower wo below {2.0 / dt:g} or use discretisation = 'zoh'")
        self._dt = dt
        if self._reduced:
            self.L = reduced_gains(self.wo, dt, self._euler)
        else:
            self.L = euler_gains(self.wo) if self._euler else current_estimator_gains(self.wo, dt)
        self._Ll = [tuple(self.L[:, i].tolist()) for i in range(2)]

    @property
    def z(self) -> np.ndarray:
        """The observer's prediction for the next period, (3, n): rows z1 (rad), z2 (rad/s), z3 (rad/s^2)."""
        return np.array(self._zl).T

    def reset(self, t: float, state: JointState) -> None:
        # Initial estimate: the measured position and velocity, no disturbance.
        q, qd = state.q.tolist(), state.qd.tolist()
        self._zl = [[q[i], qd[i], 0.0] for i in range(2)]
        self._zcl = [list(z) for z in self._zl]
        if self._online:
            self._set_inertia(q[1])

    def update(self, t: float, dt: float, state: JointState, ref: Reference) -> np.ndarray:
        if dt != self._dt:
            self._set_dt(dt)
        q, qd = state.q.tolist(), state.qd.tolist()
        if self._online:
            self._set_inertia(q[1])
        qm, qdm, qddm = ref.q_m.tolist(), ref.qd_m.tolist(), ref.qdd_m.tolist()
        euler, reduced = self._euler, self._reduced
        zc, innov, u = [], [0.0, 0.0], [0.0, 0.0]
        for i in range(2):
            z1, z2, z3 = self._zl[i]
            l1, l2, l3 = self._Ll[i]
            if reduced:  # the velocity is the measurement, the position is taken as measured
                e = qd[i] - z2
                z1 = q[i]
            else:
                e = q[i] - z1
            if not euler:  # current estimator: correct the prediction with this period's measurement
                z1, z2, z3 = z1 + l1 * e, z2 + l2 * e, z3 + l3 * e
            innov[i] = e
            zc.append([z1, z2, z3])
            u[i] = self._kp[i] * (qm[i] - z1) + self._kd[i] * (qdm[i] - z2) + qddm[i] - z3
        m11, m12, m22 = self._m
        tau1 = m11 * u[0] + m12 * u[1]  # M0 u (matrix) or u / b0 (diagonal: m12 = 0)
        tau2 = m12 * u[0] + m22 * u[1]
        v1, v2 = u
        lim = self._limit
        if lim is not None:  # the ESO must see the torque actually applied
            c1, c2 = min(max(tau1, -lim[0]), lim[0]), min(max(tau2, -lim[1]), lim[1])
            if c1 != tau1 or c2 != tau2:
                tau1, tau2 = c1, c2
                det = m11 * m22 - m12 * m12
                v1, v2 = (m22 * tau1 - m12 * tau2) / det, (m11 * tau2 - m12 * tau1) / det
        for i, v in ((0, v1), (1, v2)):
            z1, z2, z3 = zc[i]
            l1, l2, l3 = self._Ll[i]
            acc = z3 + v  # the acceleration the model predicts over the period
            if euler:
                e = innov[i]
                self._zl[i] = [z1 + dt * (z2 + l1 * e), z2 + dt * (acc + l2 * e), z3 + dt * l3 * e]
            else:
                self._zl[i] = [z1 + dt * z2 + 0.5 * dt * dt * acc, z2 + dt * acc, z3]
        self._zcl = zc
        return np.array([tau1, tau2])

    def telemetry(self) -> dict[str, Any]:
        (a1, a2, a3), (b1, b2, b3) = self._zcl
        m11, m12, m22 = self._m
        return {"z1": np.array([a1, b1]), "z2": np.array([a2, b2]), "z3": np.array([a3, b3]),
                "f_torque": np.array([m11 * a3 + m12 * b3, m12 * a3 + m22 * b3]), "b0": self.b0.copy()}
