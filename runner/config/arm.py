"""The designer's knowledge of the arm (ArmInfo), built in one place from the MJCF and eq. 4.2, without MuJoCo.

The plant (tt3000.runner.sim.plant) gives it to every controller; the contract kit
(tt3000.runner.testing.nominal_arm_info) builds the same for plug-in tests.  Link lengths and the rated
payload are the MJCF's custom numerics; the nominal model is eq. 4.2 as printed (a4 = a2) with its friction
table (tt3000.models), deliberately not the simulated plant.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from tt3000 import models
from tt3000.controllers.base import ArmInfo, FrictionLaw, NominalModel

#: rad/s, the joint velocity range a designer expects (the bounds of the dynamics are taken over it).
QD_MAX = 2.0 * math.pi


def nominal_model() -> NominalModel:
    """Eq. 4.2 with its identified friction and the MJCF's link lengths."""
    fr = np.array([models.EQ42_FRICTION[j] for j in models.JOINTS], dtype=float)
    l1, l2 = models.custom_numeric("link_lengths")
    return NominalModel(
        a1=models.EQ42["a1"],
        a2=models.EQ42["a2"],
        a3=models.EQ42["a3"],
        a4=models.EQ42["a2"],
        friction=FrictionLaw(fr[:, 0], fr[:, 1], fr[:, 2], fr[:, 3]),
        link_lengths=(float(l1), float(l2)),
    )


def designer_arm(control_dt: float, torque_limit: float | Sequence[float] = math.inf,
                 q_range: Any = None) -> ArmInfo:
    """The ArmInfo of the arm at this control period (s) and torque limit (N m, one or per joint; inf: none).

    q_range: (n, 2) rad, the joint ranges; default the MJCF's (the plant passes MuJoCo's compiled ones).
    """
    n = len(models.JOINTS)
    if q_range is None:
        lo, hi = models.joint_ranges()
        q_range = np.column_stack([lo, hi])
    return ArmInfo(
        joint_names=tuple(models.JOINTS),
        control_dt=float(control_dt),
        torque_limit=np.broadcast_to(np.asarray(torque_limit, dtype=float), (n,)).copy(),
        q_range=np.array(q_range, dtype=float),
        qd_max=np.full(n, QD_MAX),
        nominal=nominal_model(),
        payload_rating=float(models.custom_numeric("payload_rating")[0]),
    )
