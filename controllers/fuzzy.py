"""Fuzzy logic systems of the study's eq. 3.5, evaluated in separable form.

A :class:`FuzzyGrid` is a fuzzy logic system with Gaussian membership functions, product inference
and the centre-average defuzzifier, whose rules sit on a full grid of sets (one rule per combination
of one set per input)::

    f(x) = sum_l y_l prod_i mu_il(x_i) / sum_l prod_i mu_il(x_i),   mu_ik(x_i) = exp(-((x_i - c_ik) / sigma_i)^2)

With the centres and widths fixed, f(x) = phi^T xi(x): phi (R,) holds the rule consequents y_l and
xi(x) (R,) is the fuzzy basis, xi >= 0 and sum xi = 1.

Separable evaluation.  On a full grid the denominator factorises,
sum_l prod_i mu_il = prod_i sum_k mu_ik, so

    xi(x) = nu_1(x_1) (x) nu_2(x_2) (x) ... (x) nu_m(x_m),   nu_i = mu_i / sum_k mu_ik,

an outer (Kronecker) product of per-input normalised memberships.  That costs sum_i k_i exponentials
and R multiplications, against R m exponentials or products for the (R rules x m inputs) form
(:meth:`FuzzyGrid.basis_full`, kept as the reference the tests compare with).

Rule order: the rule index l is the C-order (row-major) flat index of the multi-index (k_1, ..., k_m),
the last input varying fastest; :meth:`FuzzyGrid.rule_centres` gives the centre of every rule.

A consequent array ``phi`` has shape (..., R): any leading shape is a bank of systems that share the
antecedents (the IAFC's F_hat has phi_f (n, R), its G_hat has phi_g (n, n, R)).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["FuzzyGrid", "SharedBasis"]

#: Inputs are clipped to this many set spacings beyond the outermost centres before evaluation.
#: Out there the edge set's share of its input is 1 - O(exp(-2 * CLIP_SPACINGS)) (about 1e-18), so
#: the clip does not change xi in double precision.  Each input's exponents are shifted so that its
#: nearest set has membership exp(0) = 1 before normalising (the ratio is unchanged), so no width,
#: however narrow, underflows to 0/0: xi is finite for any finite input.
CLIP_SPACINGS = 20.0


class FuzzyGrid:
    """A bank of fuzzy logic systems (eq. 3.5) on a grid of Gaussian sets, f = phi^T xi(x).

    lows, highs: (m,) the range of each input; the sets' centres are spread evenly over it,
    ends included (with one set, a single centre in the middle: that input is then ignored).
    sets: (m,) number of sets per input, each >= 1.
    width: sigma_i = width * (spacing of input i's centres); 1.0 makes neighbouring sets cross at
    exp(-1/4) = 0.78 of their peak.  Ignored for inputs with one set.
    """

    def __init__(
        self,
        lows: Sequence[float],
        highs: Sequence[float],
        sets: Sequence[int],
        width: float = 1.0,
    ) -> None:
        lows_a = np.asarray(lows, dtype=float).reshape(-1)
        highs_a = np.asarray(highs, dtype=float).reshape(-1)
        sets_t = tuple(int(k) for k in np.asarray(sets).reshape(-1))
        m = len(sets_t)
        if m == 0:
            raise ValueError("FuzzyGrid: needs at least one input (sets is empty)")
        if lows_a.shape != (m,) or highs_a.shape != (m,):
            raise ValueError(
                f"FuzzyGrid: lows {lows_a.shape} and highs {highs_a.shape} must have one entry per input ({m},)"
            )
        if any(k < 1 for k in sets_t):
            raise ValueError(f"FuzzyGrid: every input needs at least one set, got sets = {list(sets_t)}")
        if not (np.all(np.isfinite(lows_a)) and np.all(np.isfinite(highs_a)) and np.all(highs_a > lows_a)):
            raise ValueError(
                f"FuzzyGrid: each range needs finite low < high, got lows = {lows_a.tolist()}, highs = {highs_a.tolist()}"
            )
        if not (np.isfinite(width) and width > 0.0):
            raise ValueError(f"FuzzyGrid: width must be a finite number > 0, got {width!r}")

        self.n_inputs = m
        self.sets = sets_t
        self.lows = lows_a
        self.highs = highs_a
        self.width = float(width)
        self.n_rules = int(np.prod(sets_t))

        centres: list[np.ndarray] = []
        sigmas = np.zeros(m)
        for i, k in enumerate(sets_t):
            if k == 1:
                centres.append(np.array([0.5 * (lows_a[i] + highs_a[i])]))
                sigmas[i] = np.inf
            else:
                c = np.linspace(lows_a[i], highs_a[i], k)
                centres.append(c)
                sigmas[i] = self.width * (c[1] - c[0])
        #: Centres of each input's sets, a list of (k_i,) arrays.
        self.centres = centres
        #: Width sigma_i of each input's sets, (m,) (inf for a single set).
        self.sigmas = sigmas

        spacing = (highs_a - lows_a) / np.maximum(np.array(sets_t) - 1, 1)
        self._xlo_all = lows_a - CLIP_SPACINGS * spacing
        self._xhi_all = highs_a + CLIP_SPACINGS * spacing
        # The evaluation (flat memberships of the inputs that have more than one set, then the outer
        # products) is a SharedBasis of this one grid: one implementation for both.
        self._shared = SharedBasis([self], [range(m)])
        active = [i for i in range(m) if sets_t[i] > 1]
        self._active = np.array(active, dtype=np.intp)
        self._segments = self._shared._segs[0]

    # -- basis -----------------------------------------------------------------------------------

    def memberships(self, x: Sequence[float]) -> list[np.ndarray]:
        """Per-input normalised memberships nu_i(x_i) = mu_i / sum_k mu_ik: a list of (k_i,) arrays (copies)."""
        x = np.asarray(x, dtype=float)
        if x.shape != (self.n_inputs,):
            raise ValueError(f"FuzzyGrid.memberships: expected an input of shape ({self.n_inputs},), got {x.shape}")
        if self._active.size:
            nu = self._shared.memberships(x)
        out, j = [], 0
        for k in self.sets:
            if k == 1:
                out.append(np.ones(1))
            else:
                a, b = self._segments[j]
                out.append(nu[a:b].copy())
                j += 1
        return out

    def basis(self, x: Sequence[float], out: np.ndarray | None = None) -> np.ndarray:
        """The fuzzy basis xi(x), (R,): separable evaluation (outer products of per-input memberships).

        x: (m,) input.  out: optional (R,) array to write into (returned); without it, a new array.
        """
        x = np.asarray(x, dtype=float)
        if x.shape != (self.n_inputs,):
            raise ValueError(f"FuzzyGrid.basis: expected an input of shape ({self.n_inputs},), got {x.shape}")
        xi = self.basis_view(x)
        if out is None:
            return xi.copy()
        out[:] = xi
        return out

    def basis_view(self, x: np.ndarray) -> np.ndarray:
        """Fast path for a control loop: xi(x) in the system's own work array, (R,), no allocation.

        x must be a float (m,) array (not checked).  The returned array is overwritten by the next
        evaluation of this system: use it (or copy it) before then, never write to it.
        """
        return self._shared.evaluate(x)[0]

    def basis_batch(self, xs: np.ndarray) -> np.ndarray:
        """xi at many inputs: xs (N, m) -> (N, R), separable form, vectorised over the points."""
        xs = np.atleast_2d(np.asarray(xs, dtype=float))
        if xs.shape[1] != self.n_inputs:
            raise ValueError(f"FuzzyGrid.basis_batch: expected inputs of shape (N, {self.n_inputs}), got {xs.shape}")
        xs = np.clip(xs, self._xlo_all, self._xhi_all)
        out = np.ones((xs.shape[0], 1))
        for i in range(self.n_inputs):
            z = (xs[:, i : i + 1] - self.centres[i][None, :]) * (1.0 / self.sigmas[i])  # 1 / inf = 0: one set
            z2 = z * z
            mu = np.exp(-(z2 - z2.min(axis=1, keepdims=True)))
            nu = mu / mu.sum(axis=1, keepdims=True)
            out = (out[:, :, None] * nu[:, None, :]).reshape(xs.shape[0], -1)
        return out

    def basis_full(self, x: Sequence[float]) -> np.ndarray:
        """Reference form of xi(x), (R,): the (R rules x m inputs) product, then the normalisation of eq. 3.5.

        Slower than :meth:`basis` (R m exponentials); kept for tests and clarity.
        """
        x = np.clip(np.asarray(x, dtype=float), self._xlo_all, self._xhi_all)
        inv = 1.0 / self.sigmas  # widths are > 0; an input with one set has sigma = inf, so 1 / sigma = 0
        z = (x[None, :] - self.rule_centres()) * inv[None, :]
        e = (z * z).sum(axis=1)
        w = np.exp(-(e - e.min()))
        return w / w.sum()

    def rule_centres(self) -> np.ndarray:
        """Centre of every rule, (R, m), in rule order (C order, last input fastest)."""
        grids = np.meshgrid(*self.centres, indexing="ij")
        return np.stack([g.reshape(-1) for g in grids], axis=1)

    # -- value and gradient ----------------------------------------------------------------------

    def value(self, phi: np.ndarray, x: Sequence[float]) -> np.ndarray | float:
        """f(x) = phi^T xi(x).  phi: (..., R) consequents; returns shape (...) (a float for phi (R,))."""
        phi = np.asarray(phi, dtype=float)
        if phi.shape[-1:] != (self.n_rules,):
            raise ValueError(f"FuzzyGrid.value: consequents must have shape (..., {self.n_rules}), got {phi.shape}")
        v = phi @ self.basis(x)
        return float(v) if np.ndim(v) == 0 else v

    def gradient(self, x: Sequence[float]) -> np.ndarray:
        """d f(x) / d phi, (R,): the basis xi(x), since f is linear in its consequents.

        For a bank phi (..., R), d f_o / d phi_{o', l} = delta_{o o'} xi_l(x): every output has this
        same gradient with respect to its own consequents and zero with respect to the others'.
        """
        return self.basis(x)

    def fit(self, xs: np.ndarray, ys: np.ndarray, ridge: float = 0.0) -> np.ndarray:
        """Least-squares consequents on samples: xs (N, m), ys (N, ...) -> phi (..., R).

        ridge >= 0 adds ridge * |phi|^2 to the cost (useful when some rules see no samples).
        """
        Xi = self.basis_batch(xs)
        ys = np.asarray(ys, dtype=float)
        y2 = ys.reshape(ys.shape[0], -1)
        if ridge > 0.0:
            A = Xi.T @ Xi + ridge * np.eye(self.n_rules)
            sol = np.linalg.solve(A, Xi.T @ y2)
        else:
            sol = np.linalg.lstsq(Xi, y2, rcond=None)[0]
        return sol.T.reshape(*ys.shape[1:], self.n_rules)

    def __repr__(self) -> str:
        return (
            f"FuzzyGrid(sets={list(self.sets)}, lows={self.lows.tolist()}, highs={self.highs.tolist()}, "
            f"width={self.width:g}, rules={self.n_rules})"
        )


class SharedBasis:
    """The bases of several :class:`FuzzyGrid` systems that read one input vector, in one pass.

    grids: the systems.  inputs: for each grid, the index in the shared input vector of each of its
    inputs (for the IAFC: F_hat reads (q1, q2, qd1, qd2) = (0, 1, 2, 3), G_hat reads (q1, q2) = (0, 1)).
    The memberships of all active inputs of all grids are one flat vectorised evaluation; each grid's
    xi is then its own chain of outer products.  The result equals each grid's own :meth:`FuzzyGrid.basis`.
    """

    def __init__(self, grids: Sequence[FuzzyGrid], inputs: Sequence[Sequence[int]]) -> None:
        if len(grids) != len(inputs):
            raise ValueError(f"SharedBasis: {len(grids)} grids but {len(inputs)} input maps")
        xidx, cflat, inv, zlo, zhi, ks = [], [], [], [], [], []
        seg_of: list[list[tuple[int, int]]] = []
        pos = 0
        for g, imap in zip(grids, inputs):
            imap = [int(i) for i in imap]
            if len(imap) != g.n_inputs:
                raise ValueError(f"SharedBasis: a grid with {g.n_inputs} inputs got an input map of length {len(imap)}")
            segs = []
            for i in range(g.n_inputs):
                k = g.sets[i]
                if k == 1:
                    continue
                xidx.append(np.full(k, imap[i], dtype=np.intp))
                cflat.append(g.centres[i])
                inv.append(np.full(k, 1.0 / g.sigmas[i]))
                zlo.append(np.full(k, g._xlo_all[i]))
                zhi.append(np.full(k, g._xhi_all[i]))
                ks.append(k)
                segs.append((pos, pos + k))
                pos += k
            seg_of.append(segs)
        self.n_inputs = 1 + max((max(m) for m in inputs if len(m)), default=-1)
        def cat(parts, dt=float):
            return (np.concatenate(parts).astype(dt) if parts else np.zeros(0, dt))
        self._xidx = cat(xidx, np.intp)
        self._cflat = cat(cflat)
        self._inv = cat(inv)
        self._zlo = cat(zlo)
        self._zhi = cat(zhi)
        self._idx = np.repeat(np.arange(len(ks)), ks).astype(np.intp)
        self._starts = np.concatenate(([0], np.cumsum(ks)[:-1])).astype(np.intp) if ks else np.zeros(0, np.intp)
        self._z = np.zeros(pos)
        self._steps: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._segs = seg_of
        xis = []
        for segs in seg_of:
            if not segs:
                xis.append(np.ones(1))
                continue
            a, b = segs[0]
            prev = self._z[a:b]
            for a, b in segs[1:]:
                dest = np.zeros(prev.size * (b - a))
                self._steps.append((prev[:, None], self._z[a:b][None, :], dest.reshape(prev.size, b - a)))
                prev = dest
            xis.append(prev)
        #: The bases, one (R_g,) view per grid, rewritten by each :meth:`evaluate`; never write to them.
        self.xi = tuple(xis)

    def memberships(self, x: np.ndarray) -> np.ndarray:
        """Flat normalised memberships nu of every active input of every grid at x, in the work array (no copy).

        Each input is clipped to CLIP_SPACINGS set spacings beyond its outer centres, and its exponents are
        shifted so that its nearest set has exp(0) = 1 (the ratio nu is unchanged, and nothing underflows to 0/0).
        """
        z = x[self._xidx]  # one entry per set: its input's value
        np.maximum(z, self._zlo, out=z)
        np.minimum(z, self._zhi, out=z)
        z -= self._cflat
        z *= self._inv
        z *= z
        z -= np.minimum.reduceat(z, self._starts)[self._idx]
        np.negative(z, out=z)
        np.exp(z, out=z)
        sums = np.add.reduceat(z, self._starts)
        return np.divide(z, sums[self._idx], out=self._z)

    def evaluate(self, x: np.ndarray) -> tuple[np.ndarray, ...]:
        """Evaluate every grid's basis at the shared input x (float array, not checked); returns :attr:`xi`."""
        if self._z.size:
            self.memberships(x)
        for lhs, rhs, dest in self._steps:
            np.multiply(lhs, rhs, out=dest)
        return self.xi
