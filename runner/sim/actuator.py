"""What stands between the arm and its controller: encoder, velocity estimate, noise, delay, saturation.

These are plant and drive effects of a scenario, kept beside the plant (not in the loop).  They run
once per control period.  The math of each effect is a small pure numpy function that works on
arrays of any shape ((n,) joints or (B, n) for a batch); docs/plant.md derives them.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from tt3000.runner.config.scenario import DriveConfig, LimitsConfig, NoiseConfig, SensingConfig


def encoder_quantum(cpr: int, side: str, gear_ratio: float) -> float:
    """The joint angle (rad) of one encoder count: 2 pi / cpr on the link, 2 pi / (cpr N) on the motor; 0: off."""
    if cpr <= 0:
        return 0.0
    return 2.0 * math.pi / (cpr * (gear_ratio if side == "motor" else 1.0))


def quantise(angle: np.ndarray, quantum: float) -> np.ndarray:
    """What an encoder reports: floor(angle / quantum) counts, times quantum (rad); the angle itself for 0.

    The error angle - reported is in [0, quantum): a counter truncates, it does not round.
    """
    if quantum <= 0.0:
        return angle
    return np.floor(angle / quantum) * quantum


def velocity_filter_gain(corner_hz: float, dt: float) -> float:
    """alpha of the discrete first-order low-pass y += alpha (x - y): 1 - exp(-2 pi f dt) (exact for a
    held input); 1 (no filter) for f = inf."""
    if math.isinf(corner_hz):
        return 1.0
    return -math.expm1(-2.0 * math.pi * corner_hz * dt)


def differenced_velocity(q: np.ndarray, q_prev: np.ndarray, v_prev: np.ndarray, dt: float,
                         alpha: float) -> np.ndarray:
    """One step of a drive's velocity estimate: the backward difference (q - q_prev) / dt, low-passed
    as v_prev + alpha (difference - v_prev)."""
    return v_prev + alpha * ((q - q_prev) / dt - v_prev)


def lag_torque(tau0: np.ndarray, u: np.ndarray, omega: float, s: float | np.ndarray) -> np.ndarray:
    """The current loop's torque s seconds into a held command u, from tau0: u + (tau0 - u) exp(-omega s).

    The exact solution of d tau / dt = omega (u - tau) for a held u; omega = 2 pi x bandwidth (rad/s),
    inf for no lag (the torque is u).
    """
    if math.isinf(omega):
        return u
    return u + (tau0 - u) * np.exp(-omega * s)


def ripple_torque(tau: np.ndarray, theta: np.ndarray, fraction: float, amplitude: np.ndarray,
                  periods: float) -> np.ndarray:
    """The drive's torque with ripple: tau (1 + fraction sin(periods theta)) + amplitude sin(periods theta).

    theta: the motor's angle on the joint scale (rad); periods = ripple periods per motor revolution
    times the gear ratio (ripple periods per joint revolution).
    """
    s = np.sin(periods * theta)
    return tau * (1.0 + fraction * s) + amplitude * s


def stribeck_excess(v: np.ndarray, excess_plus: np.ndarray, excess_minus: np.ndarray,
                    v_s: np.ndarray) -> np.ndarray:
    """The Stribeck decay the passive callback adds: (F_s - F_c)(sign v) (1 - exp(-(v / v_s)^2)), N m.

    The plant's frictionloss and offset hold the static levels F_s (the stiction window is
    [F_s-, F_s+]); while sliding this force, in the direction of motion, takes the friction down to
    F_c + (F_s - F_c) exp(-(v / v_s)^2).  excess_plus = F_s+ - F_c+ >= 0, excess_minus = F_s- - F_c-
    <= 0 (N m).  It is smooth at v = 0 (it starts as v^2).
    """
    return np.where(v > 0.0, excess_plus, excess_minus) * -np.expm1(-np.square(v / v_s))


def stribeck_friction(v: np.ndarray, fv_minus: np.ndarray, fv_plus: np.ndarray, fc_minus: np.ndarray,
                      fc_plus: np.ndarray, static_ratio: np.ndarray, v_s: np.ndarray) -> np.ndarray:
    """The friction law with Stribeck's decay, per direction (N m, opposing the motion, 0 at v = 0):
    F = [F_c + (F_s - F_c) exp(-(v / v_s)^2)] sign v + f_v v, F_s = static_ratio x F_c of that direction."""
    fc = np.where(v > 0.0, fc_plus, np.where(v < 0.0, fc_minus, 0.0))
    fv = np.where(v > 0.0, fv_plus, fv_minus)
    return fc * (1.0 + (static_ratio - 1.0) * np.exp(-np.square(v / v_s))) + fv * v


class Sensor:
    """The measurement chain of q and qd, in this order (docs/plant.md):

    1. the angle of the encoder's shaft (the joint, or the motor: ``Plant.encoder_state``);
    2. encoder quantisation (``sensing.encoder_cpr``);
    3. Gaussian noise on q (``noise.q_std``), from the run's seeded generator;
    4. qd: the true velocity of the shaft, or (``sensing.velocity = "difference"``) the backward
       difference of the measured q of 2-3 over the control period through a first-order low-pass;
    5. Gaussian noise on qd (``noise.qd_std``).

    The control delay acts on the command (Actuator), after the controller.  Each measurement draws
    n standard normals for q, then n for qd (when that joint's std is set or not: the draws do not
    depend on which joints are noisy, nor on the encoder or the velocity source).
    """

    def __init__(self, cfg: NoiseConfig, rng: np.random.Generator, sensing: SensingConfig | None = None,
                 drive: DriveConfig | None = None, control_dt: float = 0.001) -> None:
        self.q_std = np.array(cfg.q_std, dtype=float)
        self.qd_std = np.array(cfg.qd_std, dtype=float)
        self.noisy = bool(np.any(self.q_std > 0) or np.any(self.qd_std > 0))
        self._rng = rng
        self._n = self.q_std.size
        gear = drive.gear_ratio if drive is not None else 1.0
        self.quantum = encoder_quantum(sensing.encoder_cpr, sensing.encoder_side, gear) if sensing else 0.0
        self.differenced = sensing is not None and sensing.velocity == "difference"
        self.dt = float(control_dt)
        self.alpha = velocity_filter_gain(sensing.velocity_filter_hz, self.dt) if self.differenced else 1.0
        self.reset()

    def reset(self) -> None:
        """Forget the velocity estimate's history: the first measurement after it estimates qd = 0."""
        self._q_prev: np.ndarray | None = None
        self._v = np.zeros(self._n)

    def measure(self, q: np.ndarray, qd: np.ndarray) -> None:
        """Turn the true q (n,) rad and qd (n,) rad/s of the encoder's shaft into the measurement, in place."""
        if self.quantum:
            q[:] = quantise(q, self.quantum)
        if self.noisy:
            q += self._rng.normal(0.0, 1.0, self._n) * self.q_std
        if self.differenced:
            prev = q if self._q_prev is None else self._q_prev
            self._v = differenced_velocity(q, prev, self._v, self.dt, self.alpha)
            self._q_prev = q.copy()
            qd[:] = self._v
        if self.noisy:
            qd += self._rng.normal(0.0, 1.0, self._n) * self.qd_std


class Actuator:
    """The drive: the command is applied ``control_delay`` periods late, then saturated at +-torque."""

    def __init__(self, cfg: LimitsConfig) -> None:
        limit = np.array(cfg.torque, dtype=float)
        self.limited = bool(np.any(np.isfinite(limit)))
        self._lim0, self._lim1 = float(limit[0]), float(limit[1])
        self.delay = int(cfg.control_delay)
        self._buf: deque[tuple[float, float]] = deque([(0.0, 0.0)] * self.delay)

    def reset(self) -> None:
        """Empty the delay line (zeros are applied until the first command comes through)."""
        self._buf = deque([(0.0, 0.0)] * self.delay)

    def apply(self, u0: float, u1: float) -> tuple[float, float]:
        """The torques (N m) the joints get this period for the command (u0, u1)."""
        if self.delay:
            self._buf.append((u0, u1))
            u0, u1 = self._buf.popleft()
        if self.limited:
            u0 = min(max(u0, -self._lim0), self._lim0)
            u1 = min(max(u1, -self._lim1), self._lim1)
        return u0, u1
