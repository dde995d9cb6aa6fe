"""Scenarios: typed, validated TOML, and the built-in scenarios.

A scenario is a TOML file; every key has a default (the study's set-up where it gives one), so a
file names only what it changes.  :data:`SCHEMA` lists every key with its type, unit, default and
allowed range (the README's scenario table is this list).  Unknown keys, wrong types and values out
of range raise :class:`ScenarioError` naming the key and what is allowed.  The result is a
:class:`Scenario`: frozen, typed attributes (``scenario.reference.frequency_hz``) and ``data``, the
same as a plain JSON-ready dict (what config.json records and sweep identities hash).

Overrides: ``--set KEY=VALUE`` with a dotted key and a TOML value.
"""

from __future__ import annotations

import copy
import json
import math
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path
from typing import Any

from tt3000 import models
from tt3000.controllers.kinds import KEY_KINDS, check_kind
from tt3000.runner.config.errors import FileFormatError, ScenarioError
from tt3000.runner.config.files import read_toml

N_JOINTS = len(models.JOINTS)
SUITE_VERSION = "2.0"
INTEGRATORS = ("Euler", "implicit", "implicitfast", "RK4")
REFERENCE_KINDS = ("cosine", "hold")
ENCODER_SIDES = ("link", "motor")
VELOCITY_SOURCES = ("true", "difference")
#: Most control periods one run may have (the logged arrays are held in memory).
MAX_CONTROL_PERIODS = 2_000_000
#: Most payload schedule entries.
MAX_SCHEDULE = 10_000
#: Latest payload switch time, s (the longest duration).
MAX_TIME = 3600.0


def _ranges_text() -> str:
    lo, hi = models.joint_ranges()
    return ", ".join(f"{j} {math.degrees(a):+.0f} .. {math.degrees(b):+.0f} deg"
                     for j, a, b in zip(models.JOINTS, lo, hi))


@dataclass(frozen=True)
class Key:
    """One scenario key: section ("" for the top level), name, kind, default, unit, range, meaning.

    kind: "str" (one of ``choices`` where it has some), "int", "float", "vector" (one number per joint, or
    one number for all), "vec3" (x, y, z) or "schedule" (a list of [time s, mass kg] pairs): the names of
    :mod:`tt3000.controllers.kinds`, shared with the controllers' parameters.
    low, high: the closed range of every number of the key (None: no bound on that side);
    ``open_low``: the low bound itself is excluded.  ``inf_ok``: +inf is allowed (means "off").
    ``omit_default``: the key is left out of ``Scenario.data`` while it has its default (the keys of
    the plant's unmodelled effects, added with suite 2.0: a scenario that does not use them keeps the
    config.json, run identity and derived seeds it had before they existed).
    """

    section: str
    name: str
    kind: str
    default: Any
    unit: str
    doc: str
    low: float | None = None
    high: float | None = None
    open_low: bool = False
    inf_ok: bool = False
    choices: tuple[str, ...] = ()
    max_len: int = 0
    omit_default: bool = False

    def __post_init__(self) -> None:
        check_kind(self.kind, KEY_KINDS, f"scenario key '{self.dotted}'")
        if self.choices and self.kind != "str":
            raise ValueError(f"scenario key '{self.dotted}': choices need the kind 'str', not {self.kind!r}")

    @property
    def dotted(self) -> str:
        return f"{self.section}.{self.name}" if self.section else self.name

    def allowed(self) -> str:
        """What the key accepts, in words (used in error messages and the README table)."""
        if self.choices:
            return "one of " + ", ".join(self.choices)
        if self.kind == "str":
            return f"a string of at most {self.max_len} printable characters"
        if self.kind == "schedule":
            return (f"1 to {MAX_SCHEDULE:,} [time_s, mass_kg] pairs, times strictly increasing in [0, {MAX_TIME:g}] s, "
                    f"masses in [{self.low:g}, {self.high:g}] kg")
        fmt = "{:d}" if self.kind == "int" else "{:g}"
        lo = "" if self.low is None else ("> " if self.open_low else ">= ") + fmt.format(self.low)
        hi = "" if self.high is None else "<= " + fmt.format(self.high)
        rng = " and ".join(x for x in (lo, hi) if x)
        extra = " (inf = off)" if self.inf_ok else ""
        what = {"int": "an integer", "float": "a number", "vector": "one number per joint (or one for all)",
                "vec3": "3 numbers (x, y, z)", "schedule": "[[time_s, mass_kg], ...] pairs"}[self.kind]
        return f"{what}{', each ' if self.kind in ('vector', 'vec3') else ' '}{rng}{extra}".strip()


