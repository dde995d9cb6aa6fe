"""A linear policy of the observation, tau = W obs + b, with its weights from a data file or parameters.

    obs = (q, qd, q_m, qd_m, qdd_m)   (10,): measured q rad, qd rad/s; reference rad, rad/s, rad/s^2
    tau = W obs + b                   W (2, 10), b (2,) N m

The weights come from a data file (``--param weights=FILE``), never code:

* ``.npz`` (numpy): arrays ``W`` (2, 10) and ``b`` (2,); other arrays are ignored; read with
  ``allow_pickle=False``.
* ``.toml``: ``W`` (2 rows of 10 numbers, or 20 numbers row by row) and ``b`` (2 numbers) in a
  ``[params]`` table, ``controller = "linear_policy"`` optional, any other table (``[tune]``,
  provenance) ignored.  Such a file is also a params file: ``--params-file FILE`` passes ``W`` and
  ``b`` as parameters, which is what ``sweep`` needs (its ``--param`` goes to every controller).

Without a file, ``W`` (20 numbers, row by row) and ``b`` are parameters; their defaults are the
``pd`` controller's law (Kp = 1500 N m/rad, Kd = 20 N m s/rad on each joint), so the default
linear policy is PD.  The learned baseline is ``benchmarks/learned/linear_policy.toml``
(docs/gym.md: how it was trained).  A relative path is taken from the working directory.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from tt3000.controllers.base import ArmInfo, ConfigError, Param
from tt3000.controllers.policy import OBSERVATION_LABELS, PolicyController

N_OBS = len(OBSERVATION_LABELS)
N_JOINTS = 2


def pd_weights(kp: float = 1500.0, kd: float = 20.0) -> np.ndarray:
    """W (2, 10) of the PD law tau = Kp (q_m - q) + Kd (qd_m - qd), the same gains on both joints."""
    W = np.zeros((N_JOINTS, N_OBS))
    for j in range(N_JOINTS):
        W[j, 0 + j], W[j, 2 + j], W[j, 4 + j], W[j, 6 + j] = -kp, -kd, kp, kd
    return W


_PD_W = tuple(float(v) for v in pd_weights().ravel())


def _matrix(value: Any, where: str) -> np.ndarray:
    a = np.asarray(value, dtype=float) if not isinstance(value, str) else None
    if a is None or a.size != N_JOINTS * N_OBS or a.ndim not in (1, 2) or (a.ndim == 2 and a.shape != (N_JOINTS, N_OBS)):
        raise ConfigError(f"{where}: W must be {N_JOINTS} x {N_OBS} numbers (2 rows of 10, or 20 row by row), "
                          f"got {getattr(a, 'shape', type(value).__name__)}")
    a = a.reshape(N_JOINTS, N_OBS)
    if not np.all(np.isfinite(a)):
        raise ConfigError(f"{where}: W has non-finite entries")
    return a


def _bias(value: Any, where: str) -> np.ndarray:
    a = np.asarray(value, dtype=float).reshape(-1) if not isinstance(value, str) else None
    if a is None or a.size != N_JOINTS or not np.all(np.isfinite(a)):
        raise ConfigError(f"{where}: b must be {N_JOINTS} finite numbers (N m), got {value!r}")
    return a


#: Largest inflated W.npy or b.npy member of an .npz weights file (W is 160 bytes of data).
MAX_NPZ_MEMBER = 1 << 20


def _check_npz_sizes(p: Path, where: str) -> None:
    """ConfigError when the W or b member of an .npz file would inflate past MAX_NPZ_MEMBER bytes."""
    import zipfile

    try:
        with zipfile.ZipFile(p) as zf:
            for info in zf.infolist():
                if info.filename in ("W.npy", "b.npy") and info.file_size > MAX_NPZ_MEMBER:
                    raise ConfigError(f"{where}: its {info.filename} inflates to {info.file_size:,} bytes; a weights "
                                      f"array holds at most {MAX_NPZ_MEMBER:,} (W is 2 x 10, b is 2)")
    except zipfile.BadZipFile as exc:
        raise ConfigError(f"{where} cannot be read: not an .npz (zip) file: {exc}") from None


def read_weights(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(W (2, 10), b (2,)) from an .npz or .toml weights file; ConfigError naming 'weights' and the problem."""
    p = Path(path)
    where = f"parameter 'weights': {str(p)!r}"
    if not p.is_file():
        raise ConfigError(f"{where} is not a file (give an .npz or .toml weights file; relative to the working "
                          "directory)")
    suffix = p.suffix.lower()
    try:
        if suffix == ".npz":
            _check_npz_sizes(p, where)  # a zip bomb is refused before anything is inflated
            with np.load(p, allow_pickle=False) as z:
                missing = [k for k in ("W", "b") if k not in z.files]
                if missing:
                    raise ConfigError(f"{where} has no array {', '.join(missing)} (it has {', '.join(z.files) or 'none'})")
                return _matrix(z["W"], where), _bias(z["b"], where)
        if suffix == ".toml":
            with p.open("rb") as f:
                raw = tomllib.load(f)
            table = raw.get("params")
            if not isinstance(table, dict):
                raise ConfigError(f"{where} has no [params] table with W and b")
            ctrl = raw.get("controller", "linear_policy")
            if ctrl not in ("linear_policy", "tt3000.controllers.linear_policy:LinearPolicy"):
                raise ConfigError(f"{where} is for controller {ctrl!r}, not linear_policy")
            unknown = sorted(set(table) - {"W", "b"})
            if unknown:
                raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)} in [params]; allowed: W, b")
            missing = [k for k in ("W", "b") if k not in table]
            if missing:
                raise ConfigError(f"{where}: [params] has no {', '.join(missing)}")
            return _matrix(table["W"], where), _bias(table["b"], where)
    except ConfigError:
        raise
    except (OSError, ValueError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"{where} cannot be read: {type(exc).__name__}: {exc}") from None
    raise ConfigError(f"{where}: unknown format {suffix or '(no suffix)'}; expected .npz or .toml")


