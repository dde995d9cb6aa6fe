"""The contract kit for controller authors: ``check_controller(cls_or_spec, **params)`` in your own pytest.

.. code-block:: python

    from tt3000.runner.testing import check_controller
    from my_package.controller import MyController

    def test_contract():
        check_controller(MyController)                 # the class, with its default parameters
        check_controller("my_controller", kp=800.0)     # by its registered name, with parameters

What it checks (each violation is an ``AssertionError`` whose message names the controller, the
check, and where it happened):

1. **loads by name**: a registered name (or, for a class, every name it is registered under) loads
   this very class through the entry-point group ``tt3000.controllers``, without a name conflict.
2. **parameters**: the class constructs with ``params``; an unknown keyword raises
   :class:`~controllers.base.ConfigError` naming the key; for a :class:`~controllers.base.ControllerBase`
   every declared :class:`~controllers.base.Param` has a doc and accepts its own default given
   explicitly (a default of None, "derive it in configure", is not passed).
3. **finite (n,) torques**: ``configure`` / ``reset`` / ``update`` on a 2-joint :class:`ArmInfo`
   (built here from the nominal model, without MuJoCo) return finite torques of shape (n,) along a
   tracking trajectory and over a sweep of states across the joint ranges (at the limits, at
   q2 = 0 and where eq. 4.2's M is singular, at +-qd_max and at rest); ``telemetry`` returns a
   mapping of str to numbers with the same keys and shapes at every call; nothing of the
   ArmInfo is modified; one update takes less than the runner's time limit.
4. **control periods**: the same at control_dt = 0.0002, 0.001 and 0.004 s and with finite torque
   limits.
5. **deterministic**: a fresh instance given the same inputs returns bit-identical torques and
   telemetry, and ``reset`` on a used instance restores its initial state.
6. **no simulator**: importing the controller's module in a fresh interpreter imports neither
   mujoco nor rerun.

Importing this module is cheap: it needs numpy, :mod:`tt3000.controllers.base`, :mod:`tt3000.models` (data only)
and :mod:`tt3000.runner.config.registry`, never mujoco.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from tt3000.controllers.base import ArmInfo, ConfigError, JointState, Param, Reference
from tt3000.runner.config import registry
from tt3000.runner.config.arm import designer_arm

__all__ = [
    "CONTROL_DTS",
    "ContractReport",
    "FORBIDDEN_MODULES",
    "UNKNOWN_PARAM",
    "check_controller",
    "nominal_arm_info",
]

#: Control periods (s) at which every controller must work (the suite runs 250 Hz .. 5 kHz).
CONTROL_DTS = (0.0002, 0.001, 0.004)
#: Modules a controller's module must not import.
FORBIDDEN_MODULES = ("mujoco", "rerun")
#: The keyword used to check that unknown parameters are rejected.
UNKNOWN_PARAM = "tt3000_no_such_parameter"

#: The runner's limit on one update: this many control periods, and at least MIN_UPDATE_LIMIT s, of the CPU
#: time of the thread that runs it (docs/limits.md: waiting for a core on a busy machine does not count).
UPDATE_LIMIT_PERIODS = 1000.0
MIN_UPDATE_LIMIT = 1.0
#: CPU seconds the first update of an instance may use (the runner's allowance for imports and loading).
LOAD_ALLOWANCE = 120.0

_TRAJECTORY_STEPS = 300
_SEED = 20_240_607


def nominal_arm_info(control_dt: float = 0.001, torque_limit: float | tuple[float, float] = math.inf) -> ArmInfo:
    """The ArmInfo the runner gives a controller, built without MuJoCo.

    control_dt: s, the control period.  torque_limit: N m, one value or one per joint (inf: none).
    The nominal model is eq. 4.2 as printed (a4 = a2) with its identified friction table; the link
    lengths, joint ranges and rated payload are the MJCF's: ``tt3000.runner.config.arm.designer_arm``,
    which the plant uses too.
    """
    return designer_arm(control_dt, torque_limit)


@dataclass
class ContractReport:
    """What :func:`check_controller` checked (it raises AssertionError on the first violation).

    registered_as: the entry-point names that load the class (empty if it is not installed).
    updates: number of ``update`` calls made.  max_abs_tau: N m, the largest |torque| returned.
    mean_update_s, max_update_s: s, wall time of one ``update`` + ``telemetry``.
    """

    spec: str
    cls: type
    origin: str
    registered_as: tuple[str, ...]
    checks: list[str] = field(default_factory=list)
    updates: int = 0
    max_abs_tau: float = 0.0
    mean_update_s: float = 0.0
    max_update_s: float = 0.0

    def __str__(self) -> str:
        reg = ", ".join(self.registered_as) or "not registered (install the package to check loading by name)"
        lines = [
            f"{self.spec}: {self.cls.__module__}.{self.cls.__qualname__} from {self.origin}",
            f"  registered as: {reg}",
            f"  {self.updates} updates, max |tau| = {self.max_abs_tau:.4g} N m, "
            f"update {self.mean_update_s * 1e6:.1f} us mean, {self.max_update_s * 1e6:.1f} us max",
        ]
        lines += [f"  ok: {c}" for c in self.checks]
        return "\n".join(lines)


# -- inputs -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Step:
    t: float
    state: JointState
    ref: Reference


def _trajectory(dt: float, steps: int = _TRAJECTORY_STEPS) -> list[_Step]:
    """The study's references (30 deg, 45 deg)(1 - cos 2 pi t) with the arm converging from q0 = (0.5, 1.0) rad."""
    rng = np.random.default_rng(_SEED)
    t = np.arange(steps) * dt
    amp = np.radians([30.0, 45.0])
    w = 2.0 * math.pi
    tt = t[:, None]
    q_m = amp * (1.0 - np.cos(w * tt))
    qd_m = amp * w * np.sin(w * tt)
    qdd_m = amp * w * w * np.cos(w * tt)
    q0 = np.array([0.5, 1.0])
    tau_c, a_r, w_r, ph = 0.2, 0.02, 2.0 * math.pi * 2.3, np.array([0.0, 1.0])
    dev = q0 * np.exp(-tt / tau_c) + a_r * np.sin(w_r * tt + ph) - a_r * np.sin(ph)
    ddev = -q0 / tau_c * np.exp(-tt / tau_c) + a_r * w_r * np.cos(w_r * tt + ph)
    q = q_m + dev + rng.normal(0.0, 1e-5, dev.shape)
    qd = qd_m + ddev + rng.normal(0.0, 1e-3, dev.shape)
    return [_Step(float(t[k]), JointState(q[k], qd[k]), Reference(q_m[k], qd_m[k], qdd_m[k])) for k in range(steps)]


