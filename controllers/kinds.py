"""The kinds of value a setting declares: one vocabulary for controller parameters and scenario keys.

``tt3000.controllers.base.Param`` (a controller's parameter) and ``tt3000.runner.config.scenario.Key``
(a scenario key) both name their kind from :data:`KINDS`; each accepts the subset it can hold
(:data:`PARAM_KINDS`, :data:`KEY_KINDS`) and refuses any other name when it is declared.  It lives here,
below both, because controllers/ imports nothing of the runner.
"""

from __future__ import annotations

__all__ = ["KEY_KINDS", "KINDS", "PARAM_KINDS", "check_kind"]

#: kind -> what a value of that kind is.  A "str" with choices is one of them.
KINDS: dict[str, str] = {
    "float": "a number",
    "int": "an integer",
    "bool": "true or false",
    "str": "a string (one of its choices, where it declares choices)",
    "vector": "one number per joint, or one number for all",
    "list": "a non-empty list of numbers of any length",
    "vec3": "3 numbers (x, y, z)",
    "schedule": "a list of [time s, value] pairs, times increasing",
}
#: The kinds a controller parameter may have.
PARAM_KINDS = ("float", "int", "bool", "str", "vector", "list")
#: The kinds a scenario key may have.
KEY_KINDS = ("str", "int", "float", "vector", "vec3", "schedule")


def check_kind(kind: str, allowed: tuple[str, ...], what: str) -> None:
    """ValueError naming ``what`` unless ``kind`` is one of ``allowed`` (all of them names in KINDS)."""
    if kind not in allowed:
        raise ValueError(f"{what}: unknown kind {kind!r} in its declaration; one of {', '.join(allowed)}")