_K = Key
#: Every key of a scenario, in file order.
SCHEMA: tuple[Key, ...] = (
    _K("", "name", "str", "custom", "", "scenario name (directory names and tables use it)", max_len=100),
    _K("", "description", "str", "", "", "what the scenario tests and why", max_len=4000),
    _K("", "suite_version", "str", SUITE_VERSION, "", "version of the scenario suite the file belongs to", max_len=20),
    _K("", "duration", "float", 10.0, "s", "length of the run", low=0.0, high=3600.0, open_low=True),
    _K("", "sim_dt", "float", 0.001, "s", "physics step", low=1e-5, high=0.01),
    _K("", "control_dt", "float", 0.001, "s", "control period, a whole multiple of sim_dt", low=1e-5, high=1.0),
    _K("", "integrator", "str", "RK4", "", "MuJoCo's integrator (RK4 at 1 kHz is converged to < 0.1 % on paper; Euler needs a far smaller "
       "step)",
       choices=INTEGRATORS),
    _K("", "seed", "int", 0, "", "seeds all randomness (sensor noise)", low=0, high=2**63 - 1),
    _K("", "q0", "vector", [0.5, 1.0], "rad", "initial joint positions, inside the joint ranges "
       f"({_ranges_text()}: the model has hard stops there)", low=-math.pi, high=math.pi),
    _K("", "qd0", "vector", [0.0, 0.0], "rad/s", "initial joint velocities, |qd0| <= max_velocity", low=-1000.0, high=1000.0),
    _K("", "max_velocity", "float", 50.0, "rad/s", "divergence bound on |qd| (a run whose |qd| exceeds it is stopped as diverged)", low=0.0, high=1000.0, open_low=True),
    _K("reference", "kind", "str", "cosine", "", "cosine: q_m = amplitude (1 - cos 2 pi f t); hold: q_m = q0",
       choices=REFERENCE_KINDS),
    _K("reference", "amplitude_deg", "vector", [30.0, 45.0], "deg", "cosine amplitude (q_m spans 0 .. 2 x amplitude, which "
       "must stay inside the joint ranges)", low=-180.0, high=180.0),
    _K("reference", "frequency_hz", "float", 1.0, "Hz", "cosine frequency", low=0.0, high=100.0, open_low=True),
    _K("disturbance", "amplitude", "vector", [100.0, 100.0], "N m", "tau_d = amplitude sin(2 pi f t + phase), a plant force",
       low=-1e4, high=1e4),
    _K("disturbance", "frequency_hz", "float", 1.0, "Hz", "disturbance frequency", low=0.0, high=1000.0),
    _K("disturbance", "phase_deg", "float", 0.0, "deg", "disturbance phase", low=-360.0, high=360.0),
    _K("payload", "schedule", "schedule", [[0.0, 0.0]], "[[s, kg], ...]", "piecewise-constant payload mass (20 kg: 10x the "
       "rating); a switch acts from the first physics step at or after its time (exactly at it for multiples of sim_dt)", low=0.0, high=20.0),
    _K("payload", "offset", "vec3", [0.0, 0.0, 0.0], "m", "load centre relative to the tool site (position uncertainty)", low=-0.5, high=0.5),
    _K("payload", "radius", "float", 0.04, "m", "the load is a solid sphere of this radius", low=0.0, high=0.5,
       open_low=True),
    _K("noise", "q_std", "vector", [0.0, 0.0], "rad", "Gaussian noise on the measured q (seeded)", low=0.0, high=1.0),
    _K("noise", "qd_std", "vector", [0.0, 0.0], "rad/s", "Gaussian noise on the measured qd (seeded)", low=0.0, high=100.0),
    _K("limits", "torque", "vector", [math.inf, math.inf], "N m", "torque saturation of the commanded torque (default: none)",
       low=0.0, high=1e5, open_low=True, inf_ok=True),
    _K("limits", "control_delay", "int", 0, "periods", "control periods between sampling and applying the torque", low=0, high=1000),
    _K("plant", "friction_scale", "vector", [1.0, 1.0], "", "multiplies the plant's friction (all four coefficients)",
       low=0.0, high=10.0),
    _K("plant", "link1_inertia_scale", "float", 1.0, "", "multiplies link 1's true inertia (the controllers' "
       "nominal knowledge stays)",
       low=0.0, high=10.0, open_low=True),
    _K("plant", "link2_mass_scale", "float", 1.0, "", "multiplies link 2's true mass and inertia", low=0.0, high=10.0,
       open_low=True),
    _K("plant", "link2_com_scale", "float", 1.0, "", "multiplies link 2's true centre-of-mass distance", low=0.0,
       high=10.0, open_low=True),
    _K("plant", "armature_scale", "float", 1.0, "", "multiplies the true rotor inertias", low=0.0, high=10.0,
       open_low=True),
    # The plant's unmodelled effects (docs/plant.md): every default is off, and a key at its default is
    # left out of Scenario.data.
    _K("sensing", "encoder_cpr", "int", 0, "counts/rev", "encoder counts per revolution of the shaft it reads "
       "(sensing.encoder_side); the angle is measured as floor(angle / quantum) x quantum, quantum = 2 pi / cpr on "
       "the link, 2 pi / (cpr x drive.gear_ratio) on the motor; 0 = off (the exact angle)", low=0, high=2**40,
       omit_default=True),
    _K("sensing", "encoder_side", "str", "link", "", "where the encoder sits: link (after the gear) or motor "
       "(before it; reads the motor's angle, with [elasticity] the rotor's own)", choices=ENCODER_SIDES,
       omit_default=True),
    _K("sensing", "velocity", "str", "true", "", "the measured qd: true, or difference (as a drive does: the "
       "backward difference of the measured angle over control_dt, through a first-order low-pass)",
       choices=VELOCITY_SOURCES, omit_default=True),
    _K("sensing", "velocity_filter_hz", "float", math.inf, "Hz", "corner frequency of the differenced velocity's "
       "first-order low-pass (inf = no filter)", low=0.0, high=1e6, open_low=True, inf_ok=True, omit_default=True),
    _K("drive", "gear_ratio", "float", 100.0, "", "motor revolutions per joint revolution (assumption: a harmonic "
       "drive of ratio 100); scales a motor-side encoder's counts and the torque ripple's period",
       low=1.0, high=1e4, omit_default=True),
    _K("drive", "current_bandwidth_hz", "float", math.inf, "Hz", "the current (torque) loop as a first-order lag "
       "d tau / dt = 2 pi f (u - tau) on the saturated command u, exact between samples (inf = off: tau = u)",
       low=0.0, high=1e6, open_low=True, inf_ok=True, omit_default=True),
    _K("drive", "ripple_fraction", "float", 0.0, "", "torque ripple as a fraction of the torque: tau (1 + r sin(p N "
       "theta)), theta the motor's angle on the joint scale, N = gear_ratio, p = ripple_per_rev", low=0.0, high=0.5,
       omit_default=True),
    _K("drive", "ripple_nm", "vector", [0.0, 0.0], "N m", "torque ripple independent of the torque (cogging, on the "
       "joint side): + A sin(p N theta)", low=0.0, high=100.0, omit_default=True),
    _K("drive", "ripple_per_rev", "int", 2, "1/rev", "ripple periods per motor revolution (default: a harmonic "
       "drive's two per wave-generator revolution)", low=1, high=1000, omit_default=True),
    _K("friction", "static_ratio", "vector", [1.0, 1.0], "", "Stribeck friction: break-away (static) level F_s / F_c "
       "of each direction's Coulomb level; F = [F_c + (F_s - F_c) exp(-(qd / v_s)^2)] sign(qd) + viscous "
       "(1 = off)", low=1.0, high=5.0, omit_default=True),
    _K("friction", "stribeck_velocity", "vector", [0.05, 0.05], "rad/s", "Stribeck velocity v_s (the decay from F_s to "
       "F_c); with sim_dt it must keep the decay's explicit anti-damping stable (docs/plant.md)", low=0.0, high=10.0,
       open_low=True, omit_default=True),
    _K("elasticity", "stiffness", "vector", [math.inf, math.inf], "N m/rad", "joint elasticity: the gear as a spring "
       "between a motor rotor and the link (a two-mass joint; the motor's torque and the drive's friction act on the "
       "rotor, the disturbance and payload on the link); inf = rigid (off)", low=0.0, high=1e8, open_low=True,
       inf_ok=True, omit_default=True),
    _K("elasticity", "damping", "vector", [0.0, 0.0], "N m s/rad", "the gear's damping, parallel to its stiffness",
       low=0.0, high=1e4, omit_default=True),
    _K("elasticity", "rotor_inertia", "vector", [0.02, 0.027052], "kg m^2", "the rotor's inertia on the joint scale, moved "
       "from the rigid model's armature (T2, at most 0.027052) or link 1's own inertia (T1, at most 0.02) to the rotor",
       low=0.0, high=0.027052, open_low=True, omit_default=True),
    _K("elasticity", "backlash", "vector", [0.0, 0.0], "rad", "play of the gear (total, on the joint scale): the spring "
       "acts only outside a dead zone of this width (needs a finite stiffness)", low=0.0, high=0.05,
       omit_default=True),
)
SECTIONS = tuple(dict.fromkeys(k.section for k in SCHEMA if k.section))
_BY_DOTTED = {k.dotted: k for k in SCHEMA}


