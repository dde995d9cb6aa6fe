"""The logged arrays of a run and how it ended: numpy only, readable without MuJoCo."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class SimResult:
    """The logged run, one row per control period (arrays (N, ...)), and how it ended.

    t: (N,) s.  q, qd: (N, 2) true state, rad, rad/s (before sensor noise).
    qref, qdref, qddref: (N, 2) reference.  tau: (N, 2) N m, the controller's command.
    tau_applied: (N, 2) N m, after delay and saturation.  tau_d: (N, 2) N m, disturbance at t.
    payload_mass: (N,) kg.  telemetry: name -> (N, ...) arrays of the controller's telemetry.
    status: "ok", "diverged" or "failed"; message says why; t_end: s, last simulated time.
    wall_time, controller_time: s of wall clock (not reproducible; kept apart from the metrics).
    ended_by: what ended a run before its end (None: it ran to its end): "divergence", "controller",
    "limit" (a limit of the runner, docs/limits.md), "interrupt" or "runner".
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qref: np.ndarray
    qdref: np.ndarray
    qddref: np.ndarray
    tau: np.ndarray
    tau_applied: np.ndarray
    tau_d: np.ndarray
    payload_mass: np.ndarray
    telemetry: dict[str, np.ndarray] = field(default_factory=dict)
    status: str = "ok"
    message: str = ""
    t_end: float = 0.0
    wall_time: float = 0.0
    controller_time: float = 0.0
    ended_by: str | None = None

    @property
    def n_rows(self) -> int:
        return int(self.t.shape[0])

    @classmethod
    def empty(cls, status: str, message: str, ended_by: str | None = None) -> SimResult:
        """A run that ended before its first sample (no rows)."""
        z2, z1 = np.zeros((0, 2)), np.zeros(0)
        return cls(t=z1, q=z2, qd=z2.copy(), qref=z2.copy(), qdref=z2.copy(), qddref=z2.copy(), tau=z2.copy(),
                   tau_applied=z2.copy(), tau_d=z2.copy(), payload_mass=z1.copy(), status=status, message=message,
                   ended_by=ended_by if ended_by is not None or status == "ok" else "controller")