def _sweep(arm: ArmInfo, t0: float, dt: float) -> list[_Step]:
    """States across the joint ranges: limits, q2 = 0 and det M_eq4.2 = 0, +-qd_max, rest, and random points."""
    rng = np.random.default_rng(_SEED + 1)
    lo, hi = arm.q_range[:, 0], arm.q_range[:, 1]
    vmax = arm.qd_max
    nom = arm.nominal  # eq. 4.2 (a4 = a2): det M = a2 (a1 - a2) - a3^2 cos^2 q2 = 0 at |q2| = 25.4 deg
    ratio = nom.a2 * (nom.a1 - nom.a2) / (nom.a3 * nom.a3) if nom.a3 else 2.0
    q2_sing = math.acos(math.sqrt(ratio)) if 0.0 < ratio < 1.0 else 0.5
    qs = [
        np.array([lo[0], lo[1]]), np.array([hi[0], hi[1]]), np.array([lo[0], hi[1]]), np.array([hi[0], lo[1]]),
        np.array([0.0, 0.0]), np.array([0.0, 1e-12]), np.array([0.0, q2_sing]), np.array([0.0, -q2_sing]),
        np.array([0.5, 1.0]),
    ]
    qds = [np.zeros(2), vmax.copy(), -vmax, np.array([vmax[0], -vmax[1]]), np.array([1e-12, -1e-12])]
    points: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
    for q in qs:
        for qd in qds:
            points.append((q, qd, q.copy(), np.zeros(2), np.zeros(2)))
    for _ in range(30):
        q = rng.uniform(lo, hi)
        qd = rng.uniform(-vmax, vmax)
        q_m = np.clip(q + rng.normal(0.0, 0.3, 2), lo, hi)
        points.append((q, qd, q_m, rng.uniform(-vmax, vmax), rng.uniform(-60.0, 60.0, 2)))
    return [
        _Step(t0 + k * dt, JointState(q, qd), Reference(q_m, qd_m, qdd_m))
        for k, (q, qd, q_m, qd_m, qdd_m) in enumerate(points)
    ]


