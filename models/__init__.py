"""The TT-3000 MJCF model and the study's identified model (eq. 4.2), as package data.

``MODEL_PATH`` is the MJCF file, found from an installed package as well as from a checkout.
``EQ42`` holds eq. 4.2's lumped inertial parameters (kg m^2) and ``EQ42_FRICTION`` its friction table,
per joint (f_v-, f_v+ in N m s/rad; f_c-, f_c+ in N m): the designer's nominal knowledge.
:func:`joint_ranges` and :func:`custom_numeric` read the MJCF without MuJoCo.
"""

from __future__ import annotations

import functools
import math
import xml.etree.ElementTree as ET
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

#: The plant's smallest inertia eigenvalue (kg m^2, at q2 = 0, no payload; models/README.md): what stability
#: bounds of explicit forces are computed on.
LAMBDA_MIN_PLANT = 0.03

#: The most rotor inertia (kg m^2, on the joint scale) an elastic joint may move from the rigid model to its
#: rotor: T2's armature; for T1 (no armature: the fit lumps its rotor into link 1) 0.02 of link 1's own
#: 0.0245 (models/README.md).
ROTOR_INERTIA_MAX = {"t1": 0.02, "t2": 0.027052}

#: The arm's joints, in order (the MJCF's joint names): T1 and T2.
JOINTS = ("t1", "t2")


@functools.cache
def joint_ranges() -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(lower, upper) limits of the joints in rad, read from the MJCF without MuJoCo.

    A joint's ``range`` is its own or its default class's; the compiler's ``angle`` attribute says
    whether the file is in degrees (MuJoCo's default) or radians.  tests/test_model.py compares the
    result with MuJoCo's compiled ``jnt_range``.
    """
    root = ET.parse(MODEL_PATH).getroot()
    compiler = root.find("compiler")
    degrees = (compiler.get("angle", "degree") if compiler is not None else "degree") == "degree"
    classes = {}
    for d in root.iter("default"):
        j = d.find("joint")
        if d.get("class") and j is not None and j.get("range"):
            classes[d.get("class")] = j.get("range")
    by_name = {}
    for j in root.iter("joint"):
        name = j.get("name")
        if name in JOINTS:
            text = j.get("range") or classes.get(j.get("class", ""))
            if text is None:
                raise ValueError(f"{MODEL_PATH}: joint '{name}' has no range")
            lo, hi = (float(v) for v in text.split())
            by_name[name] = (math.radians(lo), math.radians(hi)) if degrees else (lo, hi)
    return tuple(by_name[j][0] for j in JOINTS), tuple(by_name[j][1] for j in JOINTS)


@functools.cache
def custom_numeric(name: str) -> tuple[float, ...]:
    """The values of the MJCF's ``<custom><numeric name=NAME data=...>``, read without MuJoCo (e.g.
    ``link_lengths``, ``payload_rating``); ValueError if the file has no such numeric."""
    for num in ET.parse(MODEL_PATH).getroot().iter("numeric"):
        if num.get("name") == name:
            return tuple(float(v) for v in num.get("data", "").split())
    raise ValueError(f"{MODEL_PATH}: custom numeric '{name}' is missing")