# ---------------------------------------------------------------------------------------------
# The typed scenario


@dataclass(frozen=True)
class ReferenceConfig:
    """The desired trajectory: kind ("cosine" or "hold"), amplitude_deg (n,) deg, frequency_hz Hz."""

    kind: str
    amplitude_deg: tuple[float, ...]
    frequency_hz: float


@dataclass(frozen=True)
class DisturbanceConfig:
    """tau_d = amplitude sin(2 pi frequency_hz t + phase_deg): amplitude (n,) N m, Hz, deg."""

    amplitude: tuple[float, ...]
    frequency_hz: float
    phase_deg: float


@dataclass(frozen=True)
class PayloadConfig:
    """schedule ((t s, mass kg), ...); offset (3,) m from the tool site; radius m (solid sphere)."""

    schedule: tuple[tuple[float, float], ...]
    offset: tuple[float, float, float]
    radius: float


@dataclass(frozen=True)
class NoiseConfig:
    """Gaussian sensor noise: q_std (n,) rad, qd_std (n,) rad/s."""

    q_std: tuple[float, ...]
    qd_std: tuple[float, ...]


@dataclass(frozen=True)
class LimitsConfig:
    """torque (n,) N m (inf: none); control_delay, control periods."""

    torque: tuple[float, ...]
    control_delay: int


