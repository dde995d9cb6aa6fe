"""Sliding-mode control with a boundary layer (Slotine 1984; Slotine and Li 1991, ch. 7), non-adaptive.

    s = e_dot + Lambda e,   tau = M_hat qr_dd + C_hat qr_dot + F_hat(qd) - k(x) sat(s / Phi)

with e = q - q_m, qr_dot = qd_m - Lambda e, qr_dd = qdd_m - Lambda e_dot, the nominal eq. 4.2 model (with
an assumed payload), and the switching gain k_i(x) = rho_i(x) + m_bar eta_i from designer bounds on
the model error rho (inertia, friction, disturbance) and the reaching rate eta.  The boundary layer
has a fixed slope: Phi_i = k_i / K_i, so that k sat(s / Phi) = clip(K s, -k, k).  Derivation, bounds
and deviations from the source: docs/sliding_mode.md.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from tt3000.controllers.base import ArmInfo, ConfigError, ControllerBase, JointState, Param, Reference
from tt3000.controllers.slotine_li import N_PARAMS, _fill_regressor

__all__ = ["SlidingMode", "inertia_error_bound", "mass_bound"]


def _payload_vector(arm: ArmInfo) -> np.ndarray:
    """What 1 kg at the flange adds to (b1, b2, b3, b4): (l1^2 + l2^2, l2^2, l1 l2, l2^2), kg m^2/kg."""
    l1, l2 = arm.nominal.link_lengths
    return np.array([l1 * l1 + l2 * l2, l2 * l2, l1 * l2, l2 * l2])


def inertia_error_bound(arm: ArmInfo, payload: float, delta: float) -> np.ndarray:
    """Bound on |b_true - b_hat| for b1..b4 (kg m^2), b_hat = eq. 4.2 with ``payload`` kg at the flange.

    The designer's statement: each true inertial parameter is within ``delta`` (relative) of eq. 4.2,
    plus a payload anywhere in [0, payload_rating] kg (the model assumes ``payload``).
    """
    nom = arm.nominal
    b_nom = np.abs(np.array([nom.a1, nom.a2, nom.a3, nom.a4]))
    spread = max(payload, arm.payload_rating - payload)
    return delta * b_nom + spread * _payload_vector(arm)


def mass_bound(b_hat: np.ndarray, b_bar: np.ndarray) -> float:
    """m_bar >= lambda_max(M(q)) for every q and every true b within b_bar of b_hat, kg m^2.

    lambda_max(M) <= lambda_max(M_hat) + ||M - M_hat||_F; both sides are largest at |cos q2| = 1
    (the entries are affine in cos q2), so the maximum over cos q2 = +-1 bounds every q.
    """
    out = 0.0
    for c in (1.0, -1.0):
        m11 = b_hat[0] + 2.0 * b_hat[2] * c
        m12 = b_hat[1] + b_hat[2] * c
        m22 = b_hat[3]
        lam_max = 0.5 * (m11 + m22) + math.hypot(0.5 * (m11 - m22), m12)
        out = max(out, lam_max)
    e11, e12, e22 = b_bar[0] + 2.0 * b_bar[2], b_bar[1] + b_bar[2], b_bar[3]
    return out + math.sqrt(e11 * e11 + 2.0 * e12 * e12 + e22 * e22)


class SlidingMode(ControllerBase):
    """Sliding-mode control on the nominal model, boundary layer of fixed slope, bounds from designer knowledge."""

    name = "sliding_mode"
    description = "sliding-mode control with a boundary layer on the nominal eq. 4.2 model (Slotine 1984)"
    params: ClassVar[dict[str, Param]] = {
        "lam": Param(40.0, "Lambda, sliding-surface slope s = e_dot + Lambda e, 1/s (one or per joint)",
                     kind="vector", low=0.0, tune=(5.0, 100.0)),
        "kd": Param((40.0, 20.0), "K, slope of the switching term inside the boundary layer (Phi = k / K), "
                    "N m s/rad (one or per joint)", kind="vector", low=1e-6, tune=(1.0, 50.0)),
        "eta": Param(10.0, "eta, reaching rate of s outside the boundary layer, rad/s^2 (one or per joint)",
                     kind="vector", low=0.0, tune=(0.1, 200.0)),
        "payload": Param(None, "payload assumed in M_hat, kg (default: half the rated payload, the middle of "
                         "[0, rating])", low=0.0),
        "inertia_uncertainty": Param(0.5, "designer bound: each true inertial parameter within this fraction "
                                     "of eq. 4.2 (plus any payload up to the rating), 1", low=0.0),
        "friction_uncertainty": Param(0.5, "designer bound: true friction coefficients within this fraction of "
                                      "the identified table, 1", low=0.0),
        "disturbance": Param(100.0, "designer bound on an external joint torque |d_i|, N m (one or per joint)",
                             kind="vector", low=0.0),
    }

    def __init__(self, **params: Any) -> None:
        super().__init__(**params)
        self._Y = np.zeros((2, N_PARAMS))
        self._s = np.zeros(2)
        self._k = np.zeros(2)
        self._phi = np.zeros(2)

    # ------------------------------------------------------------------ lifecycle
    def configure(self, arm: ArmInfo) -> None:
        super().configure(arm)
        if arm.n != 2:
            raise ConfigError(f"SlidingMode: the model is the two-link TT-3000's (2 joints), got {arm.n}")
        payload = self.p["payload"]
        payload = 0.5 * arm.payload_rating if payload is None else payload
        if payload > arm.payload_rating:
            raise ConfigError(f"parameter 'payload': {payload:g} kg is above the arm's rated payload "
                              f"{arm.payload_rating:g} kg; the bounds assume a payload in [0, rating]")
        self.payload = payload
        model = arm.nominal.with_payload(payload)
        f = model.friction
        self.b_hat = np.array([model.a1, model.a2, model.a3, model.a4])
        self.a_hat = np.concatenate([self.b_hat, [f.fv_plus[0], f.fv_minus[0], f.fc_plus[0], f.fc_minus[0],
                                                  f.fv_plus[1], f.fv_minus[1], f.fc_plus[1], f.fc_minus[1]]])
        self.b_bar = inertia_error_bound(arm, payload, self.p["inertia_uncertainty"])
        self.a_bar = np.concatenate([self.b_bar, self.p["friction_uncertainty"] * np.abs(self.a_hat[4:])])
        self.m_bar = mass_bound(self.b_hat, self.b_bar)
        self.lam = self.vector("lam", 2)
        self.kd = self.vector("kd", 2)
        self.eta = self.vector("eta", 2)
        self.d_bar = self.vector("disturbance", 2)
        self._k0 = self.d_bar + self.m_bar * self.eta
        self._lam = tuple(self.lam.tolist())

    def reset(self, t: float, state: JointState) -> None:
        self._s[:] = 0.0
        self._k[:] = self._k0
        self._phi[:] = self._k0 / self.kd

    # ------------------------------------------------------------------ control
    def switching_gain(self, Y: np.ndarray) -> np.ndarray:
        """k(x) = |Y| a_bar + d_bar + m_bar eta, (2,) N m: bounds |[Y (a_hat - a)]_i + d_i| with margin m_bar eta_i."""
        return np.abs(Y) @ self.a_bar + self._k0

    def update(self, t: float, dt: float, state: JointState, ref: Reference) -> np.ndarray:
        q1, q2 = state.q.tolist()
        qd1, qd2 = state.qd.tolist()
        qm1, qm2 = ref.q_m.tolist()
        qdm1, qdm2 = ref.qd_m.tolist()
        qddm1, qddm2 = ref.qdd_m.tolist()
        lam1, lam2 = self._lam
        e1, e2 = q1 - qm1, q2 - qm2
        ed1, ed2 = qd1 - qdm1, qd2 - qdm2
        s = self._s
        s[0] = ed1 + lam1 * e1
        s[1] = ed2 + lam2 * e2
        Y = self._Y  # zeroed once; _fill_regressor rewrites every entry that can be non-zero
        _fill_regressor(Y, q2, qd1, qd2, qdm1 - lam1 * e1, qdm2 - lam2 * e2, qddm1 - lam1 * ed1, qddm2 - lam2 * ed2)
        k = self.switching_gain(Y)
        self._k[:] = k
        self._phi[:] = k / self.kd
        # k sat(s / Phi) with Phi = k / K is clip(K s, -k, k)
        return Y @ self.a_hat - np.clip(self.kd * s, -k, k)

    def telemetry(self) -> dict[str, Any]:
        s, phi = self._s, self._phi
        return {"s": s.copy(), "k": self._k.copy(), "phi": phi.copy(),
                "in_layer": (np.abs(s) <= phi).astype(float)}