# -- checks -------------------------------------------------------------------------------------


class _Checker:
    def __init__(self, cls: type, params: dict[str, Any], label: str, report: ContractReport) -> None:
        self.cls = cls
        self.params = params
        self.label = label
        self.report = report
        self._times: list[float] = []

    def fail(self, what: str) -> AssertionError:
        return AssertionError(f"{self.label}: {what}")

    def construct(self, **extra: Any) -> Any:
        kwargs = {**self.params, **extra}
        try:
            return self.cls(**kwargs)
        except Exception as exc:  # noqa: BLE001 - reported as a contract violation
            raise self.fail(f"constructing it with {kwargs!r} raised {type(exc).__name__}: {exc}") from exc

    def configured(self, arm: ArmInfo, where: str) -> Any:
        ctrl = self.construct()
        try:
            ctrl.configure(arm)
        except Exception as exc:  # noqa: BLE001
            raise self.fail(f"configure() {where} raised {type(exc).__name__}: {exc}") from exc
        return ctrl

    def run(self, ctrl: Any, steps: list[_Step], dt: float, where: str, reset: bool = True) -> tuple[np.ndarray, list]:
        """reset at the first step's state (if asked), then update + telemetry at every step; (N, n) torques."""
        n = len(steps[0].state.q)
        if reset:
            try:
                ctrl.reset(steps[0].t, steps[0].state)
            except Exception as exc:  # noqa: BLE001
                raise self.fail(f"reset() {where} raised {type(exc).__name__}: {exc}") from exc
        taus = np.zeros((len(steps), n))
        tels: list[dict[str, np.ndarray]] = []
        shapes: dict[str, tuple[int, ...]] | None = None
        update_limit = max(MIN_UPDATE_LIMIT, UPDATE_LIMIT_PERIODS * dt)
        for k, s in enumerate(steps):
            limit = update_limit if k or self.report.updates else LOAD_ALLOWANCE
            at = (f"{where}, step {k} (t = {s.t:.4f} s, q = {s.state.q.tolist()}, qd = {s.state.qd.tolist()}, "
                  f"q_m = {s.ref.q_m.tolist()})")
            t0 = time.perf_counter()
            c0 = time.thread_time()
            try:
                out = ctrl.update(s.t, dt, s.state, s.ref)
            except Exception as exc:  # noqa: BLE001
                raise self.fail(f"update() raised {type(exc).__name__}: {exc} at {at}") from exc
            try:
                tel = ctrl.telemetry()
            except Exception as exc:  # noqa: BLE001
                raise self.fail(f"telemetry() raised {type(exc).__name__}: {exc} at {at}") from exc
            elapsed = time.perf_counter() - t0
            cpu = time.thread_time() - c0
            self._times.append(elapsed)
            if cpu > limit:
                raise self.fail(
                    f"one update took {cpu:.3f} s of CPU time at {at}; the runner fails a run above {limit:g} s "
                    f"({UPDATE_LIMIT_PERIODS:g} control periods, at least {MIN_UPDATE_LIMIT:g} s, of CPU time; the "
                    f"first update may take {LOAD_ALLOWANCE:g} s)"
                )
            taus[k] = self._torque(out, n, at)
            tel_arrays = self._telemetry(tel, at)
            now = {kk: a.shape for kk, a in tel_arrays.items()}
            if shapes is None:
                shapes = now
            elif now != shapes:
                raise self.fail(
                    f"telemetry() changed its keys or shapes at {at}: first call {shapes}, now {now}; "
                    "the runner logs the keys and shapes of the first call"
                )
            tels.append(tel_arrays)
        self.report.updates += len(steps)
        self.report.max_abs_tau = max(self.report.max_abs_tau, float(np.max(np.abs(taus))))
        return taus, tels

    def _torque(self, out: Any, n: int, at: str) -> np.ndarray:
        try:
            tau = np.array(out, dtype=float)
        except (TypeError, ValueError):
            raise self.fail(
                f"update() returned {type(out).__name__} {out!r}, expected an array of {n} torques (N m), at {at}"
            ) from None
        if tau.shape != (n,):
            raise self.fail(f"update() returned torques of shape {tau.shape}, expected ({n},), at {at}")
        if not np.all(np.isfinite(tau)):
            raise self.fail(f"update() returned non-finite torques {tau.tolist()} at {at}")
        return tau

    def _telemetry(self, tel: Any, at: str) -> dict[str, np.ndarray]:
        if not isinstance(tel, Mapping):
            raise self.fail(f"telemetry() returned {type(tel).__name__}, expected a mapping of str to numbers, at {at}")
        out: dict[str, np.ndarray] = {}
        for k, v in tel.items():
            if not isinstance(k, str):
                raise self.fail(f"telemetry() key {k!r} is {type(k).__name__}, expected str, at {at}")
            try:
                a = np.array(v, dtype=float)
            except (TypeError, ValueError):
                raise self.fail(
                    f"telemetry() value of '{k}' is {type(v).__name__} {v!r}, expected a float or an array of "
                    f"floats, at {at}"
                ) from None
            out[k] = a
        return out

    def timing(self) -> None:
        if self._times:
            self.report.mean_update_s = float(np.mean(self._times))
            self.report.max_update_s = float(np.max(self._times))


