"""Repetitive control (Hara, Yamamoto, Omata and Nakano 1988), sampled, as a plug-in on a stabilising base law.

    tau[k]  = tau_fb[k] + tau_ff[k] + u_rc[k],   tau_fb = Kp e + Kd e_dot (base 'pd'; or computed torque)
    u_rc[k] = sum_i q_i (u_rc[k-N+i] + k_rc tau_fb[k-N+d+i]),   i = -m..m   (q: zero-phase Hann, DC gain g)

N = period / dt samples (the task's period, designer knowledge: default 1 s), d = lead / dt samples of
phase lead, Q < 1 at high frequencies for robustness (Hara's modified repetitive controller).  tau_ff is
eq. 4.2's inverse dynamics along the reference (or none); the memory records tau_fb only after
``learn_after``.  Equations, deviations from the source, measurements: docs/repetitive.md.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from tt3000.controllers.base import ArmInfo, ConfigError, ControllerBase, JointState, Param, Reference
from tt3000.controllers.computed_torque import _eigen_floor

__all__ = ["Repetitive", "q_filter", "samples"]


def samples(seconds: float, dt: float, name: str) -> int:
    """seconds / dt as a whole number of samples; ConfigError naming the parameter when it is not one."""
    n = round(seconds / dt)
    if abs(n * dt - seconds) > 1e-6 * max(seconds, dt):
        raise ConfigError(f"parameter '{name}': {seconds:g} s is not a whole number of control periods "
                          f"(dt = {dt:g} s, {seconds / dt:.4f} periods); choose a multiple of dt")
    return int(n)


def q_filter(m: int, gain: float) -> np.ndarray:
    """Taps (2m + 1,) of the zero-phase Q filter: a Hann window of half-width m normalised to DC gain ``gain``.

    m = 0: Q = gain; m = 1: gain (1/4, 1/2, 1/4), the classical three-tap filter of digital repetitive control.
    """
    i = np.arange(-m, m + 1)
    w = 1.0 + np.cos(np.pi * i / (m + 1))
    return gain * w / w.sum()


class Repetitive(ControllerBase):
    """Repetitive control with a zero-phase Q filter and phase lead, added to PD + nominal feedforward."""

    name = "repetitive"
    description = "repetitive control (Hara et al. 1988): periodic memory with Q filter, on PD + nominal feedforward"
    params: ClassVar[dict[str, Param]] = {
        "kp": Param(1500.0, "base PD proportional gain, N m/rad (one or per joint)", kind="vector", low=0.0,
                    high=1e7, tune=(50.0, 2e4)),
        "kd": Param(40.0, "base PD derivative gain, N m s/rad (one or per joint)", kind="vector", low=0.0,
                    high=1e5, tune=(1.0, 60.0)),
        "base": Param("pd", "the stabilising base law: 'pd' (torque-space kp, kd) or 'computed_torque' "
                      "(M0(q) (ct_kp e + ct_kv e_dot), M0 eq. 4.2's M with eigenvalues floored)", kind="str",
                      choices=("pd", "computed_torque")),
        "ct_kp": Param(500.0, "computed-torque base: proportional gain, 1/s^2 (one or per joint)", kind="vector",
                       low=0.0, high=1e7, tune=(50.0, 5000.0)),
        "ct_kv": Param(45.0, "computed-torque base: derivative gain, 1/s (one or per joint)", kind="vector", low=0.0,
                       high=1e5, tune=(5.0, 150.0)),
        "inertia_floor": Param(0.05, "computed-torque base: lower bound of M0's eigenvalues, kg m^2", low=1e-4,
                               high=10.0),
        "feedforward": Param("nominal", "base feedforward: 'nominal' (eq. 4.2 inverse dynamics with friction "
                             "along the reference) or 'none'", kind="str", choices=("nominal", "none")),
        "period": Param(1.0, "period of the task (reference and disturbance), s; a whole number of control periods",
                        low=1e-3, high=100.0),
        "k_rc": Param(0.5, "learning gain on the base law's feedback torque, dimensionless (one or per joint)",
                      kind="vector", low=0.0, high=2.0, tune=(0.05, 1.5)),
        "q_gain": Param(1.0, "gain g of the Q filter, dimensionless (1: no forgetting; < 1 forgets)", low=0.0, high=1.0,
                        tune=(0.9, 1.0)),
        "q_width": Param(0.01, "half-width m dt of the zero-phase Hann Q filter, s (rounded to whole control periods; "
                         "0: no filter, one period: (1/4, 1/2, 1/4))", low=0.0, high=0.2, tune=(0.001, 0.05)),
        "learn_after": Param(0.5, "time after the reset before the memory records the feedback torque, s (whole "
                             "control periods, rounded up; keeps the start-up transient out of the memory)", low=0.0, high=1e3),
        "lead": Param(0.01, "phase lead d dt of the learning, s (rounded to whole control periods)", low=0.0,
                      high=1.0, tune=(0.0, 0.03)),
    }

    def __init__(self, **params: Any) -> None:
        super().__init__(**params)
        self._dt = math.nan

    def configure(self, arm: ArmInfo) -> None:
        super().configure(arm)
        if arm.n != 2:
            raise ConfigError(f"Repetitive: the feedforward is the two-link eq. 4.2 model (2 joints), got {arm.n}")
        n = arm.n
        self.kp = self.vector("kp", n)
        self.kd = self.vector("kd", n)
        self.k_rc = self.vector("k_rc", n)
        self._ff = self.p["feedforward"] == "nominal"
        self._ct = self.p["base"] == "computed_torque"
        self.ct_kp = self.vector("ct_kp", n)
        self.ct_kv = self.vector("ct_kv", n)
        self._model = arm.nominal
        nom, fr = arm.nominal, arm.nominal.friction
        self._abcd = (nom.a1, nom.a2, nom.a3, nom.a4)
        self._fr = tuple(tuple(x.tolist()) for x in (fr.fv_plus, fr.fc_plus, fr.fv_minus, fr.fc_minus))
        lim = np.asarray(arm.torque_limit, dtype=float)
        self._limit = lim if np.any(np.isfinite(lim)) else None
        self._set_dt(arm.control_dt)

    def _set_dt(self, dt: float) -> None:
        N = samples(self.p["period"], dt, "period")
        d = round(self.p["lead"] / dt)
        m = round(self.p["q_width"] / dt)
        if d + m > N - 1:
            raise ConfigError(f"parameters 'period', 'lead', 'q_width': the learning reads tau_fb[k - N + d + m], which "
                              f"must be in the past: need d + m <= N - 1 samples, got N = {N}, d = {d}, m = {m} "
                              f"(dt = {dt:g} s); shorten lead or q_width")
        self._dt, self.N, self.d, self.m = dt, N, d, m
        self._k_learn = math.ceil(self.p["learn_after"] / dt - 1e-9)  # first sample (from the reset) recorded
        self.q_taps = q_filter(m, self.p["q_gain"])
        # Ring buffers of absolute sample index k (slot k mod size), zero before the first period.
        self._size = N + m + 1
        self._U = np.zeros((self._size, self.arm.n))  # u_rc[k]
        # w[j] = u_rc[j] + k_rc tau_fb[j + d], known at time j + d; stored twice (slots s and s + size) so that
        # the 2m + 1 taps one period back are one contiguous slice
        self._W = np.zeros((2 * self._size, self.arm.n))
        self._k = 0
        self._u = np.zeros(self.arm.n)
        self._fb = np.zeros(self.arm.n)

    def reset(self, t: float, state: JointState) -> None:
        self._U[:] = 0.0
        self._W[:] = 0.0
        self._k = 0
        self._u = np.zeros(self.arm.n)
        self._fb = np.zeros(self.arm.n)

    def memory(self) -> np.ndarray:
        """u_rc over the last N samples, oldest first, (N, n) N m: the learned periodic torque."""
        k, size = self._k, self._size
        return self._U[[(j % size) for j in range(k - self.N, k)]].copy()

    def update(self, t: float, dt: float, state: JointState, ref: Reference) -> np.ndarray:
        if dt != self._dt:
            self._set_dt(dt)
        k, N, d, size = self._k, self.N, self.d, self._size
        e, e_dot = ref.q_m - state.q, ref.qd_m - state.qd
        if self._ct:
            M0 = _eigen_floor(self._model.mass_matrix(state.q), self.p["inertia_floor"])
            fb = M0 @ (self.ct_kp * e + self.ct_kv * e_dot)
        else:
            fb = self.kp * e + self.kd * e_dot
        # w[k - N - m .. k - N + m], one period back, over the Q filter's taps (all known: d + m <= N - 1).  An
        # index before k = 0 that was never written falls on a slot not yet written since the reset: it reads 0.
        start = (k - N - self.m) % size
        u = self.q_taps @ self._W[start:start + 2 * self.m + 1]
        self._U[k % size] = u
        j = k - d  # w[j] is complete now (u_rc[j] for j < 0 is 0)
        w = self.k_rc * fb if k >= self._k_learn else np.zeros_like(fb)
        if j >= 0:
            w = w + self._U[j % size]
        s = j % size
        self._W[s] = w
        self._W[s + size] = w
        tau = fb + u
        if self._ff and self._ct:  # computed torque: M0(q) qdd_m + h(q, qd) + F(qd_m)
            tau = tau + M0 @ ref.qdd_m + self._model.bias(state.q, state.qd) + self._model.friction.torque(ref.qd_m)
        elif self._ff:  # PD: the nominal inverse dynamics along the reference
            tau = tau + self._reference_torque(ref)
        if self._limit is not None:
            tau = np.clip(tau, -self._limit, self._limit)
        self._k = k + 1
        self._u, self._fb = u, fb
        return tau

    def _reference_torque(self, ref: Reference) -> np.ndarray:
        """Eq. 4.2's M(q_m) qdd_m + h(q_m, qd_m) + F(qd_m), (2,) N m, in scalar arithmetic (the per-update cost)."""
        a1, a2, a3, a4 = self._abcd
        q2 = float(ref.q_m[1])
        v1, v2 = ref.qd_m.tolist()
        w1, w2 = ref.qdd_m.tolist()
        c, sn = math.cos(q2), math.sin(q2)
        m12 = a2 + a3 * c
        out = [(a1 + 2.0 * a3 * c) * w1 + m12 * w2 - a3 * (2.0 * v1 * v2 + v2 * v2) * sn,
               m12 * w1 + a4 * w2 + a3 * v1 * v1 * sn]
        for i, v in ((0, v1), (1, v2)):
            if v > 0.0:
                out[i] += self._fr[0][i] * v + self._fr[1][i]
            elif v < 0.0:
                out[i] += self._fr[2][i] * v + self._fr[3][i]
        return np.array(out)

    def telemetry(self) -> dict[str, Any]:
        return {"u_rc": self._u.copy(), "tau_fb": self._fb.copy()}