@dataclass(frozen=True)
class SensingConfig:
    """The encoder (counts per revolution, link or motor side) and the source of the measured qd."""

    encoder_cpr: int
    encoder_side: str
    velocity: str
    velocity_filter_hz: float


@dataclass(frozen=True)
class DriveConfig:
    """The drive between command and joint: gear ratio, current-loop lag, torque ripple."""

    gear_ratio: float
    current_bandwidth_hz: float
    ripple_fraction: float
    ripple_nm: tuple[float, ...]
    ripple_per_rev: int


@dataclass(frozen=True)
class FrictionConfig:
    """Stribeck friction on top of the plant's friction law: static_ratio (n,) F_s / F_c, stribeck_velocity (n,) rad/s."""

    static_ratio: tuple[float, ...]
    stribeck_velocity: tuple[float, ...]


@dataclass(frozen=True)
class ElasticityConfig:
    """The two-mass joint: stiffness (n,) N m/rad (inf: rigid), damping (n,) N m s/rad, rotor_inertia (n,)
    kg m^2, backlash (n,) rad."""

    stiffness: tuple[float, ...]
    damping: tuple[float, ...]
    rotor_inertia: tuple[float, ...]
    backlash: tuple[float, ...]


@dataclass(frozen=True)
class PlantConfig:
    """Scale factors of the plant's true friction and inertia (model mismatch)."""

    friction_scale: tuple[float, ...]
    link1_inertia_scale: float
    link2_mass_scale: float
    link2_com_scale: float
    armature_scale: float


_SECTION_TYPES = {"reference": ReferenceConfig, "disturbance": DisturbanceConfig, "payload": PayloadConfig,
                  "noise": NoiseConfig, "limits": LimitsConfig, "plant": PlantConfig, "sensing": SensingConfig,
                  "drive": DriveConfig, "friction": FrictionConfig, "elasticity": ElasticityConfig}


def _frozen(v: Any) -> Any:
    return tuple(_frozen(x) for x in v) if isinstance(v, list) else v


@dataclass(frozen=True)
class Scenario:
    """A validated scenario (every key resolved).  ``source``: the built-in name or the file path."""

    name: str
    description: str
    suite_version: str
    duration: float
    sim_dt: float
    control_dt: float
    integrator: str
    seed: int
    q0: tuple[float, ...]
    qd0: tuple[float, ...]
    max_velocity: float
    reference: ReferenceConfig
    disturbance: DisturbanceConfig
    payload: PayloadConfig
    noise: NoiseConfig
    limits: LimitsConfig
    plant: PlantConfig
    sensing: SensingConfig
    drive: DriveConfig
    friction: FrictionConfig
    elasticity: ElasticityConfig
    source: str = "<dict>"

    @property
    def data(self) -> dict[str, Any]:
        """The resolved scenario as a plain dict (lists, floats): JSON-ready, and what identities hash.

        Keys marked ``omit_default`` are left out while they have their default (and so is a section
        left empty): from_dict restores them.
        """
        out: dict[str, Any] = {}
        for k in SCHEMA:
            section = getattr(self, k.section) if k.section else self
            v = copy.deepcopy(getattr(section, k.name))
            v = [list(r) for r in v] if k.kind == "schedule" else (list(v) if isinstance(v, tuple) else v)
            if k.omit_default and v == k.default:
                continue
            (out.setdefault(k.section, {}) if k.section else out)[k.name] = v
        return out

    def get(self, dotted: str) -> Any:
        """A value by its dotted key (``"reference.frequency_hz"``)."""
        section, _, key = dotted.rpartition(".")
        return getattr(getattr(self, section), key) if section else getattr(self, key)

    @property
    def steps_per_control(self) -> int:
        """Physics steps per control period."""
        return int(round(self.control_dt / self.sim_dt))

    @property
    def n_control(self) -> int:
        """Number of control periods in the run (rows of its time series)."""
        return int(math.floor(self.duration / self.control_dt + 1e-9))

    def to_json(self) -> str:
        return json.dumps(self.data, indent=2)

    def with_overrides(self, overrides: dict[str, Any]) -> Scenario:
        """A new scenario with dotted-key overrides applied (validated)."""
        return from_dict(_apply_overrides(self.data, overrides), self.source)