def _same(a: tuple[np.ndarray, list], b: tuple[np.ndarray, list]) -> str | None:
    """None if torques and telemetry are bit-identical, else where they first differ."""
    ta, tb = a[0], b[0]
    for k in range(min(len(ta), len(tb))):
        if not np.array_equal(ta[k], tb[k]):
            return f"step {k}: torques {ta[k].tolist()} vs {tb[k].tolist()}"
        ea, eb = a[1][k], b[1][k]
        for key in ea:
            if key in eb and not np.array_equal(ea[key], eb[key], equal_nan=True):
                return f"step {k}: telemetry '{key}' {ea[key].tolist()} vs {eb[key].tolist()}"
    return None


def _arm_copy_values(arm: ArmInfo) -> dict[str, np.ndarray]:
    fr = arm.nominal.friction
    return {
        "torque_limit": arm.torque_limit.copy(), "q_range": arm.q_range.copy(), "qd_max": arm.qd_max.copy(),
        "friction": np.concatenate([fr.fv_minus, fr.fv_plus, fr.fc_minus, fr.fc_plus]),
    }


def _check_arm_untouched(chk: _Checker, arm: ArmInfo, before: dict[str, np.ndarray], where: str) -> None:
    after = _arm_copy_values(arm)
    for k, v in before.items():
        if not np.array_equal(v, after[k]):
            raise chk.fail(f"ArmInfo.{k} was modified in place {where} ({v.tolist()} -> {after[k].tolist()}); "
                           "copy arrays before changing them")


def _import_probe(cls: type) -> tuple[str, str, str] | None:
    """How a fresh interpreter imports the class's module: ('module', name, file) or ('file', name, path)."""
    modname = cls.__module__
    module = sys.modules.get(modname)
    path = getattr(module, "__file__", None) or ""
    if modname == "__main__" or modname.startswith(registry.FILE_MODULE_PREFIX):
        return ("file", modname, path) if path else None
    return ("module", modname, path)


_PROBE = r"""
import importlib, importlib.util, json, sys
mode, name, path, forbidden = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4].split(",")
if mode == "module":
    try:
        importlib.import_module(name)
    except ModuleNotFoundError as exc:
        if exc.name != name or not path:
            raise
        mode = "file"
if mode == "file":
    spec = importlib.util.spec_from_file_location("tt3000_kit_probe", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["tt3000_kit_probe"] = module
    spec.loader.exec_module(module)
print(json.dumps(sorted(m for m in forbidden if m in sys.modules)))
"""


