"""Computed-torque baseline on the controller's nominal model (never the simulator's truth).

tau = M_hat(q) (qdd_m + Kv e_dot + Kp e) + h_hat(q, qd) + F_hat(qd),  e = q_m - q,

with M_hat, h_hat and F_hat from ArmInfo's nominal model: eq. 4.2 and its identified friction, by
default evaluated at the desired velocity (feedforward).  At the measured velocity the discontinuous
Coulomb term switches with every sampled sign change of qd near a reversal and chatters: with exact
inertia knowledge the steady-state error is 0.46 / 1.18 deg that way, 0.02 / 0.05 deg as feedforward
(no disturbance, no payload; tests/test_baselines.py).  Eq. 4.2's M_hat is indefinite for |q2| < 25.4 deg
(docs/study.md, erratum 1): this baseline shows what that imperfect knowledge costs.  The gains are in
acceleration space, so they scale with the inertia.  ``payload`` (kg) adds an assumed point mass at
the tool flange to the nominal model (a designer who knows the load); default 0.  ``min_eig``
(kg m^2) raises M_hat's eigenvalues to a floor, the repair a designer who notices erratum 1 would
make; default 0 keeps eq. 4.2 as printed.  ``structure`` chooses the friction law of F_hat: "exact"
(the identified asymmetric table, default), "symmetric" (its symmetric mean) or "rigid" (none: the
rigid body only); controllers/structure.py.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from tt3000.controllers.base import ArmInfo, ControllerBase, JointState, Param, Reference
from tt3000.controllers.linalg import eig_sym2
from tt3000.controllers.structure import STRUCTURES, friction_torque


class ComputedTorque(ControllerBase):
    """Computed torque with acceleration-space PD on the nominal (eq. 4.2) model."""

    name = "computed_torque"
    description = "computed torque on the nominal eq. 4.2 model with its friction"
    params: ClassVar[dict[str, Param]] = {
        "kp": Param(500.0, "proportional gain, 1/s^2 (one or per joint)", kind="vector", low=0.0, tune=(50.0, 5000.0)),
        "kv": Param(45.0, "derivative gain, 1/s (one or per joint)", kind="vector", low=0.0, tune=(5.0, 150.0)),
        "friction": Param("desired", "friction compensation at the 'desired' or 'measured' velocity, or 'none'",
                          kind="str", choices=("measured", "desired", "none")),
        "structure": Param("exact", "model structure of the friction feedforward: 'exact' (the identified "
                           "asymmetric table), 'symmetric' (its symmetric mean) or 'rigid' (no friction)",
                           kind="str", choices=STRUCTURES),
        "payload": Param(0.0, "assumed payload at the flange in the nominal model, kg", low=0.0),
        "min_eig": Param(0.0, "eigenvalue floor applied to M_hat, kg m^2 (0: eq. 4.2 as printed)", low=0.0),
    }

    def configure(self, arm: ArmInfo) -> None:
        super().configure(arm)
        self.kp = self.vector("kp", arm.n)
        self.kv = self.vector("kv", arm.n)
        self.model = arm.nominal.with_payload(self.p["payload"]) if self.p["payload"] else arm.nominal

    def update(self, t: float, dt: float, state: JointState, ref: Reference) -> np.ndarray:
        e = ref.q_m - state.q
        e_dot = ref.qd_m - state.qd
        v = ref.qdd_m + self.kv * e_dot + self.kp * e
        M = self.model.mass_matrix(state.q)
        if self.p["min_eig"] > 0.0:
            M = _eigen_floor(M, self.p["min_eig"])
        tau = M @ v + self.model.bias(state.q, state.qd)
        mode = self.p["friction"]
        structure = self.p["structure"]
        if structure == "exact":  # the table itself (the default, as before the structure choice)
            if mode == "measured":
                tau = tau + self.model.friction.torque(state.qd)
            elif mode == "desired":
                tau = tau + self.model.friction.torque(ref.qd_m)
        elif structure != "rigid" and mode != "none":
            tau = tau + friction_torque(structure, self.model.friction, state.qd if mode == "measured" else ref.qd_m)
        return tau

    def telemetry(self) -> dict[str, Any]:
        return {}


def _eigen_floor(M: np.ndarray, floor: float) -> np.ndarray:
    """The symmetric 2x2 M with its eigenvalues raised to at least floor (same eigenvectors), closed form."""
    a, b, d = float(M[0, 0]), float(M[0, 1]), float(M[1, 1])
    half_tr, r = eig_sym2(a, b, d)
    lo, hi = half_tr - r, half_tr + r
    if lo >= floor:
        return M
    if r == 0.0:
        return np.diag([max(lo, floor)] * 2)
    # M = lo P_lo + hi P_hi with P_hi = (M - lo I) / (hi - lo); raise lo to the floor
    lo2, hi2 = max(lo, floor), max(hi, floor)
    p_hi = (M - lo * np.eye(2)) / (hi - lo)
    return lo2 * (np.eye(2) - p_hi) + hi2 * p_hi