# ---------------------------------------------------------------------------------------------
# Validation


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _float(v: Any) -> float:
    """float(v), with an integer too large for a float as inf (then refused by the range check)."""
    try:
        return float(v)
    except OverflowError:
        return math.inf if v > 0 else -math.inf


def _number(k: Key, v: float, where: str) -> float:
    """Check one number of key k against its range; ScenarioError naming the key."""
    x = _float(v)
    if math.isinf(x) and x > 0 and k.inf_ok:
        return x
    below = k.low is not None and (x <= k.low if k.open_low else x < k.low)
    above = k.high is not None and x > k.high
    if not math.isfinite(x) or below or above:
        unit = f" {k.unit}" if k.unit and not k.unit.startswith("[") else ""
        raise ScenarioError(f"key '{k.dotted}': {where}{_short(v)}{unit} is not allowed; expected {k.allowed()}")
    return x


def _coerce(k: Key, value: Any) -> Any:
    """Type and range of one key's value (cross-key rules are in :func:`_check`)."""
    key = k.dotted
    if k.kind == "str":
        if not isinstance(value, str):
            raise ScenarioError(f"key '{key}': expected a string, got {_short(value)}")
        if k.choices and value not in k.choices:
            raise ScenarioError(f"key '{key}': {value[:40]!r} is not allowed; expected {k.allowed()}")
        if not k.choices and len(value) > k.max_len:
            raise ScenarioError(f"key '{key}': {len(value)} characters; expected {k.allowed()}")
        # Names land in tables, directory names and CSV cells: printable text only (a description
        # may also break lines).
        extra = "\n\t" if k.name == "description" else ""
        bad = next((c for c in value if not (c.isprintable() or c in extra)), None)
        if bad is not None:
            raise ScenarioError(f"key '{key}': holds the control character {bad!r}; expected {k.allowed()}")
        return value
    if k.kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"key '{key}': expected an integer, got {_short(value)}")
        if (k.low is not None and value < k.low) or (k.high is not None and value > k.high):  # exact, not as floats
            unit = f" {k.unit}" if k.unit and not k.unit.startswith("[") else ""
            raise ScenarioError(f"key '{key}': {_short(value)}{unit} is not allowed; expected {k.allowed()}")
        return value
    if k.kind == "float":
        if not _is_number(value):
            raise ScenarioError(f"key '{key}': expected a number, got {_short(value)}")
        return _number(k, value, "")
    if k.kind in ("vector", "vec3"):
        n = N_JOINTS if k.kind == "vector" else 3
        if k.kind == "vector" and _is_number(value):
            value = [value] * n
        if not isinstance(value, list) or len(value) != n or not all(_is_number(v) for v in value):
            what = f"{n} numbers (one per joint) or one number for all" if k.kind == "vector" else f"{n} numbers (x, y, z)"
            raise ScenarioError(f"key '{key}': expected {what}, got {_short(value)}")
        return [_number(k, v, f"entry {i} = " if n > 1 else "") for i, v in enumerate(value)]
    if k.kind == "schedule":
        ok = isinstance(value, list) and 0 < len(value) <= MAX_SCHEDULE and all(
            isinstance(r, list) and len(r) == 2 and all(_is_number(v) for v in r) for r in value)
        if not ok:
            raise ScenarioError(f"key '{key}': expected a non-empty list (at most {MAX_SCHEDULE:,} entries) of "
                                f"[time_s, mass_kg] pairs, e.g. [[0, 0], [2, 2.0]], got {_short(value)}")
        out = []
        last = -math.inf
        for i, (t, m) in enumerate(value):
            t, m = _float(t), _float(m)
            if not math.isfinite(t) or t < 0 or t > MAX_TIME:
                raise ScenarioError(f"key '{key}': entry {i} has time {t!r}; times must be in [0, {MAX_TIME:g}] s")
            if t <= last:
                raise ScenarioError(f"key '{key}': entry {i} has time {t!r}; times must increase strictly")
            if not math.isfinite(m) or m < 0 or m > k.high:
                raise ScenarioError(f"key '{key}': entry {i} has mass {m!r}; masses must be in [0, {k.high:g}] kg "
                                    "(10x the rating)")
            out.append([t, m])
            last = t
        return out
    raise AssertionError(k.kind)


