"""A small MLP policy from a data file, run as a controller without torch: the learned rival.

The policy file is data, never code (docs/gym.md, "Policy files"): a TOML header and an ``.npz``
beside it with the weights (read with ``allow_pickle=False``).  The header carries the wrapper stack
the policy was trained in, so bringing a policy back needs no hand work:

* observation: cast to ``dtype`` (float32, as the environment gave it), then, if ``normalize``,
  ``clip((obs - obs_mean) / sqrt(obs_var + epsilon), -clip, clip)`` (SB3's VecNormalize, frozen);
* network: ``layers`` [10, h1, ..., 2], arrays ``W0, b0, W1, b1, ...``; ``hidden_activation`` relu or
  tanh; ``output_activation`` tanh or identity; evaluated in float64 with numpy;
* action: ``mode`` "normalized" (``clip(a, -1, 1) x scale`` N m, a rounded to float32 as the
  environment's action space has it) or "torque" (N m as given), decided
  every ``decimation`` control periods at the training ``control_dt`` and held (a run at another
  rate holds it for the same time, rounded to whole periods, at least one);
* base (optional): a registered controller and its parameters, run every period; the policy's torque
  adds to it (residual mode).
"""

from __future__ import annotations

import math
import tomllib
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from tt3000.controllers.base import ArmInfo, ConfigError, JointState, Param, Reference
from tt3000.controllers.policy import OBSERVATION_LABELS, PolicyController, observation

FORMAT = "tt3000-policy/1"
#: The learned rival shipped with the package (examples/train_sac.py wrote it).
SHIPPED = Path(__file__).resolve().parent / "learned" / "sac_residual.toml"
N_OBS = len(OBSERVATION_LABELS)
#: Bounds that keep a policy file small and its evaluation cheap.
MAX_LAYERS = 8
MAX_WIDTH = 1024
MAX_WEIGHTS_BYTES = 16 * 2**20
MAX_HEADER_BYTES = 256 * 2**10
ACTIVATIONS = {"relu": lambda x: np.maximum(x, 0.0), "tanh": np.tanh, "identity": lambda x: x}


def _fail(where: str, what: str) -> ConfigError:
    return ConfigError(f"{where}: {what}")


def _numbers(value: Any, n: int, where: str, positive: bool = False) -> np.ndarray:
    a = np.asarray(value, dtype=float) if not isinstance(value, (str, bool)) else None
    if a is not None and a.ndim == 0:
        a = np.full(n, float(a))
    if a is None or a.shape != (n,) or not np.all(np.isfinite(a)) or (positive and np.any(a <= 0)):
        raise _fail(where, f"expected {n} finite numbers{' > 0' if positive else ''}, got {value!r}")
    return a