def _check_no_simulator(chk: _Checker, cls: type) -> str:
    probe = _import_probe(cls)
    if probe is None:
        return "no simulator import: skipped (the class's module has no file)"
    mode, name, path = probe
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if isinstance(p, str) and p)
    env.setdefault("MUJOCO_GL", "disable")
    try:
        r = subprocess.run(
            [sys.executable, "-c", _PROBE, mode, name, path, ",".join(FORBIDDEN_MODULES)],
            capture_output=True, text=True, timeout=120, env=env,
        )
    except subprocess.TimeoutExpired:
        raise chk.fail(f"importing module '{name}' in a fresh interpreter took more than 120 s") from None
    if r.returncode != 0:
        tail = "\n".join(r.stderr.strip().splitlines()[-6:])
        raise chk.fail(f"importing module '{name}' in a fresh interpreter failed:\n{tail}")
    imported = json.loads(r.stdout.strip().splitlines()[-1])
    if imported:
        raise chk.fail(
            f"importing its module '{name}' imports {', '.join(imported)}; a controller sees only what a servo "
            "drive gives it and must not touch the simulator (import only numpy/scipy and tt3000.controllers.base)"
        )
    return f"importing '{name}' imports none of {', '.join(FORBIDDEN_MODULES)}"


def _check_params(chk: _Checker) -> list[str]:
    done = []
    chk.construct()
    done.append(f"constructs with {chk.params!r}" if chk.params else "constructs with its defaults")
    try:
        chk.cls(**{**chk.params, UNKNOWN_PARAM: 1.0})
    except ConfigError as exc:
        if UNKNOWN_PARAM not in str(exc):
            raise chk.fail(f"an unknown parameter raised ConfigError without naming the key: {exc}") from exc
    except Exception as exc:  # noqa: BLE001
        raise chk.fail(
            f"an unknown parameter '{UNKNOWN_PARAM}' raised {type(exc).__name__} ({exc}), expected ConfigError "
            "naming the key (subclass tt3000.controllers.base.ControllerBase, or raise ConfigError yourself)"
        ) from exc
    else:
        raise chk.fail(
            f"an unknown parameter '{UNKNOWN_PARAM}' was accepted; a typo in a gain must be an error "
            "(ConfigError naming the key), not silently ignored"
        )
    done.append("an unknown parameter raises ConfigError naming the key")
    declared = getattr(chk.cls, "declared_params", None)
    if callable(declared):
        decl = declared()
        for key, p in decl.items():
            if not isinstance(p, Param):
                raise chk.fail(f"parameter '{key}' is declared as {type(p).__name__}, expected tt3000.controllers.base.Param")
            if not isinstance(p.doc, str) or not p.doc.strip():
                raise chk.fail(f"parameter '{key}' has no doc (one line, with its unit)")
        # None conventionally means "not given: derive it in configure"; it is not a value to pass.
        defaults = {k: p.default for k, p in decl.items() if p.default is not None}
        try:
            chk.cls(**defaults)
        except Exception as exc:  # noqa: BLE001
            raise chk.fail(
                f"passing every declared parameter at its own default raised {type(exc).__name__}: {exc}"
            ) from exc
        done.append(f"{len(decl)} declared parameter(s) documented; explicit defaults accepted")
    return done


def _resolve_target(cls_or_spec: type | str) -> tuple[type, str, str, tuple[str, ...]]:
    """(class, what was asked for, origin, registered names)."""
    if isinstance(cls_or_spec, str):
        spec = cls_or_spec
        try:
            cls, origin = registry.resolve(spec)
        except registry.RegistryError as exc:
            hint = ""
            if ":" not in spec:
                hint = " (is its package installed in this environment, e.g. `pip install -e .`?)"
            raise AssertionError(f"controller {spec!r} does not load by name: {exc}{hint}") from None
        names = tuple(registry.registered_names(cls)) if ":" in spec else (spec, *(
            n for n in registry.registered_names(cls) if n != spec))
        return cls, spec, origin, names
    cls = cls_or_spec
    if not isinstance(cls, type):
        raise TypeError(f"check_controller: expected a class or a spec string, got {type(cls).__name__}")
    for m in registry.REQUIRED_METHODS:
        if not callable(getattr(cls, m, None)):
            raise AssertionError(
                f"{cls.__module__}.{cls.__qualname__} is not a controller: missing method {m}() "
                "(see controllers/base.py)"
            )
    names = tuple(registry.registered_names(cls))
    module = sys.modules.get(cls.__module__)
    origin = getattr(module, "__file__", None) or cls.__module__
    return cls, f"{cls.__module__}:{cls.__qualname__}", origin, names