def _short(v: Any) -> str:
    """repr(v), at most 80 characters (an integer too long to print is described instead)."""
    try:
        text = repr(v)
    except (ValueError, RecursionError):
        return f"a value of type {type(v).__name__} too large to print"
    return text if len(text) <= 80 else text[:77] + "..."


def _check(d: dict[str, Any]) -> None:
    """Rules that involve several keys."""
    ratio = d["control_dt"] / d["sim_dt"]
    if round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio):
        raise ScenarioError(
            f"key 'control_dt': {d['control_dt']!r} is not a whole multiple of sim_dt = {d['sim_dt']!r}; "
            f"expected a control period in s, a whole multiple of sim_dt (e.g. {d['sim_dt'] * max(1, round(ratio))!r})")
    if d["duration"] < d["control_dt"] * (1 - 1e-9):
        raise ScenarioError(f"key 'duration': {d['duration']!r} is shorter than one control period "
                            f"(control_dt = {d['control_dt']!r}); expected at least one period")
    periods = d["duration"] / d["control_dt"]
    if periods > MAX_CONTROL_PERIODS:
        raise ScenarioError(f"key 'duration': {d['duration']!r} s is {periods:.3g} control periods; at most "
                            f"{MAX_CONTROL_PERIODS:,} fit in memory (e.g. {MAX_CONTROL_PERIODS * d['control_dt']:g} s "
                            "at this control_dt); split the run")
    if max(abs(v) for v in d["qd0"]) > d["max_velocity"]:
        raise ScenarioError(f"key 'qd0': {d['qd0']!r} rad/s exceeds max_velocity = {d['max_velocity']!r}; "
                            "the run would diverge at t = 0")
    _check_joint_range(d)
    _check_elasticity(d)
    _check_stribeck(d)


#: The largest slope of the Stribeck decay (F_s - F_c)(1 - exp(-(v / v_s)^2)) is this times (F_s - F_c) / v_s.
STRIBECK_SLOPE = math.sqrt(2.0) * math.exp(-0.5)
#: Explicit stability bound of that slope: sim_dt x slope / inertia below this (docs/plant.md).
STRIBECK_STEP_LIMIT = 2.0


def _check_stribeck(d: dict[str, Any]) -> None:
    """The Stribeck decay is an explicit force in the passive callback: its anti-damping slope, on the
    plant's smallest inertia eigenvalue, must stay inside the step's stability bound."""
    from tt3000.models import EQ42_FRICTION

    fr = d["friction"]
    for i, joint in enumerate(models.JOINTS):
        ratio, vs = fr["static_ratio"][i], fr["stribeck_velocity"][i]
        if ratio == 1.0:
            continue
        fc = max(abs(EQ42_FRICTION[joint][2]), abs(EQ42_FRICTION[joint][3])) * d["plant"]["friction_scale"][i]
        slope = STRIBECK_SLOPE * (ratio - 1.0) * fc / vs
        inertia = _friction_inertia(d, i)
        if d["sim_dt"] * slope / inertia >= STRIBECK_STEP_LIMIT:
            vmin = d["sim_dt"] * STRIBECK_SLOPE * (ratio - 1.0) * fc / (STRIBECK_STEP_LIMIT * inertia)
            raise ScenarioError(
                f"key 'friction.stribeck_velocity': joint {i + 1}'s {vs!r} rad/s is too small for sim_dt = {d['sim_dt']!r} s "
                f"(the decay from F_s to F_c is an explicit force of slope up to {slope:.4g} N m s/rad on an inertia of "
                f"{inertia:.4g} kg m^2); expected a Stribeck velocity above {vmin:.3g} rad/s, or a smaller sim_dt")


def _friction_inertia(d: dict[str, Any], i: int) -> float:
    """The smallest inertia joint i's friction acts on: the plant's lambda_min(M), or the rotor's (elastic)."""
    from tt3000.models import LAMBDA_MIN_PLANT

    el = d["elasticity"]
    if math.isinf(el["stiffness"][i]):
        return LAMBDA_MIN_PLANT
    return min(LAMBDA_MIN_PLANT, el["rotor_inertia"][i] * d["plant"]["armature_scale"])


