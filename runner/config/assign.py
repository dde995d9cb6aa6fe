"""``KEY=VALUE`` items of ``--set`` and ``--param``: dotted keys, TOML values."""

from __future__ import annotations

import tomllib
from typing import Any

from tt3000.runner.config.errors import InputError


def parse_value(text: str) -> Any:
    """An override value as TOML (``2.0``, ``[[0, 0], [1, 2.0]]``, ``"RK4"``); a bare word or a relative
    path (``none``, ``benchmarks/learned/w.toml``) is a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except (ValueError, RecursionError):  # TOMLDecodeError, or tomllib's limits (an int of > 4300 digits)
        if text and all(ch.isalnum() or ch in "_-./" for ch in text) and not text[0].isdigit():
            return text
        raise InputError(f"value {text[:80]!r} is not a TOML value (examples: 2.0, [1, 2], \"text\", "
                         "[[0, 0], [1, 2.0]])") from None


def parse_assignments(items: list[str] | None, flag: str = "--set", example: str = "duration=2.0") -> dict[str, Any]:
    """``["a.b=1", ...]`` -> ``{"a.b": 1}`` (TOML values); InputError naming the flag and a malformed item."""
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise InputError(f"{flag} {item[:80]!r}: expected KEY=VALUE, e.g. {flag} {example}")
        try:
            out[key] = parse_value(text.strip())
        except InputError as exc:
            raise InputError(f"{flag} {key}: {exc}") from None
    return out


def parse_overrides(items: list[str] | None) -> dict[str, Any]:
    """``--set`` items: ``["a.b=1", ...]`` -> ``{"a.b": 1}``."""
    return parse_assignments(items, "--set", "duration=2.0")


def parse_params(items: list[str] | None) -> dict[str, Any]:
    """``--param`` items: ``["kp=500", ...]`` -> ``{"kp": 500}``."""
    return parse_assignments(items, "--param", "kp=500")
