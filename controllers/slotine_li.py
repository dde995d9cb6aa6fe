"""Slotine and Li's adaptive controller for the two revolute axes of the TT-3000.

    s = e_dot + Lambda e,   tau = Y(q, qd, qr_dot, qr_dd) a_hat - K_D s,   a_hat_dot = -Gamma Y^T s

with e = q - q_m and, by default, 12 parameters (inertia b1..b4 and the asymmetric friction of each
joint), so that the plant has an exact parameter vector; ``regressor`` = "symmetric" (8: symmetric
viscous and Coulomb friction) or "rigid" (4: the textbook rigid-body regressor) give it less
structure.  Integrated once per control period, with a box projection from designer knowledge.
The design, the gains and the measurements: docs/slotine_li.md.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from tt3000.controllers.base import ArmInfo, ConfigError, ControllerBase, JointState, Param, Reference
from tt3000.controllers.structure import STRUCTURES, symmetric_coefficients

__all__ = ["PARAM_NAMES", "REGRESSOR_PARAMS", "SlotineLi", "mass_matrix", "regressor"]

#: Names of the 12 parameters of the exact regressor, in the order of a_hat and of the regressor columns.
PARAM_NAMES: tuple[str, ...] = (
    "b1", "b2", "b3", "b4",
    "fv_plus_t1", "fv_minus_t1", "fc_plus_t1", "fc_minus_t1",
    "fv_plus_t2", "fv_minus_t2", "fc_plus_t2", "fc_minus_t2",
)
N_PARAMS = len(PARAM_NAMES)
#: Parameter names (column order) of each regressor structure.
REGRESSOR_PARAMS: dict[str, tuple[str, ...]] = {
    "exact": PARAM_NAMES,
    "symmetric": ("b1", "b2", "b3", "b4", "fv_t1", "fc_t1", "fv_t2", "fc_t2"),
    "rigid": ("b1", "b2", "b3", "b4"),
}


def _fill_regressor(Y: np.ndarray, q2: float, qd1: float, qd2: float,
                    qr1: float, qr2: float, qrr1: float, qrr2: float) -> None:
    """Write Y(q, qd, qr_dot, qr_dd), (2, 12), into Y in place (plain floats, no allocation).

    Only the entries that can be non-zero are written: Y must come zeroed (np.zeros), as both callers
    allocate it; its structural zeros (Y[0, 3], Y[1, 0], each row's friction columns of the other
    joint) are never touched."""
    c = math.cos(q2)
    sn = math.sin(q2)
    Y[0, 0] = qrr1
    Y[0, 1] = qrr2
    Y[0, 2] = c * (2.0 * qrr1 + qrr2) - sn * (qd2 * qr1 + (qd1 + qd2) * qr2)
    Y[1, 1] = qrr1
    Y[1, 2] = c * qrr1 + sn * qd1 * qr1
    Y[1, 3] = qrr2
    for row, v in ((0, qd1), (1, qd2)):
        k = 4 + 4 * row
        pos = v > 0.0
        neg = v < 0.0
        Y[row, k] = v if pos else 0.0
        Y[row, k + 1] = v if neg else 0.0
        Y[row, k + 2] = 1.0 if pos else 0.0
        Y[row, k + 3] = 1.0 if neg else 0.0


def _fill_symmetric(Y: np.ndarray, q2: float, qd1: float, qd2: float,
                    qr1: float, qr2: float, qrr1: float, qrr2: float) -> None:
    """Y, (2, 8), of the symmetric-friction regressor, in place (Y zeroed): inertia as the exact one,
    then per joint [qd, sign(qd)] (sign 0 at rest)."""
    _fill_rigid(Y, q2, qd1, qd2, qr1, qr2, qrr1, qrr2)
    for row, v in ((0, qd1), (1, qd2)):
        k = 4 + 2 * row
        Y[row, k] = v
        Y[row, k + 1] = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)


def _fill_rigid(Y: np.ndarray, q2: float, qd1: float, qd2: float,
                qr1: float, qr2: float, qrr1: float, qrr2: float) -> None:
    """Y, (2, >= 4), of the rigid body alone (the first four columns), in place (Y zeroed)."""
    c = math.cos(q2)
    sn = math.sin(q2)
    Y[0, 0] = qrr1
    Y[0, 1] = qrr2
    Y[0, 2] = c * (2.0 * qrr1 + qrr2) - sn * (qd2 * qr1 + (qd1 + qd2) * qr2)
    Y[1, 1] = qrr1
    Y[1, 2] = c * qrr1 + sn * qd1 * qr1
    Y[1, 3] = qrr2


_FILL = {"exact": _fill_regressor, "symmetric": _fill_symmetric, "rigid": _fill_rigid}


def regressor(q: np.ndarray, qd: np.ndarray, qr_dot: np.ndarray, qr_dd: np.ndarray,
              structure: str = "exact") -> np.ndarray:
    """Slotine-Li regressor Y, (2, p), with Y a = M(q) qr_dd + C(q, qd) qr_dot + F(qd).

    q: (2,) rad.  qd: (2,) rad/s (measured; also selects the friction direction).
    qr_dot: (2,) rad/s.  qr_dd: (2,) rad/s^2.  ``structure``: "exact" (p = 12, columns in the order
    of PARAM_NAMES), "symmetric" (p = 8) or "rigid" (p = 4, F = 0); REGRESSOR_PARAMS names the columns.
    """
    if structure not in _FILL:
        raise ValueError(f"regressor structure {structure!r}: expected one of {', '.join(STRUCTURES)}")
    Y = np.zeros((2, len(REGRESSOR_PARAMS[structure])))
    _FILL[structure](Y, float(q[1]), float(qd[0]), float(qd[1]),
                     float(qr_dot[0]), float(qr_dot[1]), float(qr_dd[0]), float(qr_dd[1]))
    return Y


def mass_matrix(a: np.ndarray, q2: float) -> np.ndarray:
    """M(q2) from the inertial part of a parameter vector a (b1, b2, b3, b4 first), (2, 2) kg m^2."""
    c = math.cos(q2)
    m12 = a[1] + a[2] * c
    return np.array([[a[0] + 2.0 * a[2] * c, m12], [m12, a[3]]])


class SlotineLi(ControllerBase):
    """Slotine and Li's adaptive controller with the arm's full 12-parameter regressor (by default)."""

    name = "slotine_li"
    description = "Slotine-Li adaptive control: inertia (b1..b4) and asymmetric friction estimated on line"
    params: ClassVar[dict[str, Param]] = {
        "regressor": Param("exact", "model structure: 'exact' (rigid body + asymmetric friction, 12 parameters, "
                           "the simulator's), 'symmetric' (symmetric viscous and Coulomb friction, 8) or 'rigid' "
                           "(the textbook rigid body, 4)", kind="str", choices=STRUCTURES),
        "lam": Param(20.0, "Lambda, sliding-surface slope s = e_dot + Lambda e, 1/s (one or per joint)",
                     kind="vector", low=0.0, tune=(5.0, 60.0)),
        "kd": Param((28.0, 5.0), "K_D, torque-space gain on s, N m s/rad (one or per joint)",
                    kind="vector", low=0.0, tune=(1.0, 50.0)),
        "gamma_inertia": Param(3.0, "Gamma for b1, b2, b3, b4: one number or four; "
                               "(kg m^2/s) per (rad/s^2 * rad/s)", kind="vector", low=0.0, tune=(0.1, 100.0)),
        "gamma_viscous": Param(30.0, "Gamma for fv+, fv- of each joint (one or per joint); "
                               "(N m s/rad/s) per (rad/s * rad/s)", kind="vector", low=0.0, tune=(1.0, 1000.0)),
        "gamma_coulomb": Param(10.0, "Gamma for fc+, fc- of each joint (one or per joint); "
                               "(N m/s) per (rad/s)", kind="vector", low=0.0, tune=(0.3, 300.0)),
        "a0": Param("nominal", "initial estimate: 'nominal' (ArmInfo.nominal, eq. 4.2) or 'zero'",
                    kind="str", choices=("nominal", "zero")),
        "projection": Param("box", "keep a_hat in a box by clipping: 'box' (bounds below) or 'none'",
                            kind="str", choices=("box", "none")),
        "inertia_box": Param((0.0, 1.5), "box of b1..b4 as factors (low, high): low x nominal <= b_j <= high x "
                             "(nominal with the rated payload at the flange)", kind="list", low=0.0),
        "friction_box": Param(3.0, "box of each friction parameter: |a_j| <= factor x |nominal a_j|", low=0.0),
        "a_low": Param(None, "explicit lower bounds of a_hat (one per parameter of the regressor, order of "
                       "REGRESSOR_PARAMS: 12 for 'exact'); replace the box's lower side", kind="list"),
        "a_high": Param(None, "explicit upper bounds of a_hat (one per parameter of the regressor, order of "
                        "REGRESSOR_PARAMS: 12 for 'exact'); replace the box's upper side", kind="list"),
    }

    def __init__(self, **params: Any) -> None:
        super().__init__(**params)
        gi = self.p["gamma_inertia"]
        gi = (gi,) if isinstance(gi, float) else tuple(gi)
        if len(gi) not in (1, 4):
            raise ConfigError(f"parameter 'gamma_inertia': expected one number or four (b1..b4), got {len(gi)}")
        self._gamma_inertia = gi * 4 if len(gi) == 1 else gi
        ib = self.p["inertia_box"]
        if len(ib) != 2 or ib[0] > ib[1]:
            raise ConfigError(f"parameter 'inertia_box': expected two factors (low, high) with low <= high, got {list(ib)}")
        self.structure = self.p["regressor"]
        self.param_names = REGRESSOR_PARAMS[self.structure]
        n = len(self.param_names)
        self._fill = _FILL[self.structure]
        self._explicit: list[np.ndarray | None] = []
        for key in ("a_low", "a_high"):
            v = self.p[key]
            if v is not None and self.p["projection"] == "none":
                raise ConfigError(f"parameter '{key}': bounds need projection = 'box' (it is 'none')")
            if v is not None and len(v) != n:
                raise ConfigError(f"parameter '{key}': expected {n} numbers for regressor = {self.structure!r} "
                                  f"({', '.join(self.param_names)}), got {len(v)}")
            self._explicit.append(None if v is None else np.array(v, dtype=float))
        self.a_hat = np.zeros(n)
        self._Y = np.zeros((2, n))
        self._s = np.zeros(2)
        self._g = np.zeros(n)
        self._q2 = self._s1 = self._s2 = 0.0
        self._dt = math.nan

    # ------------------------------------------------------------------ lifecycle
    def configure(self, arm: ArmInfo) -> None:
        super().configure(arm)
        if arm.n != 2:
            raise ConfigError(f"SlotineLi: the regressor is for the two-link TT-3000 (2 joints), got {arm.n}")
        self.lam = self.vector("lam", 2)
        self.kd = self.vector("kd", 2)
        gv = self.vector("gamma_viscous", 2)
        gc = self.vector("gamma_coulomb", 2)
        friction_gains = {"exact": [gv[0], gv[0], gc[0], gc[0], gv[1], gv[1], gc[1], gc[1]],
                          "symmetric": [gv[0], gc[0], gv[1], gc[1]], "rigid": []}[self.structure]
        self.gamma = np.array([*self._gamma_inertia, *friction_gains], dtype=float)
        self.a0 = self.initial_estimate(arm)
        self._project = self.p["projection"] == "box"
        if self._project:
            lo, hi = self.box(arm)
            if self._explicit[0] is not None:
                lo = self._explicit[0]
            if self._explicit[1] is not None:
                hi = self._explicit[1]
            bad = [self.param_names[i] for i in np.flatnonzero(lo > hi)]
            if bad:
                raise ConfigError(f"parameters 'a_low', 'a_high': lower bound above upper bound for {', '.join(bad)}")
            outside = [self.param_names[i] for i in np.flatnonzero((self.a0 < lo) | (self.a0 > hi))]
            if outside:
                raise ConfigError(f"projection box: the initial estimate (a0 = {self.p['a0']!r}) lies outside the "
                                  f"bounds for {', '.join(outside)}; widen the bounds or change 'a0'")
        else:
            lo, hi = np.full(self.a0.size, -np.inf), np.full(self.a0.size, np.inf)
        self.a_low, self.a_high = lo, hi
        self._low_list, self._high_list = lo.tolist(), hi.tolist()
        self._lam = tuple(self.lam.tolist())
        self._kd = tuple(self.kd.tolist())
        self._dt = math.nan
        self.a_hat = self.a0.copy()
        self._names = tuple(f"a_hat/{n}" for n in self.param_names)

    def initial_estimate(self, arm: ArmInfo) -> np.ndarray:
        """a_hat(0), (p,), from the nominal model ('nominal') or zeros ('zero')."""
        if self.p["a0"] == "zero":
            return np.zeros(len(self.param_names))
        return self._nominal_vector(arm, self.structure)

    @staticmethod
    def _nominal_vector(arm: ArmInfo, structure: str = "exact") -> np.ndarray:
        """The nominal model's parameter vector in the columns of ``structure``'s regressor."""
        nom = arm.nominal
        f = nom.friction
        a = [nom.a1, nom.a2, nom.a3, nom.a4]
        if structure == "exact":
            for i in range(2):
                a += [f.fv_plus[i], f.fv_minus[i], f.fc_plus[i], f.fc_minus[i]]
        elif structure == "symmetric":
            fv, fc = symmetric_coefficients(f)
            for i in range(2):
                a += [fv[i], fc[i]]
        return np.array(a, dtype=float)

    def box(self, arm: ArmInfo) -> tuple[np.ndarray, np.ndarray]:
        """The projection box (a_low, a_high), (p,) each, from the nominal model and the rated payload."""
        nom = arm.nominal
        loaded = nom.with_payload(arm.payload_rating)
        lo_f, hi_f = self.p["inertia_box"]
        b_nom = np.array([nom.a1, nom.a2, nom.a3, nom.a4])
        b_loaded = np.array([loaded.a1, loaded.a2, loaded.a3, loaded.a4])
        f_nom = np.abs(self._nominal_vector(arm, self.structure)[4:]) * self.p["friction_box"]
        lo = np.concatenate([lo_f * np.minimum(b_nom, b_loaded), -f_nom])
        hi = np.concatenate([hi_f * np.maximum(b_nom, b_loaded), f_nom])
        return lo, hi

    def reset(self, t: float, state: JointState) -> None:
        self.a_hat = self.a0.copy()
        self._q2, self._s1, self._s2 = float(state.q[1]), 0.0, 0.0

    # ------------------------------------------------------------------ control
    def update(self, t: float, dt: float, state: JointState, ref: Reference) -> np.ndarray:
        q1, q2 = state.q.tolist()
        qd1, qd2 = state.qd.tolist()
        qm1, qm2 = ref.q_m.tolist()
        qdm1, qdm2 = ref.qd_m.tolist()
        qddm1, qddm2 = ref.qdd_m.tolist()
        lam1, lam2 = self._lam
        e1, e2 = q1 - qm1, q2 - qm2
        ed1, ed2 = qd1 - qdm1, qd2 - qdm2
        s1 = ed1 + lam1 * e1
        s2 = ed2 + lam2 * e2
        self._q2, self._s1, self._s2 = q2, s1, s2
        Y = self._Y
        self._fill(Y, q2, qd1, qd2, qdm1 - lam1 * e1, qdm2 - lam2 * e2, qddm1 - lam1 * ed1, qddm2 - lam2 * ed2)
        s = self._s
        s[0] = s1
        s[1] = s2
        # a_hat[k+1] = a_hat[k] - dt Gamma Y^T s (exact over the hold), then the box projection.
        if dt != self._dt:
            self._dt = dt
            self._dt_gamma = dt * self.gamma
        g = self._g
        np.dot(s, Y, out=g)
        g *= self._dt_gamma
        a = self.a_hat
        a -= g
        if self._project:
            np.maximum(a, self.a_low, out=a)
            np.minimum(a, self.a_high, out=a)
        tau = Y @ a
        tau[0] -= self._kd[0] * s1
        tau[1] -= self._kd[1] * s2
        return tau

    def telemetry(self) -> dict[str, Any]:
        a = self.a_hat.tolist()
        out: dict[str, Any] = dict(zip(self._names, a))
        s1, s2 = self._s1, self._s2
        out["s"] = np.array([s1, s2])
        c = math.cos(self._q2)
        m11 = a[0] + 2.0 * a[2] * c
        m12 = a[1] + a[2] * c
        out["V"] = 0.5 * (m11 * s1 * s1 + 2.0 * m12 * s1 * s2 + a[3] * s2 * s2)
        if self._project:
            out["a_hat_on_bound"] = float(sum(1 for v, lo, hi in zip(a, self._low_list, self._high_list)
                                              if v <= lo or v >= hi))
        return out