#: Largest sim_dt x omega of the gear's spring (RK4 is stable to 2.83 on the imaginary axis; docs/plant.md).
ELASTIC_STEP_LIMIT = 2.0


def _check_elasticity(d: dict[str, Any]) -> None:
    """Rotor inertia within what the rigid model holds; the spring's frequency resolved by the step;
    backlash only with a spring."""
    from tt3000.models import LAMBDA_MIN_PLANT, ROTOR_INERTIA_MAX

    el = d["elasticity"]
    for i, joint in enumerate(models.JOINTS):
        k, jm, play = el["stiffness"][i], el["rotor_inertia"][i], el["backlash"][i]
        if jm > ROTOR_INERTIA_MAX[joint]:
            raise ScenarioError(f"key 'elasticity.rotor_inertia': joint {i + 1}'s {jm!r} kg m^2 is more than the rigid "
                                f"model holds to move to the rotor; expected at most {ROTOR_INERTIA_MAX[joint]:g} kg m^2")
        if math.isinf(k):
            if play > 0.0:
                raise ScenarioError(f"key 'elasticity.backlash': joint {i + 1} has play {play!r} rad but a rigid gear; "
                                    "backlash needs a finite elasticity.stiffness (the spring outside the dead zone)")
            continue
        jm_s = jm * d["plant"]["armature_scale"]
        omega = math.sqrt(k * (1.0 / jm_s + 1.0 / LAMBDA_MIN_PLANT))
        if d["sim_dt"] * omega >= ELASTIC_STEP_LIMIT:
            raise ScenarioError(
                f"key 'elasticity.stiffness': joint {i + 1}'s {k!r} N m/rad gives the gear a resonance up to {omega:.4g} rad/s, "
                f"too fast for sim_dt = {d['sim_dt']!r} s (sim_dt x omega = {d['sim_dt'] * omega:.3g}); expected sim_dt below "
                f"{ELASTIC_STEP_LIMIT / omega:.3g} s (0.5 / omega for an accurate resonance), or a softer gear")


def _check_joint_range(d: dict[str, Any]) -> None:
    """q0 and the whole reference inside the model's joint ranges (the arm has hard stops there)."""
    lo, hi = models.joint_ranges()
    ref = d["reference"]
    for i, (q, a, b) in enumerate(zip(d["q0"], lo, hi)):
        if not a <= q <= b:
            raise ScenarioError(f"key 'q0': joint {i + 1} starts at {q!r} rad, outside its range "
                                f"[{a:.4f}, {b:.4f}] rad (the arm's hard stops)")
        if ref["kind"] == "cosine":
            peak = 2.0 * math.radians(ref["amplitude_deg"][i])
            if not a <= peak <= b:
                raise ScenarioError(
                    f"key 'reference.amplitude_deg': joint {i + 1} would be asked to reach {math.degrees(peak):.1f} deg, "
                    f"outside its range [{math.degrees(a):.1f}, {math.degrees(b):.1f}] deg (q_m spans 0 .. 2 x amplitude)")


def defaults() -> dict[str, Any]:
    """The resolved default scenario (every key), as a dict."""
    out: dict[str, Any] = {}
    for k in SCHEMA:
        (out.setdefault(k.section, {}) if k.section else out)[k.name] = copy.deepcopy(k.default)
    return out


def _unknown(dotted: str) -> ScenarioError:
    """The error for an unknown dotted key, with the close matches (a key of the same name in
    another section too, e.g. 'frequency_hz' -> 'reference.frequency_hz')."""
    from tt3000.runner.config.suggest import close_matches, hint

    section, _, key = dotted.rpartition(".")
    if dotted in SECTIONS:
        keys = [k.dotted for k in SCHEMA if k.section == dotted]
        return ScenarioError(f"key '{dotted}' is a section, not a key; set one of its keys, e.g. --set {keys[0]}=...; "
                             f"keys: {', '.join(keys)}")
    if section and section not in SECTIONS:
        return ScenarioError(f"key '{dotted}': unknown section '{section}'{hint(close_matches(section, SECTIONS))}; "
                             f"sections: {', '.join(SECTIONS)}")
    allowed = [k.name for k in SCHEMA if k.section == section]
    where = f"[{section}]" if section else "the top level"
    hits = [f"{section}.{h}" if section else h for h in close_matches(key, allowed)]
    hits += [k.dotted for k in SCHEMA if k.name == key and k.dotted != dotted]
    if not hits:
        hits = close_matches(dotted, [k.dotted for k in SCHEMA])
    return ScenarioError(f"key '{dotted}': unknown key in {where}{hint(hits)}; allowed there: {', '.join(allowed)}")