def check_controller(cls_or_spec: type | str, /, **params: Any) -> ContractReport:
    """Check a controller against the plug-in contract; raise AssertionError naming the first violation.

    cls_or_spec: the controller class, or a spec as ``tt3000 run --controller`` takes it (a registered
    NAME, ``module:Class`` or ``path/file.py:Class``).  params: keyword parameters given to every
    instance (as ``--param``).  Returns a :class:`ContractReport` of what was checked.  Takes well
    under a second for a controller whose update costs ~100 us.
    """
    cls, spec, origin, names = _resolve_target(cls_or_spec)
    report = ContractReport(spec=spec, cls=cls, origin=origin, registered_as=names)
    display = getattr(cls, "name", "") or (names[0] if names else cls.__name__)
    label = f"controller '{display}' ({cls.__module__}.{cls.__qualname__})"
    chk = _Checker(cls, dict(params), label, report)

    # 1. loads by name
    for name in names:
        try:
            loaded, _origin = registry.resolve(name)
        except registry.RegistryError as exc:
            raise chk.fail(f"does not load by its registered name '{name}': {exc}") from None
        if loaded is not cls:
            raise chk.fail(
                f"the name '{name}' loads {loaded.__module__}.{loaded.__qualname__}, not this class"
            )
    own = getattr(cls, "name", "")
    if names and isinstance(own, str) and own and own not in names:
        raise chk.fail(
            f"its name attribute is '{own}' but it is registered as {', '.join(names)}; the runner's messages "
            "use the name attribute, so make them the same"
        )
    if names:
        report.checks.append(f"loads by name ({', '.join(names)}) from {report.origin}")
    else:
        report.checks.append("loads by name: skipped (not registered in tt3000.controllers)")

    # 2. parameters
    report.checks += _check_params(chk)

    # 3, 5: the nominal period: trajectory + sweep, determinism, reset restores
    dt = 0.001
    arm = nominal_arm_info(dt)
    before = _arm_copy_values(arm)
    steps = _trajectory(dt)
    sweep = _sweep(arm, steps[-1].t + dt, dt)
    a = chk.configured(arm, f"with control_dt = {dt:g} s")
    first = chk.run(a, steps, dt, f"trajectory at control_dt = {dt:g} s")
    swept = chk.run(a, sweep, dt, "sweep of states across the joint ranges", reset=False)
    _check_arm_untouched(chk, arm, before, "by configure/reset/update")
    report.checks.append(f"finite ({arm.n},) torques and consistent telemetry over {len(steps)} tracking steps "
                         f"and {len(sweep)} states across the joint ranges")
    b = chk.configured(nominal_arm_info(dt), f"with control_dt = {dt:g} s (second instance)")
    first_b = chk.run(b, steps, dt, "trajectory, second instance")
    swept_b = chk.run(b, sweep, dt, "sweep, second instance", reset=False)
    diff = _same(first, first_b) or _same(swept, swept_b)
    if diff:
        raise chk.fail(f"two fresh instances given the same inputs differ at {diff}; use no global or "
                       "wall-clock state (randomness only from a seeded numpy Generator)")
    again = chk.run(a, steps, dt, "trajectory after a second reset()")
    diff = _same(first, again)
    if diff:
        raise chk.fail(f"after a second reset() the same inputs give different outputs at {diff}; reset() must "
                       "set every estimate, integrator and filter back to its initial value")
    report.checks.append("same inputs give bit-identical outputs (fresh instance; reset() restores)")

    # 4. other control periods and finite torque limits
    for dt_k in CONTROL_DTS:
        if dt_k == dt:
            continue
        arm_k = nominal_arm_info(dt_k)
        c = chk.configured(arm_k, f"with control_dt = {dt_k:g} s")
        chk.run(c, _trajectory(dt_k), dt_k, f"trajectory at control_dt = {dt_k:g} s")
    arm_lim = replace(nominal_arm_info(dt), torque_limit=np.array([60.0, 60.0]))
    c = chk.configured(arm_lim, "with torque_limit = 60 N m")
    chk.run(c, steps, dt, "trajectory with torque_limit = 60 N m")
    report.checks.append(f"finite torques at control_dt = {', '.join(f'{d:g}' for d in CONTROL_DTS)} s "
                         "and with torque_limit = 60 N m")

    # 6. no simulator
    report.checks.append(_check_no_simulator(chk, cls))
    chk.timing()
    return report
