"""The controller plug-in contract of tt3000-bench.

A controller is any class with these four methods (subclassing :class:`ControllerBase` is optional):

.. code-block:: python

    class Controller(Protocol):
        def configure(self, arm: ArmInfo) -> None: ...
        def reset(self, t: float, state: JointState) -> None: ...
        def update(self, t: float, dt: float, state: JointState, ref: Reference) -> np.ndarray: ...
        def telemetry(self) -> Mapping[str, float | np.ndarray]: ...

Lifecycle (after ros2_control): the runner constructs the class with keyword-only gains, calls
``configure`` once with what a designer knows of the arm (:class:`ArmInfo`), ``reset`` at the start
of a run, then ``update`` once per control period from the simulation's control callback, and
``telemetry`` right after each ``update``.  ``update`` returns the joint torques, shape (n,), N m;
the runner holds them (zero-order hold) until the next control period.

A controller sees measured joint positions and velocities only (:class:`JointState`), the desired
trajectory (:class:`Reference`) and the nominal model in :class:`ArmInfo`.  It never sees
accelerations, the simulator or the true payload.  Nothing in this package imports mujoco.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from tt3000.controllers.kinds import PARAM_KINDS, check_kind

__all__ = [
    "API_VERSION",
    "ArmInfo",
    "ConfigError",
    "Controller",
    "ControllerBase",
    "ControllerError",
    "FrictionLaw",
    "FrictionParts",
    "JointState",
    "NominalModel",
    "Param",
    "Reference",
]

#: Version of this contract, "major.minor".  The major number is raised on any incompatible change of
#: the classes below (a removed or renamed class, field, method or argument, a changed meaning or
#: unit, or a changed import path); the minor number on compatible additions.  docs/plugins.md lists
#: the changes.  2.0: the contract is imported as tt3000.controllers.base (it was controllers.base),
#: the kit as tt3000.runner.testing (was runner.testing); FrictionLaw.parts() added.
API_VERSION = "2.0"


class ConfigError(ValueError):
    """A controller parameter or configuration is invalid; the message names it and says what is allowed.

    Raised by constructors (unknown key, wrong type, out of range) and by ``configure`` (an arm the
    controller cannot work with).  The runner reports it as bad input: exit code 2, nothing written.
    """


class ControllerError(RuntimeError):
    """A controller cannot go on (for example its model became singular); ends the run as failed.

    Raise it from ``update`` with a message saying why; the run's status becomes "failed" and the
    message names the controller.
    """


def _frozen(x: Any) -> bool:
    """x is a float64 vector nobody can write: read-only, and so is the array that owns its memory."""
    if type(x) is not np.ndarray or x.dtype != np.float64 or x.ndim != 1 or x.flags.writeable:
        return False
    base = x.base
    return base is None or (isinstance(base, np.ndarray) and not base.flags.writeable)


def _readonly(x: Any, name: str, n: int | None = None) -> np.ndarray:
    """x as a read-only float (n,) array: x itself when it is one already (no one can change it), else a copy."""
    if _frozen(x):
        a = x
    else:
        a = np.array(x, dtype=float, copy=True).reshape(-1)
        a.flags.writeable = False
    if n is not None and a.shape != (n,):
        raise ValueError(f"{name}: expected shape ({n},), got {a.shape}")
    return a


@dataclass(frozen=True, slots=True)
class JointState:
    """Measured joint state, what a servo drive reports.

    q: (n,) rad, joint positions.  qd: (n,) rad/s, joint velocities.  Read-only arrays: a read-only
    float64 vector (whose memory is read-only too) is kept as given, anything else is copied.
    """

    q: np.ndarray
    qd: np.ndarray

    def __post_init__(self) -> None:
        q = _readonly(self.q, "JointState.q")
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "qd", _readonly(self.qd, "JointState.qd", q.size))


@dataclass(frozen=True, slots=True)
class Reference:
    """Desired trajectory at one instant.

    q_m: (n,) rad.  qd_m: (n,) rad/s.  qdd_m: (n,) rad/s^2.  Read-only arrays, kept or copied as in
    :class:`JointState`.
    """

    q_m: np.ndarray
    qd_m: np.ndarray
    qdd_m: np.ndarray

    def __post_init__(self) -> None:
        q = _readonly(self.q_m, "Reference.q_m")
        object.__setattr__(self, "q_m", q)
        object.__setattr__(self, "qd_m", _readonly(self.qd_m, "Reference.qd_m", q.size))
        object.__setattr__(self, "qdd_m", _readonly(self.qdd_m, "Reference.qdd_m", q.size))


@dataclass(frozen=True)
class FrictionLaw:
    """Eq. 4.2's friction: F_i = F_v,i(sign qd_i) qd_i + F_c,i(sign qd_i), coefficients by direction.

    fv_minus, fv_plus: (n,) N m s/rad, viscous coefficient moving in the -q / +q direction.
    fc_minus, fc_plus: (n,) N m, Coulomb term moving in the -q / +q direction (fc_minus < 0).
    At qd_i = 0 the law is undefined; :meth:`torque` returns 0 there.
    """

    fv_minus: np.ndarray
    fv_plus: np.ndarray
    fc_minus: np.ndarray
    fc_plus: np.ndarray

    def __post_init__(self) -> None:
        for name in ("fv_minus", "fv_plus", "fc_minus", "fc_plus"):
            object.__setattr__(self, name, _readonly(getattr(self, name), f"FrictionLaw.{name}"))

    def torque(self, qd: np.ndarray) -> np.ndarray:
        """Friction torque the motors must overcome at joint velocity qd (n,) rad/s; (n,) N m."""
        qd = np.asarray(qd, dtype=float)
        pos = qd > 0.0
        neg = qd < 0.0
        return np.where(pos, self.fv_plus * qd + self.fc_plus, 0.0) + np.where(
            neg, self.fv_minus * qd + self.fc_minus, 0.0
        )

    def scaled(self, factor: float | Sequence[float]) -> FrictionLaw:
        """All four coefficients multiplied by factor (scalar or (n,))."""
        f = np.asarray(factor, dtype=float)
        return FrictionLaw(self.fv_minus * f, self.fv_plus * f, self.fc_minus * f, self.fc_plus * f)

    def parts(self) -> FrictionParts:
        """The law split into a symmetric and an asymmetric part (how a simulator applies it).

        For qd != 0, F(qd) = b qd + c sign(qd) + d |qd| + o exactly, with b, c the symmetric viscous
        and Coulomb coefficients and d |qd| + o the remainder; at rest the Coulomb part c sign(0)
        spans the stiction window, which o shifts to exactly [f_c-, f_c+].
        """
        return FrictionParts(
            viscous=0.5 * (self.fv_minus + self.fv_plus),
            coulomb=0.5 * (self.fc_plus - self.fc_minus),
            viscous_asym=0.5 * (self.fv_plus - self.fv_minus),
            offset=0.5 * (self.fc_plus + self.fc_minus),
        )


@dataclass(frozen=True)
class FrictionParts:
    """FrictionLaw.parts(): F(qd) = viscous qd + coulomb sign(qd) + viscous_asym |qd| + offset, each (n,).

    viscous: N m s/rad, (f_v- + f_v+)/2.  coulomb: N m, (f_c+ - f_c-)/2.
    viscous_asym: N m s/rad, (f_v+ - f_v-)/2.  offset: N m, (f_c+ + f_c-)/2.
    """

    viscous: np.ndarray
    coulomb: np.ndarray
    viscous_asym: np.ndarray
    offset: np.ndarray


@dataclass(frozen=True)
class NominalModel:
    """A two-link planar arm model in the lumped form of eq. 4.2 (what a designer has identified).

    M11 = a1 + 2 a3 cos q2,  M12 = a2 + a3 cos q2,  M22 = a4  (kg m^2; eq. 4.2 has a4 = a2)
    h1 = -a3 (2 qd1 qd2 + qd2^2) sin q2,  h2 = a3 qd1^2 sin q2
    M(q) qdd + h(q, qd) + F(qd) = tau.

    link_lengths: (l1, l2) m, T1 axis to T2 axis and T2 axis to the tool flange.
    """

    a1: float
    a2: float
    a3: float
    a4: float
    friction: FrictionLaw
    link_lengths: tuple[float, float]

    @property
    def n(self) -> int:
        """Number of joints (2)."""
        return 2

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q), (2, 2) kg m^2."""
        c = math.cos(float(q[1]))
        m12 = self.a2 + self.a3 * c
        return np.array([[self.a1 + 2.0 * self.a3 * c, m12], [m12, self.a4]])

    def bias(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Centrifugal and Coriolis torques h(q, qd), (2,) N m (no gravity: vertical axes)."""
        s = math.sin(float(q[1]))
        qd1, qd2 = float(qd[0]), float(qd[1])
        return np.array([-self.a3 * (2.0 * qd1 * qd2 + qd2 * qd2) * s, self.a3 * qd1 * qd1 * s])

    def inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, friction: bool = True) -> np.ndarray:
        """tau = M(q) qdd + h(q, qd) (+ F(qd)), (2,) N m."""
        tau = self.mass_matrix(q) @ np.asarray(qdd, dtype=float) + self.bias(q, qd)
        if friction:
            tau = tau + self.friction.torque(qd)
        return tau

    def with_payload(self, mass: float) -> NominalModel:
        """The model with a point mass (kg) at the tool flange: a1 += m (l1^2 + l2^2), a2, a4 += m l2^2, a3 += m l1 l2."""
        l1, l2 = self.link_lengths
        return NominalModel(
            a1=self.a1 + mass * (l1 * l1 + l2 * l2),
            a2=self.a2 + mass * l2 * l2,
            a3=self.a3 + mass * l1 * l2,
            a4=self.a4 + mass * l2 * l2,
            friction=self.friction,
            link_lengths=self.link_lengths,
        )


@dataclass(frozen=True)
class ArmInfo:
    """What a controller designer knows of the arm; never the simulator's truth.

    joint_names: names of the n joints, in order.
    control_dt: s, the control period at which ``update`` is called.
    torque_limit: (n,) N m, actuator limits (inf where the scenario sets none).
    q_range: (n, 2) rad, joint ranges.
    qd_max: (n,) rad/s, the velocity range the designer expects (for bounds of the dynamics).
    nominal: the identified model (eq. 4.2 of the study with its friction table).
    payload_rating: kg, the rated payload of the arm.
    extra: further designer knowledge, by name (empty unless a scenario provides some).
    """

    joint_names: tuple[str, ...]
    control_dt: float
    torque_limit: np.ndarray
    q_range: np.ndarray
    qd_max: np.ndarray
    nominal: NominalModel
    payload_rating: float
    extra: Mapping[str, Any] = field(default_factory=dict)

    @property
    def n(self) -> int:
        """Number of joints, len(joint_names)."""
        return len(self.joint_names)


@runtime_checkable
class Controller(Protocol):
    """The plug-in contract.  Any class with these methods is a controller.

    The constructor takes the parameters as keyword arguments only and raises :class:`ConfigError`
    naming an unknown key (:class:`ControllerBase` does both).
    """

    def configure(self, arm: ArmInfo) -> None:
        """Once, before any run: read the gains for ``arm.n`` joints and allocate; may raise ConfigError."""
        ...

    def reset(self, t: float, state: JointState) -> None:
        """Start of a run at time t (s) and measured state: every estimate back to its initial value."""
        ...

    def update(self, t: float, dt: float, state: JointState, ref: Reference) -> np.ndarray:
        """Once per control period: t (s), dt = arm.control_dt (s); the joint torques, finite, (n,) N m."""
        ...

    def telemetry(self) -> Mapping[str, float | np.ndarray]:
        """Right after each update: name -> number or array, the same keys and shapes at every call."""
        ...


@dataclass(frozen=True)
class Param:
    """Declaration of one controller parameter.

    default: the value used when the parameter is not given.
    doc: one line, with the unit.
    kind: "float", "int", "bool", "str", "vector" (a number or one per joint) or "list" (numbers, any length);
    the names of :mod:`tt3000.controllers.kinds`, shared with the scenario's keys.
    low, high: allowed closed range for numbers (None: unbounded).  For "vector" each entry.
    choices: allowed values of a "str" parameter.
    tune: (low, high) search range for ``tt3000 tune`` (log-uniform when both > 0), or None if not tuned.
    """

    default: Any
    doc: str
    kind: str = "float"
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] | None = None
    tune: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        try:
            check_kind(self.kind, PARAM_KINDS, "Param")
        except ValueError as exc:
            raise ConfigError(str(exc)) from None

    def coerce(self, name: str, value: Any) -> Any:
        """Check and convert a value; raise ConfigError naming the parameter and what is allowed."""
        kind = self.kind
        if kind == "str":
            if not isinstance(value, str):
                raise ConfigError(f"parameter '{name}': expected a string, got {value!r}")
            if self.choices is not None and value not in self.choices:
                raise ConfigError(f"parameter '{name}': {value!r} is not one of {', '.join(map(repr, self.choices))}")
            return value
        if kind == "bool":
            if not isinstance(value, bool):
                raise ConfigError(f"parameter '{name}': expected true or false, got {value!r}")
            return value
        if kind == "int":
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise ConfigError(f"parameter '{name}': expected an integer, got {value!r}")
            self._check_range(name, float(value))
            return int(value)
        if kind == "float":
            v = self._number(name, value)
            self._check_range(name, v)
            return v
        if kind in ("vector", "list"):
            if isinstance(value, (list, tuple, np.ndarray)):
                if kind == "list" and len(value) == 0:
                    raise ConfigError(f"parameter '{name}': expected a non-empty list of numbers")
                vals = tuple(self._number(name, v) for v in value)
            elif kind == "vector":
                vals = (self._number(name, value),)
            else:
                raise ConfigError(f"parameter '{name}': expected a list of numbers, got {value!r}")
            for v in vals:
                self._check_range(name, v)
            return vals[0] if (kind == "vector" and len(vals) == 1) else vals
        raise AssertionError(kind)  # __post_init__ admits PARAM_KINDS only

    @staticmethod
    def _number(name: str, value: Any) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise ConfigError(f"parameter '{name}': expected a number, got {value!r}")
        v = float(value)
        if not math.isfinite(v):
            raise ConfigError(f"parameter '{name}': expected a finite number, got {value!r}")
        return v

    def _check_range(self, name: str, v: float) -> None:
        if self.low is not None and v < self.low:
            raise ConfigError(f"parameter '{name}': {v:g} is below the allowed minimum {self.low:g}")
        if self.high is not None and v > self.high:
            raise ConfigError(f"parameter '{name}': {v:g} is above the allowed maximum {self.high:g}")


class ControllerBase:
    """Optional base class: declared, validated keyword-only parameters and a default telemetry.

    Subclasses declare ``params: ClassVar[dict[str, Param]]``, a ``name`` and a one-line
    ``description``, and implement ``configure``, ``reset`` and ``update``.  The constructor takes the
    parameters as keyword arguments only; an unknown key raises :class:`ConfigError` naming it.
    Validated values are in ``self.p`` (a dict); :meth:`vector` expands per-joint values.

    ``presets`` (optional) adds the parameter ``gains``: its value names a preset whose values
    replace the defaults; parameters given explicitly override the preset.  ``configure`` stores the
    ArmInfo in ``self.arm``; ``reset`` does nothing and ``telemetry`` returns ``{}`` unless overridden.
    """

    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    params: ClassVar[dict[str, Param]] = {}
    #: Named parameter sets, e.g. {"paper": {"gamma": 5.0}}, selected with the parameter "gains".
    presets: ClassVar[dict[str, dict[str, Any]]] = {}

    def __init__(self, **params: Any) -> None:
        """Validate the keyword parameters; ConfigError names an unknown key or a bad value."""
        allowed = dict(self.params)
        if self.presets:
            allowed.setdefault("gains", Param("default", "named gain preset", kind="str",
                                              choices=("default", *self.presets)))
        unknown = sorted(set(params) - set(allowed))
        if unknown:
            raise ConfigError(
                f"{type(self).__name__}: unknown parameter {', '.join(repr(u) for u in unknown)}; "
                f"allowed: {', '.join(sorted(allowed)) or '(none)'}"
            )
        values = {k: p.default for k, p in allowed.items()}
        preset = params.get("gains", "default")
        if self.presets:
            preset = allowed["gains"].coerce("gains", preset)
            values.update(self.presets.get(preset, {}))
        for k, v in params.items():
            values[k] = allowed[k].coerce(k, v)
        self.p: dict[str, Any] = values
        self.arm: ArmInfo | None = None

    @classmethod
    def declared_params(cls) -> dict[str, Param]:
        """Every parameter the constructor accepts, with its declaration."""
        out = dict(cls.params)
        if cls.presets:
            out.setdefault("gains", Param("default", "named gain preset", kind="str", choices=("default", *cls.presets)))
        return out

    def vector(self, key: str, n: int) -> np.ndarray:
        """Parameter ``key`` as an (n,) array: a scalar is broadcast, a list must have n entries."""
        v = self.p[key]
        if isinstance(v, tuple):
            if len(v) != n:
                raise ConfigError(f"parameter '{key}': expected one number or {n} (one per joint), got {len(v)}")
            return np.array(v, dtype=float)
        return np.full(n, float(v))

    def configure(self, arm: ArmInfo) -> None:
        """Store ``arm`` in ``self.arm``; override to read gains and allocate (call super first)."""
        self.arm = arm

    def reset(self, t: float, state: JointState) -> None:  # noqa: B027 - optional hook
        """Start of a run; override to put every estimate, integrator and filter back to its initial value."""
        pass

    def update(self, t: float, dt: float, state: JointState, ref: Reference) -> np.ndarray:
        """The joint torques for this control period, finite, (n,) N m; subclasses implement it."""
        raise NotImplementedError

    def telemetry(self) -> Mapping[str, float | np.ndarray]:
        """Signals to log after each update (name -> float or fixed-shape array); none by default."""
        return {}