def _apply_overrides(data: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    for dotted, value in overrides.items():
        if dotted not in _BY_DOTTED:
            raise _unknown(dotted)
        section, _, key = dotted.rpartition(".")
        if section:
            if not isinstance(data.get(section, {}), dict):
                data[section] = {}
            data.setdefault(section, {})[key] = value
        else:
            data[key] = value
    return data


def from_dict(raw: dict[str, Any], source: str = "<dict>") -> Scenario:
    """Validate a (possibly partial) scenario dict; missing keys take their defaults."""
    if not isinstance(raw, dict):
        raise ScenarioError(f"a scenario is a table of keys, got {_short(raw)}")
    data = defaults()
    for key, value in raw.items():
        if key in SECTIONS:
            if not isinstance(value, dict):
                raise ScenarioError(f"key '{key}': expected a table [{key}], got {_short(value)}")
            for sub, subval in value.items():
                k = _BY_DOTTED.get(f"{key}.{sub}")
                if k is None:
                    raise _unknown(f"{key}.{sub}")
                data[key][sub] = _coerce(k, subval)
        elif key in _BY_DOTTED:
            data[key] = _coerce(_BY_DOTTED[key], value)
        else:
            raise _unknown(str(key))
    _check(data)
    top = {k.name: _frozen(data[k.name]) for k in SCHEMA if not k.section}
    sections = {s: cls(**{n: _frozen(v) for n, v in data[s].items()}) for s, cls in _SECTION_TYPES.items()}
    return Scenario(**top, **sections, source=source)


# ---------------------------------------------------------------------------------------------
# Built-in scenarios and loading


def builtin_dir() -> Path:
    return Path(str(files("tt3000.runner.scenarios")))


def builtin_names() -> list[str]:
    return sorted(p.stem for p in builtin_dir().glob("*.toml"))


def load_scenario(name_or_path: str | Path, overrides: dict[str, Any] | None = None) -> Scenario:
    """A built-in scenario by name or a TOML file by path, with dotted-key overrides applied."""
    text = str(name_or_path)
    if not text.strip() or "\x00" in text:
        raise ScenarioError(f"scenario {text[:100]!r}: expected a built-in name (tt3000 list) or a path to a .toml file")
    path = Path(name_or_path)
    try:
        path.exists()
    except OSError as exc:
        raise ScenarioError(f"scenario {text[:100]!r}: not a usable path ({exc.strerror or exc}); give a built-in name "
                            "(tt3000 list) or a path to a .toml file") from None
    if text in builtin_names():
        path = builtin_dir() / f"{text}.toml"
        source = text
    elif path.suffix == ".toml" or path.exists():
        source = text
        if path.is_dir():
            raise ScenarioError(f"scenario {text!r} is a directory; give a scenario .toml file or a built-in name "
                                "(tt3000 list)")
        if path.exists() and not path.is_file():
            raise ScenarioError(f"scenario {text!r} is not a regular file (a pipe, a device or standard input); "
                                "save the scenario to a .toml file and give its path")
        if not path.is_file():
            raise ScenarioError(f"scenario file {text!r} does not exist")
    else:
        from tt3000.runner.config.suggest import did_you_mean

        names = builtin_names()
        raise ScenarioError(f"scenario {text[:100]!r}: no built-in scenario of that name and no .toml file"
                            f"{did_you_mean(text, names)} (tt3000 list shows the {len(names)} built-ins; a file "
                            "path ends in .toml)")
    try:
        raw = read_toml(path, f"scenario {source!r}")
    except FileFormatError as exc:
        raise ScenarioError(str(exc)) from None
    if overrides:
        for dotted in overrides:
            if dotted not in _BY_DOTTED:
                raise _unknown(dotted)
        _apply_overrides(raw, overrides)
    try:
        return from_dict(raw, source)
    except ScenarioError as exc:
        raise ScenarioError(f"scenario {source!r}: {exc}") from None


# ---------------------------------------------------------------------------------------------
# The scenario table (README.md shows it; tests/test_hardening.py checks that it is this)


def _fmt_default(v: Any) -> str:
    if isinstance(v, str):
        return f'`"{v}"`' if v else '`""`'
    if isinstance(v, list):
        return "`[" + ", ".join(_fmt_default(x).strip("`") for x in v) + "]`"
    if isinstance(v, float):
        return f"`{v:g}`"
    return f"`{v}`"


def markdown_table() -> str:
    """Every scenario key as a Markdown table: dotted key, unit, default, what is allowed, meaning."""
    lines = ["| key | unit | default | allowed | meaning |", "|---|---|---|---|---|"]
    for k in SCHEMA:
        cells = [f"`{k.dotted}`", k.unit, _fmt_default(k.default), k.allowed(), k.doc]
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return "\n".join(lines) + "\n"
