"""controllers.linalg.eig_sym2 against numpy's eigensolver, for floats and arrays."""

from __future__ import annotations

import numpy as np

from tt3000.controllers.linalg import eig_sym2


def test_eigenvalues_of_symmetric_2x2_match_eigvalsh():
    rng = np.random.default_rng(7)
    a, b, d = (rng.normal(0.0, 3.0, 500) for _ in range(3))
    b[:5] = 0.0
    a[5:10] = d[5:10]  # equal diagonal
    half, r = eig_sym2(a, b, d)
    want = np.linalg.eigvalsh(np.stack([np.stack([a, b], -1), np.stack([b, d], -1)], -2))
    np.testing.assert_allclose(np.stack([half - r, half + r], -1), want, rtol=1e-12, atol=1e-12)
    assert np.all(r >= 0.0)
    for i in range(20):  # the float path: the same numbers as Python floats
        hs, rs = eig_sym2(float(a[i]), float(b[i]), float(d[i]))
        assert type(rs) is float
        np.testing.assert_allclose([hs - rs, hs + rs], want[i], rtol=1e-12, atol=1e-12)


def test_a_multiple_of_the_identity_has_no_gap():
    assert eig_sym2(2.5, 0.0, 2.5) == (2.5, 0.0)


def test_floor_sym2_is_the_eigendecomposition_with_its_eigenvalues_floored():
    """Against numpy's eigh: V diag(max(lambda, floor)) V^T, for matrices below, across and above the floor."""
    from tt3000.controllers.linalg import floor_sym2

    rng = np.random.default_rng(7)
    for _ in range(500):
        a, b, d = (float(x) for x in rng.normal(0.0, 1.0, 3))
        floor = float(rng.uniform(-0.5, 1.5))
        lam, V = np.linalg.eigh([[a, b], [b, d]])
        want = V @ np.diag(np.maximum(lam, floor)) @ V.T
        got = floor_sym2(a, b, d, floor)
        np.testing.assert_allclose(got, (want[0, 0], want[0, 1], want[1, 1]), rtol=1e-9, atol=1e-12)
    assert floor_sym2(2.0, 0.5, 3.0, 1.0) == (2.0, 0.5, 3.0)  # above the floor: the matrix itself
    assert floor_sym2(0.2, 0.0, 0.2, 1.0) == (1.0, 0.0, 1.0)  # a multiple of I