class PolicySpec:
    """A policy file, read and checked: the network, the observation and action stack, the base controller."""

    def __init__(self, path: str | Path) -> None:
        p = Path(path)
        where = f"policy file {str(p)!r}"
        if not p.is_file():
            raise _fail(where, "is not a file (give the .toml header of a policy; relative to the working directory)")
        if p.suffix.lower() != ".toml":
            raise _fail(where, "expected the .toml header (it names the .npz of the weights)")
        if p.stat().st_size > MAX_HEADER_BYTES:
            raise _fail(where, f"is larger than {MAX_HEADER_BYTES} bytes")
        try:
            with p.open("rb") as f:
                h = tomllib.load(f)
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            raise _fail(where, f"cannot be read: {type(exc).__name__}: {exc}") from None
        if h.get("format") != FORMAT:
            raise _fail(where, f"format {h.get('format')!r} is not {FORMAT!r}")
        self.path, self.header = p, h
        net, obs, act, base = (h.get(k, {}) for k in ("network", "observation", "action", "base"))
        for name, table in (("network", net), ("observation", obs), ("action", act), ("base", base)):
            if not isinstance(table, dict):
                raise _fail(where, f"[{name}] must be a table")
        layers = net.get("layers")
        if not (isinstance(layers, list) and 2 <= len(layers) <= MAX_LAYERS + 1
                and all(isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= MAX_WIDTH for n in layers)):
            raise _fail(where, f"[network] layers must be 2 .. {MAX_LAYERS + 1} widths in 1 .. {MAX_WIDTH}, got {layers!r}")
        if layers[0] != N_OBS or layers[-1] != 2:
            raise _fail(where, f"[network] layers must start at {N_OBS} (the observation) and end at 2, got {layers}")
        self.hidden = net.get("hidden_activation", "relu")
        self.output = net.get("output_activation", "tanh")
        for key, value in (("hidden_activation", self.hidden), ("output_activation", self.output)):
            if value not in ACTIVATIONS:
                raise _fail(where, f"[network] {key} {value!r} is not one of {', '.join(ACTIVATIONS)}")
        weights = net.get("weights")
        if not isinstance(weights, str) or not weights.endswith(".npz") or Path(weights).is_absolute() \
                or ".." in Path(weights).parts:
            raise _fail(where, f"[network] weights must name an .npz beside the header, got {weights!r}")
        wpath = p.parent / weights
        if not wpath.is_file():
            raise _fail(where, f"weights file {str(wpath)!r} is missing")
        if wpath.stat().st_size > MAX_WEIGHTS_BYTES:
            raise _fail(where, f"weights file is larger than {MAX_WEIGHTS_BYTES} bytes")
        try:
            with np.load(wpath, allow_pickle=False) as z:
                arrays = {k: np.array(z[k]) for k in z.files}
        except (OSError, ValueError) as exc:
            raise _fail(where, f"weights file cannot be read: {type(exc).__name__}: {exc}") from None
        self.layers: list[tuple[np.ndarray, np.ndarray]] = []
        for i, (n_in, n_out) in enumerate(zip(layers[:-1], layers[1:])):
            W, b = arrays.get(f"W{i}"), arrays.get(f"b{i}")
            if W is None or b is None or W.shape != (n_out, n_in) or b.shape != (n_out,) \
                    or W.dtype.kind != "f" or b.dtype.kind != "f":
                raise _fail(where, f"weights: W{i} ({n_out}, {n_in}) and b{i} ({n_out},) float arrays are required")
            W, b = W.astype(np.float64), b.astype(np.float64)
            if not (np.all(np.isfinite(W)) and np.all(np.isfinite(b))):
                raise _fail(where, f"weights: W{i} or b{i} has non-finite entries")
            self.layers.append((W, b))
        self.obs_dtype = {"float32": np.float32, "float64": np.float64}.get(obs.get("dtype", "float32"))
        if self.obs_dtype is None:
            raise _fail(where, f"[observation] dtype must be float32 or float64, got {obs.get('dtype')!r}")
        self.normalize = obs.get("normalize", False)
        if not isinstance(self.normalize, bool):
            raise _fail(where, "[observation] normalize must be true or false")
        if self.normalize:
            self.obs_mean = _numbers(arrays.get("obs_mean"), N_OBS, f"{where}: weights obs_mean")
            self.obs_var = _numbers(arrays.get("obs_var"), N_OBS, f"{where}: weights obs_var")
            if np.any(self.obs_var < 0):
                raise _fail(where, "weights: obs_var has negative entries")
            self.epsilon = float(_numbers(obs.get("epsilon", 1e-8), 1, f"{where}: [observation] epsilon", True)[0])
            self.clip = float(_numbers(obs.get("clip", 10.0), 1, f"{where}: [observation] clip", True)[0])
            self.obs_std = np.sqrt(self.obs_var + self.epsilon)
        self.mode = act.get("mode", "normalized")
        if self.mode not in ("normalized", "torque"):
            raise _fail(where, f"[action] mode must be 'normalized' or 'torque', got {self.mode!r}")
        self.scale = _numbers(act.get("scale", 1.0), 2, f"{where}: [action] scale", True)
        k = act.get("decimation", 1)
        if isinstance(k, bool) or not isinstance(k, int) or not 1 <= k <= 1000:
            raise _fail(where, f"[action] decimation must be an integer in 1 .. 1000, got {k!r}")
        self.decimation = k
        self.control_dt = float(_numbers(act.get("control_dt", 0.001), 1, f"{where}: [action] control_dt", True)[0])
        self.base_name = base.get("controller")
        self.base_params = base.get("params", {})
        if self.base_name is not None and not isinstance(self.base_name, str):
            raise _fail(where, "[base] controller must be a registered controller's name")
        if not isinstance(self.base_params, dict):
            raise _fail(where, "[base] params must be a table")

    def env_kwargs(self) -> dict[str, Any]:
        """The arguments of tt3000/ArmTracking-v0 that rebuild this policy's training wrapper stack.

        ``gymnasium.make(id, scenario=..., **spec.env_kwargs())`` then ``spec.action(obs)`` per step is
        the controller's run, bit for bit, at the training control_dt.
        """
        kw: dict[str, Any] = {"decimation": self.decimation,
                              "observation_dtype": "float32" if self.obs_dtype is np.float32 else "float64"}
        if self.mode == "normalized":
            kw["action_scale"] = self.scale.tolist()
        else:
            kw["action"] = "torque"
        if self.base_name is not None:
            kw["base_controller"], kw["base_params"] = self.base_name, dict(self.base_params)
        return kw

    def action(self, obs: np.ndarray) -> np.ndarray:
        """The network's output (2,) for the observation (10,), through the observation stack."""
        x = np.asarray(obs).astype(self.obs_dtype).astype(np.float64)
        if self.normalize:
            x = np.clip((x - self.obs_mean) / self.obs_std, -self.clip, self.clip)
        hidden, last = ACTIVATIONS[self.hidden], len(self.layers) - 1
        for i, (W, b) in enumerate(self.layers):
            x = W @ x + b
            x = hidden(x) if i < last else ACTIVATIONS[self.output](x)
        return x

    def torque(self, a: np.ndarray) -> np.ndarray:
        """The action as N m (before the base controller's torque)."""
        if self.mode == "torque":
            return np.asarray(a, dtype=np.float64)
        # A normalised action is float32, as the environment's action space (and the agent) had it.
        return np.clip(np.asarray(a).astype(np.float32).astype(np.float64), -1.0, 1.0) * self.scale