class LinearPolicy(PolicyController):
    """tau = W obs + b, the observation of tt3000/ArmTracking-v0; weights from a data file or parameters."""

    name = "linear_policy"
    description = "linear policy of the observation, tau = W obs + b (weights from an .npz/.toml data file)"
    params: ClassVar[dict[str, Param]] = {
        "weights": Param("", "weights data file, .npz (arrays W, b) or .toml ([params] W, b); '' = use W and b",
                         kind="str"),
        "W": Param(_PD_W, "W (2 x 10) row by row, N m per observation unit; default: the pd law", kind="list"),
        "b": Param(0.0, "bias b, N m (one or per joint)", kind="vector"),
    }

    def __init__(self, **params: Any) -> None:
        super().__init__(**params)
        path = self.p["weights"]
        if path:
            given = sorted(k for k in ("W", "b") if k in params)
            if given:
                raise ConfigError(f"parameter 'weights': give either a weights file or {' and '.join(given)}, not both")
            self._W, self._b = read_weights(path)
        else:
            self._W = _matrix(self.p["W"], "parameter 'W'")
            b = self.p["b"]
            self._b = _bias(b if isinstance(b, tuple) else (b, b), "parameter 'b'")
        self._W.flags.writeable = False
        self._b.flags.writeable = False

    @property
    def weights(self) -> tuple[np.ndarray, np.ndarray]:
        """(W (2, 10), b (2,)), read-only."""
        return self._W, self._b

    def configure(self, arm: ArmInfo) -> None:
        super().configure(arm)
        if arm.n != N_JOINTS:
            raise ConfigError(f"linear_policy: the weights are for {N_JOINTS} joints, the arm has {arm.n}")

    def policy(self, obs: np.ndarray) -> np.ndarray:
        return self._W @ obs + self._b

