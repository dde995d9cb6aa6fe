"""Model structures a structured controller can be given: what its model of the arm contains.

* ``exact``: the rigid body plus eq. 4.2's asymmetric friction (viscous and Coulomb coefficients by
  direction): the structure the simulator has.
* ``symmetric``: the rigid body plus symmetric friction, F_i = f_v,i qd_i + f_c,i sign(qd_i), the
  textbook friction model; from the identified table, f_v = (f_v+ + f_v-) / 2 and f_c = (f_c+ - f_c-) / 2.
* ``rigid``: the rigid body only (no friction), the textbook regressor of Slotine and Li.

Used by Slotine-Li (``regressor``) and computed torque (``structure``); docs/slotine_li.md.
"""

from __future__ import annotations

import numpy as np

from tt3000.controllers.base import FrictionLaw

STRUCTURES = ("exact", "symmetric", "rigid")


def symmetric_coefficients(friction: FrictionLaw) -> tuple[np.ndarray, np.ndarray]:
    """(f_v, f_c), (n,) each: the symmetric law nearest the table (means of the two directions)."""
    fv = 0.5 * (np.asarray(friction.fv_plus, float) + np.asarray(friction.fv_minus, float))
    fc = 0.5 * (np.asarray(friction.fc_plus, float) - np.asarray(friction.fc_minus, float))
    return fv, fc


def friction_torque(structure: str, friction: FrictionLaw, qd: np.ndarray) -> np.ndarray:
    """The friction torque (n,) N m a model of the given structure predicts at velocity qd (0 at rest)."""
    if structure == "exact":
        return friction.torque(qd)
    qd = np.asarray(qd, dtype=float)
    if structure == "symmetric":
        fv, fc = symmetric_coefficients(friction)
        return fv * qd + fc * np.sign(qd)
    if structure == "rigid":
        return np.zeros_like(qd)
    raise ValueError(f"model structure {structure!r}: expected one of {', '.join(STRUCTURES)}")