def _base_class(name: str) -> type:
    """A registered controller's class by name (the entry points of tt3000.controllers)."""
    found = [ep for ep in entry_points(group="tt3000.controllers") if ep.name == name]
    if not found:
        names = sorted(ep.name for ep in entry_points(group="tt3000.controllers"))
        raise ConfigError(f"[base] controller {name!r} is not registered (registered: {', '.join(names)})")
    return found[0].load()


class MLPPolicy(PolicyController):
    """A policy file (TOML header + .npz weights) run as a controller: a numpy MLP, its wrapper stack, a base."""

    name = "mlp_policy"
    description = "an MLP policy from a data file (TOML header + .npz weights), with its residual base and decimation"
    params: ClassVar[dict[str, Param]] = {
        "policy": Param("", "the policy file's .toml header ('' = the shipped SAC residual, learned/sac_residual.toml)",
                        kind="str"),
    }

    def __init__(self, **params: Any) -> None:
        super().__init__(**params)
        self.spec = PolicySpec(self.p["policy"] or SHIPPED)
        self._base = None
        if self.spec.base_name is not None:
            cls = _base_class(self.spec.base_name)
            try:
                self._base = cls(**self.spec.base_params)
            except (TypeError, ValueError) as exc:
                raise ConfigError(f"[base] controller {self.spec.base_name!r}: {exc}") from None
        self._held = np.zeros(2)
        self._n = 0
        self._k = self.spec.decimation

    def configure(self, arm: ArmInfo) -> None:
        super().configure(arm)
        if arm.n != 2:
            raise ConfigError(f"mlp_policy: the policy is for 2 joints, the arm has {arm.n}")
        # The same hold time as in training, in whole control periods.
        self._k = max(1, int(round(self.spec.decimation * self.spec.control_dt / float(arm.control_dt))))
        if self._base is not None:
            self._base.configure(arm)

    def reset(self, t0: float, state: JointState) -> None:
        self._n = 0
        self._held = np.zeros(2)
        if self._base is not None:
            self._base.reset(t0, state)

    def update(self, t: float, dt: float, state: JointState, ref: Reference) -> np.ndarray:
        if self._n % self._k == 0:
            self._held = self.spec.torque(self.spec.action(observation(state, ref)))
        self._n += 1
        if self._base is None:
            return self._held
        return np.asarray(self._base.update(t, dt, state, ref), dtype=np.float64) + self._held

    def telemetry(self) -> dict[str, Any]:
        return dict(self._base.telemetry()) if self._base is not None else {}

    def policy(self, obs: np.ndarray) -> np.ndarray:
        return self.spec.torque(self.spec.action(obs))


def save_policy(header_path: str | Path, arrays: dict[str, np.ndarray], header: dict[str, Any]) -> None:
    """Write a policy file: the .npz of ``arrays`` named by header["network"]["weights"], then the header."""
    p = Path(header_path)
    np.savez(p.parent / header["network"]["weights"], **{k: np.asarray(v) for k, v in arrays.items()})
    p.write_text(_toml({"format": FORMAT, "controller": "mlp_policy", **header}), encoding="utf-8")


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return repr(f) if math.isfinite(f) else ("inf" if f > 0 else "-inf" if f < 0 else "nan")
    if isinstance(v, str):
        import json

        return json.dumps(v)
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    return "[" + ", ".join(_toml_value(x) for x in v) + "]"


def _toml(doc: dict[str, Any]) -> str:
    top = [f"{k} = {_toml_value(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    tables = [f"\n[{k}]\n" + "\n".join(f"{kk} = {_toml_value(vv)}" for kk, vv in v.items())
              for k, v in doc.items() if isinstance(v, dict)]
    return "\n".join(top) + "\n" + "\n".join(tables) + "\n"
