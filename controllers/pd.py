"""Joint-space PD baseline: tau = Kp (q_m - q) + Kd (qd_m - qd), per joint, in N m.

Torque-space gains act on the plant's inverse inertia: the fitted TT-3000 has lambda_min(M) = 0.03
kg m^2, so large Kd are unstable when sampled (the discrete loop needs roughly Kd dt / lambda < 2).
The defaults keep Kd dt / lambda_min well below that at 1 kHz.  Optional friction feedforward from
the nominal model (``friction_ff``) compensates the identified friction at the desired velocity.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from tt3000.controllers.base import ArmInfo, ControllerBase, JointState, Param, Reference


class PD(ControllerBase):
    """Joint PD with optional nominal friction feedforward at the desired velocity."""

    name = "pd"
    description = "joint PD (torque-space gains), optional nominal friction feedforward"
    params: ClassVar[dict[str, Param]] = {
        "kp": Param(1500.0, "proportional gain, N m/rad (one or per joint)", kind="vector", low=0.0, tune=(50.0, 2e4)),
        "kd": Param(20.0, "derivative gain, N m s/rad (one or per joint)", kind="vector", low=0.0, tune=(1.0, 60.0)),
        "friction_ff": Param(False, "add the nominal friction at the desired velocity", kind="bool"),
    }

    def configure(self, arm: ArmInfo) -> None:
        super().configure(arm)
        self.kp = self.vector("kp", arm.n)
        self.kd = self.vector("kd", arm.n)
        self._friction = arm.nominal.friction

    def update(self, t: float, dt: float, state: JointState, ref: Reference) -> np.ndarray:
        tau = self.kp * (ref.q_m - state.q) + self.kd * (ref.qd_m - state.qd)
        if self.p["friction_ff"]:
            tau = tau + self._friction.torque(ref.qd_m)
        return tau
