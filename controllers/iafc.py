"""Indirect Adaptive Fuzzy Controller (IAFC) of the reference study (docs/study.md; sections 2.1-2.5, appendix).

tau = tau_c + tau_s: certainty-equivalent control (eq. 3.6) through fuzzy estimates F_hat(q, qd) and G_hat(q)
of qdd = F + G tau (tt3000.controllers.fuzzy, eq. 3.5), the supervisor of A.3 while V_e > V_bar, the adaptive
laws (3.24, 3.25) stepped once per control period and kept in their constraint sets (3.28, 3.29), and a
linguistic prior from the designer's model of eq. 4.2.  The laws, the bounds, every design decision and what
is measured with which command: docs/iafc.md.  Numpy and scipy only (never mujoco); deterministic.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from tt3000.controllers.base import (
    ArmInfo,
    ConfigError,
    ControllerBase,
    ControllerError,
    JointState,
    NominalModel,
    Param,
    Reference,
)
from tt3000.controllers.fuzzy import FuzzyGrid, SharedBasis
from tt3000.controllers.linalg import eig_sym2

__all__ = ["IAFC", "DesignerModel", "lyapunov_P"]


# -- designer model: eq. 4.2 made physical ------------------------------------------------------------


def _least_armature(M: np.ndarray, lam: float) -> tuple[float, float]:
    """J1, J2 >= 0 of least sum with lambda_min(M + diag(J1, J2)) >= lam at every point; M (N, 2, 2)."""
    m11, m12, m22 = M[:, 0, 0], M[:, 0, 1], M[:, 1, 1]
    need1 = max(0.0, float(np.max(lam - m11)))  # > 0 only if M11 itself is below the floor somewhere
    j1_lo = need1 + 1e-9

    def j2_of(j1: float) -> float:
        # [[m11 + j1, m12], [m12, m22 + j2]] - lam I >= 0  <=>  (m22 + j2 - lam)(m11 + j1 - lam) >= m12^2
        return max(0.0, float(np.max(m12 * m12 / (m11 + j1 - lam) - m22 + lam)))

    from scipy.optimize import minimize_scalar  # configure time only: keeps `tt3000 list` light

    res = minimize_scalar(lambda j: j + j2_of(j), bounds=(j1_lo, j1_lo + 10.0), method="bounded",
                          options={"xatol": 1e-10})
    j1 = float(res.x) if (res.x + j2_of(res.x)) < (j1_lo + j2_of(j1_lo)) else j1_lo
    if need1 == 0.0 and j1 <= 1e-8:
        j1 = 0.0
    j2 = j2_of(max(j1, 1e-12))
    return j1, j2 + 1e-12  # a hair of slack so that the floor holds after rounding


class DesignerModel:
    """The designer's physical model: ArmInfo.nominal (eq. 4.2) plus rotor inertias diag(J1, J2).

    Built on the nominal model's own methods (``mass_matrix``, ``bias``, ``friction.torque``,
    ``with_payload``); J1, J2 >= 0 (kg m^2) are the least sum J1 + J2 with lambda_min(M_reg(q2)) >=
    ``lambda_min`` over ``q2_range`` (361 points).  A planar arm's dynamics do not depend on the base angle,
    so the model is evaluated at q = (0, q2).  Configure-time code: the methods loop over points.
    q2: (N,) rad, qd: (N, 2) rad/s, payload: kg at the tool flange.
    """

    def __init__(self, nominal: NominalModel, lambda_min: float, q2_range: tuple[float, float]) -> None:
        self.nominal = nominal
        self.lambda_min = float(lambda_min)
        lo, hi = max(float(q2_range[0]), -math.pi), min(float(q2_range[1]), math.pi)
        self.q2_grid = np.linspace(lo, hi, 361)
        self.J1, self.J2 = 0.0, 0.0
        self.J1, self.J2 = _least_armature(self.mass_matrices(self.q2_grid), self.lambda_min)

    def _model(self, payload: float) -> NominalModel:
        return self.nominal.with_payload(payload) if payload else self.nominal

    def mass_matrices(self, q2: np.ndarray, payload: float = 0.0) -> np.ndarray:
        """M_reg(q2) = M_nominal + diag(J1, J2), (N, 2, 2) kg m^2."""
        nm = self._model(payload)
        J = np.diag([self.J1, self.J2])
        return np.array([nm.mass_matrix(np.array([0.0, a])) + J for a in np.atleast_1d(np.asarray(q2, float))])

    def mass_matrix(self, q2: float, payload: float = 0.0) -> np.ndarray:
        """M_reg at one q2, (2, 2) kg m^2."""
        return self.mass_matrices(np.array([q2]), payload)[0]

    def G(self, q2: np.ndarray, payload: float = 0.0) -> np.ndarray:
        """M_reg^-1 at q2 (N,), (N, 2, 2) 1/(kg m^2)."""
        return np.linalg.inv(self.mass_matrices(q2, payload))

    def F(self, q2: np.ndarray, qd: np.ndarray, payload: float = 0.0) -> np.ndarray:
        """-M_reg^-1 (h + friction) at q2 (N,), qd (N, 2): (N, 2) rad/s^2."""
        nm = self._model(payload)
        q2 = np.atleast_1d(np.asarray(q2, dtype=float))
        qd = np.atleast_2d(np.asarray(qd, dtype=float))
        h = np.array([nm.bias(np.array([0.0, a]), v) for a, v in zip(q2, qd)])
        return -np.einsum("nij,nj->ni", self.G(q2, payload), h + nm.friction.torque(qd))

    def F_box(self, q2: np.ndarray, qd: np.ndarray, payload: float = 0.0) -> np.ndarray:
        """F at every pair (q2_a, qd_b) of q2 (Na,) and qd (Nb, 2): (Na, Nb, 2) rad/s^2, for the bounds.

        Same values as :meth:`F`, from five ``bias`` calls per q2: rigid-body bias torques are a
        quadratic form in the velocities (plus a velocity-free part), h = h0 + c11 qd1^2 + c22 qd2^2 +
        c12 qd1 qd2, so h at qd = 0, e1, e2 and e1 + e2 determines it exactly; the fifth call checks it at
        the largest qd.  ConfigError if the nominal model's bias is not of that form.
        """
        nm = self._model(payload)
        q2 = np.atleast_1d(np.asarray(q2, dtype=float))
        qd = np.atleast_2d(np.asarray(qd, dtype=float))
        e1, e2, z = np.array([1.0, 0.0]), np.array([0.0, 1.0]), np.zeros(2)
        far = int(np.argmax(np.einsum("ij,ij->i", qd, qd)))
        H = np.empty((q2.size, qd.shape[0], 2))
        for k, a in enumerate(q2):
            q = np.array([0.0, a])
            h0 = nm.bias(q, z)
            c11 = nm.bias(q, e1) - h0
            c22 = nm.bias(q, e2) - h0
            c12 = nm.bias(q, e1 + e2) - h0 - c11 - c22
            H[k] = h0 + np.outer(qd[:, 0] ** 2, c11) + np.outer(qd[:, 1] ** 2, c22) + np.outer(qd[:, 0] * qd[:, 1], c12)
            direct = nm.bias(q, qd[far])
            if not np.allclose(H[k, far], direct, rtol=1e-9, atol=1e-9 * (1.0 + float(np.abs(direct).max()))):
                raise ConfigError(f"IAFC: the nominal model's bias(q, qd) is not quadratic in qd (at q2 = {a:g} rad, "
                                  f"qd = {qd[far].tolist()}: {direct.tolist()} against {H[k, far].tolist()}); "
                                  "the designer model needs rigid-body bias torques")
        rhs = H + nm.friction.torque(qd)[None, :, :]
        return -np.einsum("aij,abj->abi", self.G(q2, payload), rhs)


def lyapunov_P(kp: np.ndarray, kv: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """P with A^T P + P A = -Q for the block-diagonal A_i = [[0, 1], [-Kp_i, -Kv_i]] (erratum 3), (2n, 2n)."""
    n = kp.size
    A = np.zeros((2 * n, 2 * n))
    for i in range(n):
        A[2 * i, 2 * i + 1] = 1.0
        A[2 * i + 1, 2 * i] = -kp[i]
        A[2 * i + 1, 2 * i + 1] = -kv[i]
    from scipy.linalg import solve_continuous_lyapunov

    P = solve_continuous_lyapunov(A.T, -Q)
    return 0.5 * (P + P.T)


# -- the controller -----------------------------------------------------------------------------------


class IAFC(ControllerBase):
    """Indirect adaptive fuzzy control (eq. 3.6, 3.12, 3.24-3.29, A.3) with a linguistic prior."""

    name = "iafc"
    description = "indirect adaptive fuzzy control (the study's IAFC): fuzzy F_hat, G_hat, supervisor, projection"
    params: ClassVar[dict[str, Param]] = {
        "kp": Param(500.0, "Kp, 1/s^2 (one or per joint), > 0", kind="vector", low=1e-9, tune=(50.0, 5000.0)),
        "kv": Param(45.0, "Kv, 1/s (one or per joint), > 0", kind="vector", low=1e-9, tune=(5.0, 150.0)),
        "Q": Param((2000.0, 1.0, 2000.0, 1.0), "diagonal of Q (2n entries, > 0) of A^T P + P A = -Q",
                   kind="list", low=1e-12),
        "gamma": Param(3.0e5, "adaptation gain gamma_i of F_hat, eq. 3.24 (one or per joint), >= 0",
                       kind="vector", low=0.0, tune=(1.0, 1e7)),
        "alpha": Param(5.0, "adaptation gain alpha_i of G_hat, eq. 3.25 (one or per joint), >= 0", kind="vector", low=0.0,
                       tune=(0.1, 1e4)),
        "prior": Param("nominal", "initial consequents: 'nominal' (rules of thumb through eq. 4.2) or 'none'",
                       kind="str", choices=("nominal", "none")),
        "sets_f": Param((1.0, 5.0, 5.0, 5.0), "sets per input of F_hat: q1, q2, qd1, qd2 (integers >= 1)",
                        kind="list", low=1.0, high=25.0),
        "sets_g": Param((1.0, 7.0), "sets per input of G_hat: q1, q2 (integers >= 1)", kind="list", low=1.0,
                        high=41.0),
        "q_low": Param((-0.2, -0.2), "lowest set centre on q, rad (one or per joint)", kind="vector"),
        "q_high": Param((1.3, 1.8), "highest set centre on q, rad (one or per joint)", kind="vector"),
        "qd_span": Param(5.0, "set centres on qd span [-qd_span, qd_span], rad/s (one or per joint), > 0",
                         kind="vector", low=1e-6),
        "width": Param(1.0, "Gaussian width sigma as a multiple of the centre spacing", low=0.05, high=10.0),
        "V_bar": Param(2.0, "supervisor threshold: on while V_e = X^T P X / 2 > V_bar", low=0.0),
        "supervisor": Param("vector", "supervisory control: 'vector' (default, capped), 'sign' (A.3 exactly as printed) "
                            "or 'off'",
                            kind="str", choices=("vector", "sign", "off")),
        "supervisor_rate": Param(1.0, "cap on the vector supervisor's kappa: change of s per period <= rate |s| "
                                 "(0: no cap; 'sign' is never capped)", low=0.0, high=2.0),
        "bound_margin": Param(0.5, "relative margin on the bounds F^u, G^u, 1/G_l", low=0.0, high=100.0),
        "nominal_lambda_min": Param(0.02, "eigenvalue floor of the regularised nominal M, kg m^2", low=1e-6,
                                    high=10.0),
        "disturbance_bound": Param(0.0, "external torque |tau_d,i| <= d_i the bound F^u allows for (adds G^u |d|), N m "
                                   "(one or per joint)",
                                   kind="vector", low=0.0),
        "M_f": Param(0.0, "bound on |phi_f,i| (0: sqrt(R_f) F^u)", low=0.0),
        "M_g": Param(0.0, "bound on |phi_g,i| (0: sqrt(n R_g) G^u)", low=0.0),
        "g_floor": Param(0.0, "floor on the eigenvalues of sym(Theta_l), 1/(kg m^2) (0: G_l)", low=0.0),
    }
    presets: ClassVar[dict[str, dict[str, Any]]] = {"paper": {"gamma": 5.0, "alpha": 5.0}}

    def __init__(self, **params: Any) -> None:
        super().__init__(**params)
        self._tel: dict[str, Any] = {}

    # -- configuration ------------------------------------------------------------------------

    def _sets(self, key: str, n_expected: int) -> tuple[int, ...]:
        v = self.p[key]
        if len(v) != n_expected:
            raise ConfigError(f"parameter '{key}': expected {n_expected} integers (one per input), got {len(v)}")
        if any(float(k) != int(k) for k in v):
            raise ConfigError(f"parameter '{key}': expected integers, got {list(v)}")
        return tuple(int(k) for k in v)

    def configure(self, arm: ArmInfo) -> None:
        super().configure(arm)
        n = arm.n
        if n != 2 or arm.nominal.n != 2:
            raise ConfigError(f"IAFC: written for the two-link arm of eq. 4.2 (n = 2), got n = {n}")
        self.n = n
        self.kp = self.vector("kp", n)
        self.kv = self.vector("kv", n)
        qdiag = np.array(self.p["Q"], dtype=float)
        if qdiag.size != 2 * n:
            raise ConfigError(f"parameter 'Q': expected {2 * n} diagonal entries (e1, e1_dot, e2, e2_dot), got {qdiag.size}")
        self.Q = np.diag(qdiag)
        self.gamma = self.vector("gamma", n)
        self.alpha = self.vector("alpha", n)
        sets_f = self._sets("sets_f", 2 * n)
        sets_g = self._sets("sets_g", n)
        q_lo, q_hi = self.vector("q_low", n), self.vector("q_high", n)
        if np.any(q_hi <= q_lo):
            raise ConfigError(f"parameters 'q_low', 'q_high': need q_low < q_high per joint, got {q_lo.tolist()}, {q_hi.tolist()}")
        qd_span = self.vector("qd_span", n)

        # Lyapunov matrix (3.9), erratum 3.
        self.P = lyapunov_P(self.kp, self.kv, self.Q)
        self._pblocks = tuple((float(self.P[2 * i, 2 * i]), float(self.P[2 * i, 2 * i + 1]),
                               float(self.P[2 * i + 1, 2 * i + 1])) for i in range(n))
        self.PB = np.ascontiguousarray(self.P[:, 1::2])  # (2n, n): s = X @ PB = B^T P X
        self.p_vv = float(np.max(np.diag(self.P)[1::2]))

        # Fuzzy systems.
        self.fz_f = FuzzyGrid(np.concatenate([q_lo, -qd_span]), np.concatenate([q_hi, qd_span]), sets_f, self.p["width"])
        self.fz_g = FuzzyGrid(q_lo, q_hi, sets_g, self.p["width"])
        R_f, R_g = self.fz_f.n_rules, self.fz_g.n_rules

        # Designer model and bounds.
        self.model = DesignerModel(arm.nominal, self.p["nominal_lambda_min"], tuple(arm.q_range[1]))
        self._derive_bounds(arm)
        self.M_f = self.p["M_f"] or math.sqrt(R_f) * self.F_u
        self.M_g = self.p["M_g"] or math.sqrt(n * R_g) * self.G_u
        self.g_floor = self.p["g_floor"] or self.G_l
        if self.g_floor * math.sqrt(n * R_g) >= self.M_g:
            raise ConfigError(
                f"parameters 'g_floor', 'M_g': the floor g_floor = {self.g_floor:g} needs M_g > g_floor sqrt(n R_g) = "
                f"{self.g_floor * math.sqrt(n * R_g):g}, got M_g = {self.M_g:g}"
            )
        self._anchor = np.zeros((n, n, R_g))
        for i in range(n):
            self._anchor[i, i, :] = self.g_floor

        # Initial consequents (linguistic prior), kept inside the constraint sets.
        self.phi_f_init, self.phi_g_init = self._prior(self.p["prior"])
        self._project_f(self.phi_f_init)
        self._project_g(self.phi_g_init)

        # Preallocated state and work arrays.
        self.phi_f = self.phi_f_init.copy()
        self.phi_g = self.phi_g_init.copy()
        self._x_f = np.zeros(2 * n)
        self._dphi_f = np.zeros((n, R_f))
        self._dphi_g = np.zeros((n, n, R_g))
        self._coef_g = np.zeros((n, n))
        self._tmp_g = np.zeros(R_g)
        self._mode = self.p["supervisor"]
        self._V_bar = self.p["V_bar"]
        self._rate = self.p["supervisor_rate"]
        self._cf = np.zeros(n)
        self._cf_col = self._cf[:, None]
        # Both bases in one vectorised pass; the views below read the bank's fixed xi buffers.
        self._bank = SharedBasis([self.fz_f, self.fz_g], [tuple(range(2 * n)), tuple(range(n))])
        self._xi_f_row = self._bank.xi[0][None, :]
        self._xi_g_row = self._bank.xi[1][None, None, :]
        self._coef_g3 = self._coef_g[:, :, None]
        self._kp = tuple(self.kp.tolist())
        self._kv = tuple(self.kv.tolist())
        self._gamma = tuple(self.gamma.tolist())
        self._alpha = tuple(self.alpha.tolist())
        # Exact checks start when a tracked squared norm is within 1e-6 of its bound.
        self._near_f2 = (self.M_f * (1.0 - 1e-6)) ** 2
        self._near_g2 = (self.M_g * (1.0 - 1e-6)) ** 2
        self._limit = np.asarray(arm.torque_limit, dtype=float)
        self._limited = bool(np.any(np.isfinite(self._limit)))
        self._zero_tel()

    def _derive_bounds(self, arm: ArmInfo) -> None:
        mdl, margin = self.model, 1.0 + self.p["bound_margin"]
        q2 = mdl.q2_grid
        qd_max = np.asarray(arm.qd_max, dtype=float)
        v = np.linspace(-1.0, 1.0, 9)
        V1, V2 = np.meshgrid(v * qd_max[0], v * qd_max[1], indexing="ij")
        qd_box = np.stack([V1.ravel(), V2.ravel()], -1)
        g_hi, g_lo, f_hi = 0.0, math.inf, 0.0
        for payload in (0.0, float(arm.payload_rating)):
            lam = np.linalg.eigvalsh(mdl.mass_matrices(q2, payload))  # (N, 2), ascending
            g_hi = max(g_hi, float(np.max(1.0 / lam[:, 0])))
            g_lo = min(g_lo, float(np.min(1.0 / lam[:, 1])))
            f_hi = max(f_hi, float(np.max(np.linalg.norm(mdl.F_box(q2, qd_box, payload), axis=-1))))
        self.G_u = margin * g_hi
        self.G_l = g_lo / margin
        d = self.vector("disturbance_bound", self.n)
        # The disturbance acts through the true G, which only G^u bounds (the margin covers the model's error).
        self.F_u = margin * f_hi + self.G_u * float(np.linalg.norm(d))

    def _prior(self, kind: str) -> tuple[np.ndarray, np.ndarray]:
        n, R_f, R_g = self.n, self.fz_f.n_rules, self.fz_g.n_rules
        if kind == "none":
            phi_f = np.zeros((n, R_f))
            phi_g = np.zeros((n, n, R_g))
            g0 = math.sqrt(self.G_l * self.G_u)
            for i in range(n):
                phi_g[i, i, :] = g0
            return phi_f, phi_g
        cf = self.fz_f.rule_centres()  # (R_f, 2n): q1, q2, qd1, qd2
        phi_f = self.model.F(cf[:, 1], cf[:, n:]).T.copy()  # (n, R_f)
        cg = self.fz_g.rule_centres()  # (R_g, n)
        phi_g = np.ascontiguousarray(np.moveaxis(self.model.G(cg[:, 1]), 0, -1))  # (n, n, R_g)
        return phi_f, phi_g

    # -- constraint sets ------------------------------------------------------------------------

    def _project_f(self, phi_f: np.ndarray) -> list[float]:
        """|phi_f,i| <= M_f per row (Euclidean projection onto the ball), in place; the squared row norms after."""
        sq = np.einsum("ij,ij->i", phi_f, phi_f)
        lim2 = self.M_f * self.M_f
        if np.any(sq > lim2):
            scale = np.where(sq > lim2, self.M_f * (1.0 - 1e-12) / np.sqrt(np.maximum(sq, lim2)), 1.0)
            phi_f *= scale[:, None]
            sq = np.einsum("ij,ij->i", phi_f, phi_f)
        return sq.tolist()

    def _floor_g(self, phi_g: np.ndarray, idx: np.ndarray | None = None) -> tuple[bool, np.ndarray]:
        """Lift the symmetric part of the rules' Theta_l to eigenvalues >= g_floor, in place.

        idx: the rules to check (None: all).  Returns whether anything changed and the smallest
        eigenvalue of each checked sym(Theta_l) afterwards.  The correction is the Frobenius-nearest
        one: S_l = sym(Theta_l) = sum_k lambda_k P_k (spectral projectors P_k) gets
        sum_k max(g_floor - lambda_k, 0) P_k added; the antisymmetric part stays.  For n = 2 the
        projectors are closed form, P_low = (S - lambda_high I) / (lambda_low - lambda_high).
        """
        eps = self.g_floor
        flat = phi_g.reshape(4, -1)  # rows: Theta_00, Theta_01, Theta_10, Theta_11 of every rule
        T = flat if idx is None else flat[:, idx]
        a, d = T[0], T[3]
        b = 0.5 * (T[1] + T[2])
        half, r = eig_sym2(a, b, d)
        lo = half - r
        bad = lo < eps
        if not bad.any():
            return False, lo
        # Lift both eigenvalues to at least the target: S + l_lo P_lo + l_hi P_hi with
        # P_lo = (S - lambda_hi I) / (lambda_lo - lambda_hi) = (r I - (S - half I)) / (2 r), P_hi = I - P_lo.
        target = eps * (1.0 + 1e-12)  # a hair above the floor, so rounding never leaves it below
        l_lo = np.where(bad, target - lo, 0.0)
        l_hi = np.maximum(target - (half + r), 0.0)
        dl = l_lo - l_hi
        k = np.where(r > 0.0, 0.5 * dl / np.where(r > 0.0, r, 1.0), 0.0)  # dl / (2 r); S = lambda I: no split
        # correction = 0.5 (l_lo + l_hi) I - k (S - half I)
        mean = 0.5 * (l_lo + l_hi)
        corr = np.empty((4, lo.size))
        corr[0] = mean - k * (a - half)
        corr[3] = mean - k * (d - half)
        corr[1] = -k * b
        corr[2] = corr[1]
        if idx is None:
            flat += corr
            T = flat
        else:
            flat[:, idx] += corr
            T = flat[:, idx]
        half, r = eig_sym2(T[0], 0.5 * (T[1] + T[2]), T[3])
        return True, half - r

    def _project_g(self, phi_g: np.ndarray) -> None:
        """Put phi_g into the constraint set (every sym(Theta_l) >= g_floor I, |phi_g,i| <= M_g), in place."""
        self._floor_g(phi_g)
        self._norm_g(phi_g, np.einsum("ij,ij->i", phi_g.reshape(self.n, -1), phi_g.reshape(self.n, -1)))

    def _norm_g(self, phi_g: np.ndarray, sq: np.ndarray) -> float:
        """Restore |phi_g,i| <= M_g (sq: the squared row norms) keeping the floor; returns the factor t applied.

        phi_g is pulled toward the anchor (g_floor I per rule, inside both sets) along the segment: the
        floor set is convex, so every point of the segment keeps the floor; t in (0, 1] is the largest
        with |anchor_i + t (phi_i - anchor_i)| <= M_g for every row i.  lambda_min is concave, so each
        rule's floor slack afterwards is at least t times its slack before.
        """
        lim2 = self.M_g * self.M_g
        if not np.any(sq > lim2):
            return 1.0
        n = self.n
        rows = phi_g.reshape(n, -1)
        anc = self._anchor.reshape(n, -1)
        t = 1.0
        for i in range(n):
            if sq[i] <= lim2:
                continue
            dlt = rows[i] - anc[i]
            a2 = float(dlt @ dlt)
            b1 = float(anc[i] @ dlt)
            c0 = float(anc[i] @ anc[i]) - lim2
            ti = (-b1 + math.sqrt(max(b1 * b1 - a2 * c0, 0.0))) / a2
            t = min(t, ti * (1.0 - 1e-12))
        phi_g[...] = self._anchor + t * (phi_g - self._anchor)
        return t

    def _restore_g(self, cand: np.ndarray) -> None:
        """Run time: floor on the candidate rules (indices), then the norm bound; refresh the trackers.

        Every rule's slack is >= 0 afterwards (the candidates are lifted to a hair above the floor, the
        others had slack >= 0), and the pull toward the anchor scales each slack by exactly t."""
        phi_g = self.phi_g
        changed, lo = self._floor_g(phi_g, cand)
        self._slack_l[cand] = lo - self.g_floor
        rows = phi_g.reshape(self.n, -1)
        # the exact norms are needed only when the floor moved phi_g or a tracked norm is near its bound
        sq = np.einsum("ij,ij->i", rows, rows) if changed or max(self._ng2) > self._near_g2 else None
        if sq is not None:
            t = self._norm_g(phi_g, sq)
            if t < 1.0:
                self._slack_l *= t
                sq = np.einsum("ij,ij->i", rows, rows)
            self._ng2 = sq.tolist()

    # -- run time --------------------------------------------------------------------------------

    def _sync(self) -> None:
        """Recompute the tracked squared row norms and the floor slacks exactly from the consequents."""
        n = self.n
        self._nf2 = np.einsum("ij,ij->i", self.phi_f, self.phi_f).tolist()
        pg = self.phi_g.reshape(n, -1)
        self._ng2 = np.einsum("ij,ij->i", pg, pg).tolist()
        a = self.phi_g[0, 0]
        d = self.phi_g[1, 1]
        b = 0.5 * (self.phi_g[0, 1] + self.phi_g[1, 0])
        half, r = eig_sym2(a, b, d)
        self._slack_l = (half - r) - self.g_floor
        self._since_sync = 0

    def _zero_tel(self) -> None:
        n = self.n
        self._sync()
        self._tel = {
            "V_e": 0.0,
            "supervisor": 0.0,
            "tau_c": np.zeros(n),
            "tau_s": np.zeros(n),
            "phi_f_norm": np.sqrt(self._nf2),
            "phi_g_norm": np.sqrt(self._ng2),
            "cond_G_hat": 1.0,
        }

    def reset(self, t: float, state: JointState) -> None:
        if self.arm is None:
            raise ControllerError("IAFC.reset: call configure(arm) first")
        self.phi_f[...] = self.phi_f_init
        self.phi_g[...] = self.phi_g_init
        self._project_f(self.phi_f)
        self._project_g(self.phi_g)
        self._zero_tel()

    def G_hat(self, q: np.ndarray) -> np.ndarray:
        """G_hat(q) with the current consequents, (n, n)."""
        return self.phi_g @ self.fz_g.basis(np.asarray(q, dtype=float))

    def F_hat(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """F_hat(q, qd) with the current consequents, (n,) rad/s^2."""
        return self.phi_f @ self.fz_f.basis(np.concatenate([np.asarray(q, float), np.asarray(qd, float)]))

    def update(self, t: float, dt: float, state: JointState, ref: Reference) -> np.ndarray:
        # Scalar arithmetic for the n = 2 quantities; numpy only on the consequent arrays.
        q0, q1 = state.q.tolist()
        qd0, qd1 = state.qd.tolist()
        if not (math.isfinite(q0) and math.isfinite(q1) and math.isfinite(qd0) and math.isfinite(qd1)):
            raise ControllerError(f"IAFC: non-finite joint state q = {[q0, q1]}, qd = {[qd0, qd1]} at t = {t:.4f} s")
        qm0, qm1 = ref.q_m.tolist()
        qdm0, qdm1 = ref.qd_m.tolist()
        qddm0, qddm1 = ref.qdd_m.tolist()
        e0, e1 = qm0 - q0, qm1 - q1
        ed0, ed1 = qdm0 - qd0, qdm1 - qd1
        (pee0, pev0, pvv0), (pee1, pev1, pvv1) = self._pblocks
        s0 = pev0 * e0 + pvv0 * ed0
        s1 = pev1 * e1 + pvv1 * ed1
        V_e = 0.5 * (pee0 * e0 * e0 + 2.0 * pev0 * e0 * ed0 + pvv0 * ed0 * ed0
                     + pee1 * e1 * e1 + 2.0 * pev1 * e1 * ed1 + pvv1 * ed1 * ed1)

        x_f = self._x_f
        x_f[0], x_f[1], x_f[2], x_f[3] = q0, q1, qd0, qd1
        xi_f, xi_g = self._bank.evaluate(x_f)
        f0, f1 = (self.phi_f @ xi_f).tolist()
        (g00, g01), (g10, g11) = (self.phi_g @ xi_g).tolist()

        kp0, kp1 = self._kp
        kv0, kv1 = self._kv
        v0 = qddm0 + kv0 * ed0 + kp0 * e0 - f0
        v1 = qddm1 + kv1 * ed1 + kp1 * e1 - f1
        det = g00 * g11 - g01 * g10  # >= g_floor^2 > 0 (sym(G_hat) >= g_floor I)
        tc0 = (g11 * v0 - g01 * v1) / det
        tc1 = (g00 * v1 - g10 * v0) / det

        # Supervisory control (A.3): I* = 1 iff V_e > V_bar.
        ts0 = ts1 = 0.0
        mode = self._mode
        on = mode != "off" and V_e > self._V_bar
        if on:
            tcn = math.hypot(tc0, tc1)
            gtc = math.hypot(g00 * tc0 + g01 * tc1, g10 * tc0 + g11 * tc1)
            kappa = (math.hypot(f0, f1) + self.F_u + gtc + self.G_u * tcn) / self.G_l
            if mode == "sign":
                # As printed: tau_s,i = sgn(s_i) kappa with sgn(0) = +1, no cap.
                ts0 = kappa if s0 >= 0.0 else -kappa
                ts1 = kappa if s1 >= 0.0 else -kappa
            else:
                s_norm = math.hypot(s0, s1)
                if s_norm > 0.0:  # s / |s| is undefined at s = 0: no push there
                    rate = self._rate
                    if rate > 0.0 and dt > 0.0:
                        kappa = min(kappa, rate * s_norm / (dt * self.G_u * self.p_vv))
                    ts0, ts1 = kappa * s0 / s_norm, kappa * s1 / s_norm
        tau = np.array([tc0 + ts0, tc1 + ts1])
        if self._limited:
            np.clip(tau, -self._limit, self._limit, out=tau)

        # Adaptive laws (3.24, 3.25), forward Euler at the control period, then the constraint sets.
        if dt > 0.0:
            # One Euler step of (3.24, 3.25) and the restoration of the constraint sets.
            #
            # The squared row norms are tracked in O(1): with phi_i <- phi_i - c_i xi,
            # |phi_i|^2 <- |phi_i|^2 - 2 c_i (phi_i . xi) + c_i^2 |xi|^2, and phi_i . xi is the F_hat_i (G_hat_ij)
            # just evaluated.  The floor slack lambda_min(sym Theta_l) - g_floor of each rule is tracked as a
            # lower bound (Weyl: Theta_l changes by -xi_l C with C = u tau_c^T, so lambda_min drops by at most
            # xi_l lambda_max(sym C)).  The exact projections run only when a slack bound goes negative or a
            # norm comes within 1e-6 of its bound; every 1000 steps the tracked values are recomputed exactly.
            #
            # F_hat: phi_f,i <- phi_f,i - dt gamma_i s_i xi_f
            ga0, ga1 = self._gamma
            cf0, cf1 = dt * ga0 * s0, dt * ga1 * s1
            cf = self._cf
            cf[0], cf[1] = cf0, cf1
            np.multiply(self._cf_col, self._xi_f_row, out=self._dphi_f)
            self.phi_f -= self._dphi_f
            xf2 = float(xi_f @ xi_f)
            nf = self._nf2
            nf[0] += cf0 * (cf0 * xf2 - 2.0 * f0)
            nf[1] += cf1 * (cf1 * xf2 - 2.0 * f1)

            # G_hat: phi_g,ij <- phi_g,ij - dt alpha_i s_i tau_c,j xi_g
            al0, al1 = self._alpha
            u0, u1 = dt * al0 * s0, dt * al1 * s1
            C = self._coef_g
            c00, c01, c10, c11 = u0 * tc0, u0 * tc1, u1 * tc0, u1 * tc1
            C[0, 0], C[0, 1], C[1, 0], C[1, 1] = c00, c01, c10, c11
            np.multiply(self._coef_g3, self._xi_g_row, out=self._dphi_g)
            self.phi_g -= self._dphi_g
            xg2 = float(xi_g @ xi_g)
            ng = self._ng2
            ng[0] += c00 * (c00 * xg2 - 2.0 * g00) + c01 * (c01 * xg2 - 2.0 * g01)
            ng[1] += c10 * (c10 * xg2 - 2.0 * g10) + c11 * (c11 * xg2 - 2.0 * g11)
            # Floor slack (Weyl): lambda_min(sym Theta_l) drops by at most xi_g,l lambda_max(sym C),
            # with lambda_max(sym(u tau_c^T)) = (u . tau_c + |u| |tau_c|) / 2.
            lam = 0.5 * (u0 * tc0 + u1 * tc1 + math.hypot(u0, u1) * math.hypot(tc0, tc1))
            sl = self._slack_l
            np.multiply(xi_g, lam, out=self._tmp_g)
            sl -= self._tmp_g

            self._since_sync += 1
            if nf[0] > self._near_f2 or nf[1] > self._near_f2:
                self._nf2 = self._project_f(self.phi_f)
            if sl.min() < 0.0:
                self._restore_g(np.flatnonzero(sl < 0.0))
            elif ng[0] > self._near_g2 or ng[1] > self._near_g2:
                self._restore_g(np.zeros(0, dtype=np.intp))
            if self._since_sync >= 1000:
                self._sync()

        # Telemetry.
        fro2 = g00 * g00 + g01 * g01 + g10 * g10 + g11 * g11
        adet = abs(det)
        smax2 = 0.5 * (fro2 + math.sqrt(max(fro2 * fro2 - 4.0 * adet * adet, 0.0)))
        tel = self._tel
        tel["V_e"] = V_e
        tel["supervisor"] = 1.0 if on else 0.0
        tel["tau_c"] = np.array([tc0, tc1])
        tel["tau_s"] = np.array([ts0, ts1])
        nf, ng = self._nf2, self._ng2
        tel["phi_f_norm"] = np.array([math.sqrt(max(nf[0], 0.0)), math.sqrt(max(nf[1], 0.0))])
        tel["phi_g_norm"] = np.array([math.sqrt(max(ng[0], 0.0)), math.sqrt(max(ng[1], 0.0))])
        tel["cond_G_hat"] = smax2 / adet  # sigma_max / sigma_min = sigma_max^2 / |det|
        return tau

    def telemetry(self) -> dict[str, Any]:
        """V_e, supervisor (I* of A.3: 1 iff V_e > V_bar, 0 when supervisor = "off"), tau_c (n,) N m, tau_s (n,) N m,
        phi_f_norm (n,) = |phi_f,i|, phi_g_norm (n,) = |phi_g,i| (row i of G_hat's consequents), cond_G_hat
        (2-norm condition number)."""
        return dict(self._tel)
