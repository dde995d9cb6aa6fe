"""The TT-3000 MJCF model and the study's identified model (eq. 4.2), as package data.

``MODEL_PATH`` is the MJCF file, found from an installed package as well as from a checkout.
``EQ42`` holds eq. 4.2's lumped inertial parameters (kg m^2) and ``EQ42_FRICTION`` its friction table,
per joint (f_v-, f_v+ in N m s/rad; f_c-, f_c+ in N m): the designer's nominal knowledge.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

MODEL_DIR = Path(str(files(__name__)))
MODEL_PATH = MODEL_DIR / "tt3000.xml"

#: Eq. 4.2: M11 = a1 + 2 a3 cos q2, M12 = a2 + a3 cos q2, M22 = a2 (kg m^2).
EQ42 = {"a1": 0.653, "a2": 0.204, "a3": 0.335}

#: Eq. 4.2's identified friction, per joint: (f_v-, f_v+, f_c-, f_c+).
EQ42_FRICTION = {
    "t1": (11.49036, 10.9504, -7.2718, 8.1348),
    "t2": (7.9495, 8.5941, -4.2873, 4.2454),
}

JOINTS = ("t1", "t2")
