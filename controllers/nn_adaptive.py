"""Neural-network adaptive control after Lewis, Yesildirek and Liu (1996), model-free.

    r = e_dot + Lambda e  (e = q_m - q),   tau = W_hat^T sigma(V_hat^T x) + K_v r - v,
    v = -K_z (||Z_hat||_F + Z_B) r,
    W_hat_dot = F sigma_hat r^T - F sigma_hat' V_hat^T x r^T - kappa F ||r|| W_hat
    V_hat_dot = G x (sigma_hat'^T W_hat r)^T - kappa G ||r|| V_hat

with one hidden layer of sigmoids on x = (1, e, e_dot, q_m, qd_m, qdd_m), scaled by ranges from ArmInfo;
the weight laws are integrated by explicit Euler at the control period.  The nominal model is not used.
Equations, deviations from the paper and measurements: docs/nn_adaptive.md.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from tt3000.controllers.base import ArmInfo, ConfigError, ControllerBase, JointState, Param, Reference

__all__ = ["NNAdaptive", "net_input_scale", "sigmoid"]


def sigmoid(z: np.ndarray) -> np.ndarray:
    """1 / (1 + exp(-z)), elementwise, without overflow for large |z|."""
    return 0.5 * (1.0 + np.tanh(0.5 * z))


def net_input_scale(arm: ArmInfo) -> np.ndarray:
    """Divisors of x = (1, e, e_dot, q_m, qd_m, qdd_m), (1 + 5 n,): 1, then per joint the range of q (rad),
    qd_max (rad/s), the range of q, qd_max and qd_max^2 / range of q (rad/s^2), from ArmInfo."""
    q_span = np.max(np.abs(np.asarray(arm.q_range, dtype=float)), axis=1)
    qd = np.asarray(arm.qd_max, dtype=float)
    return np.concatenate([[1.0], q_span, qd, q_span, qd, qd * qd / q_span])


class NNAdaptive(ControllerBase):
    """Two-layer neural-network controller with the e-modification weight laws and a robustifying term."""

    name = "nn_adaptive"
    description = "neural-network adaptive control, model-free (Lewis, Yesildirek and Liu 1996)"
    params: ClassVar[dict[str, Param]] = {
        "hidden": Param(10, "L, number of hidden sigmoid units", kind="int", low=1, high=200),
        "lam": Param(20.0, "Lambda, filtered-error slope r = e_dot + Lambda e, 1/s (one or per joint)",
                     kind="vector", low=0.0, tune=(5.0, 60.0)),
        "kv": Param((20.0, 5.0), "K_v, gain on r, N m s/rad (one or per joint)", kind="vector", low=0.0,
                    tune=(1.0, 50.0)),
        "F": Param(200.0, "F = F I, learning rate of the output weights W, N m per (rad/s) per s", low=0.0,
                   tune=(1.0, 1e4)),
        "G": Param(2.0, "G = G I, learning rate of the input weights V, 1 per (N m rad/s) per s", low=0.0,
                   tune=(0.01, 100.0)),
        "kappa": Param(0.02, "kappa, e-modification gain, 1", low=0.0, tune=(1e-3, 1.0)),
        "kz": Param(0.01, "K_z, robustifying gain, N m s/rad per unit of weight norm", low=0.0, tune=(1e-4, 1.0)),
        "zb": Param(100.0, "Z_B, designer bound on the Frobenius norm of the ideal weights, 1", low=0.0),
        "v0": Param(1.0, "V_hat(0) drawn uniform in [-v0, v0] (W_hat(0) = 0), 1", low=0.0),
        "seed": Param(0, "seed of the numpy Generator that draws V_hat(0)", kind="int", low=0),
    }

    def __init__(self, **params: Any) -> None:
        super().__init__(**params)
        self.W = np.zeros((0, 0))
        self.V = np.zeros((0, 0))
        self._r = np.zeros(2)
        self._nn = np.zeros(2)
        self._robust = np.zeros(2)

    # ------------------------------------------------------------------ lifecycle
    def configure(self, arm: ArmInfo) -> None:
        super().configure(arm)
        n = arm.n
        if n < 1:
            raise ConfigError("NNAdaptive: the arm has no joints")
        L = self.p["hidden"]
        self.n, self.L = n, L
        self.lam = self.vector("lam", n)
        self.kv = self.vector("kv", n)
        self.scale = net_input_scale(arm)
        if not np.all(np.isfinite(self.scale)) or np.any(self.scale <= 0.0):
            raise ConfigError("NNAdaptive: ArmInfo's q_range and qd_max must be finite and non-zero "
                              "(they scale the net's inputs)")
        rng = np.random.default_rng(self.p["seed"])
        v0 = self.p["v0"]
        self.V0 = rng.uniform(-v0, v0, size=(1 + 5 * n, L)) if v0 > 0.0 else np.zeros((1 + 5 * n, L))
        self.W0 = np.zeros((L + 1, n))
        self._x = np.zeros(1 + 5 * n)
        self.reset(0.0, JointState(np.zeros(n), np.zeros(n)))

    def reset(self, t: float, state: JointState) -> None:
        self.W = self.W0.copy()
        self.V = self.V0.copy()
        self._r = np.zeros(self.n)
        self._nn = np.zeros(self.n)
        self._robust = np.zeros(self.n)

    # ------------------------------------------------------------------ the law
    def net_input(self, state: JointState, ref: Reference) -> tuple[np.ndarray, np.ndarray]:
        """(x, r): the scaled net input (1 + 5 n,) and the filtered error r (n,) rad/s."""
        e = ref.q_m - state.q
        e_dot = ref.qd_m - state.qd
        r = e_dot + self.lam * e
        n = self.n
        x = self._x
        x[0] = 1.0
        x[1:1 + n] = e
        x[1 + n:1 + 2 * n] = e_dot
        x[1 + 2 * n:1 + 3 * n] = ref.q_m
        x[1 + 3 * n:1 + 4 * n] = ref.qd_m
        x[1 + 4 * n:] = ref.qdd_m
        return x / self.scale, r

    def update(self, t: float, dt: float, state: JointState, ref: Reference) -> np.ndarray:
        x, r = self.net_input(state, ref)
        W, V = self.W, self.V
        z = x @ V                                   # V_hat^T x, (L,)
        sig = sigmoid(z)
        d = sig * (1.0 - sig)                       # sigma'(z): the Jacobian of [1, sigma(z)] is [0; diag(d)]
        sig_hat = np.concatenate([[1.0], sig])      # (L + 1,), the threshold unit first
        nn = sig_hat @ W                            # W_hat^T sigma_hat, (n,)
        z_norm = math.sqrt(float(np.sum(W * W) + np.sum(V * V)))
        robust = self.p["kz"] * (z_norm + self.p["zb"]) * r      # -v
        tau = nn + self.kv * r + robust
        # explicit Euler over one control period, from the weights that produced tau
        r_norm = math.sqrt(float(r @ r))
        F, G, kappa = self.p["F"], self.p["G"], self.p["kappa"]
        sp_vx = np.concatenate([[0.0], d * z])      # sigma_hat' V_hat^T x, (L + 1,)
        back = d * (W[1:] @ r)                      # sigma_hat'^T W_hat r, (L,)
        W_dot = F * np.outer(sig_hat - sp_vx, r) - (kappa * F * r_norm) * W
        V_dot = G * np.outer(x, back) - (kappa * G * r_norm) * V
        self.W = W + dt * W_dot
        self.V = V + dt * V_dot
        self._r, self._nn, self._robust = r, nn, robust
        return tau

    def telemetry(self) -> dict[str, Any]:
        return {"r": self._r.copy(), "nn": self._nn.copy(), "robust": self._robust.copy(),
                "w_norm": float(np.linalg.norm(self.W)), "v_norm": float(np.linalg.norm(self.V))}
