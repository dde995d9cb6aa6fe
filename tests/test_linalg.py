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
