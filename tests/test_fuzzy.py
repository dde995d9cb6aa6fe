"""Fuzzy logic systems (controllers/fuzzy.py) against independent computations.

The reference for eq. 3.5 is written out here from scratch: a loop over the rules of the grid, each a
product of Gaussians, then the centre-average defuzzifier.  It shares nothing with the module but the
documented layout (centres evenly spread over [low, high], sigma = width x spacing, rule index in C
order with the last input fastest).
"""

from __future__ import annotations

import itertools
import math
import time

import numpy as np
import pytest

from tt3000.controllers.fuzzy import CLIP_SPACINGS, FuzzyGrid, SharedBasis

CONFIGS = [
    ([-0.2, -0.2, -5.0, -5.0], [1.3, 1.8, 5.0, 5.0], [5, 5, 5, 5], 1.0),
    ([-0.2, -0.2, -5.0, -5.0], [1.3, 1.8, 5.0, 5.0], [1, 5, 5, 5], 1.0),
    ([-1.0, 0.0], [1.0, 3.0], [3, 7], 0.7),
    ([0.0, -2.0, 1.0], [1.0, 2.0, 4.0], [4, 1, 2], 1.5),
    ([-1.0], [1.0], [6], 1.0),
    ([-1.0], [1.0], [1], 1.0),
]


def naive_centres(lows, highs, sets):
    out = []
    for lo, hi, k in zip(lows, highs, sets):
        out.append([0.5 * (lo + hi)] if k == 1 else [lo + (hi - lo) * j / (k - 1) for j in range(k)])
    return out


def naive_value(lows, highs, sets, width, y, x):
    """Eq. 3.5 by a loop over rules: sum_l y_l prod_i mu_il(x_i) / sum_l prod_i mu_il(x_i)."""
    cs = naive_centres(lows, highs, sets)
    num = den = 0.0
    for l, combo in enumerate(itertools.product(*[range(k) for k in sets])):
        w = 1.0
        for i, j in enumerate(combo):
            if sets[i] == 1:
                continue  # a single set: the same factor in every rule, cancels
            sigma = width * (highs[i] - lows[i]) / (sets[i] - 1)
            w *= math.exp(-(((x[i] - cs[i][j]) / sigma) ** 2))
        num += y[l] * w
        den += w
    return num / den


def random_points(lows, highs, n, rng, spill=0.5):
    lows, highs = np.asarray(lows), np.asarray(highs)
    span = highs - lows
    return lows - spill * span + (1 + 2 * spill) * span * rng.random((n, lows.size))


@pytest.mark.parametrize("lows, highs, sets, width", CONFIGS)
def test_basis_nonnegative_and_sums_to_one(lows, highs, sets, width):
    g = FuzzyGrid(lows, highs, sets, width)
    rng = np.random.default_rng(0)
    assert g.n_rules == int(np.prod(sets))
    for x in random_points(lows, highs, 200, rng, spill=2.0):
        xi = g.basis(x)
        assert xi.shape == (g.n_rules,)
        assert np.all(xi >= 0.0)
        assert abs(xi.sum() - 1.0) < 1e-12


@pytest.mark.parametrize("lows, highs, sets, width", CONFIGS)
def test_value_equals_naive_loop_over_rules(lows, highs, sets, width):
    g = FuzzyGrid(lows, highs, sets, width)
    rng = np.random.default_rng(1)
    y = rng.normal(0.0, 3.0, g.n_rules)
    for x in random_points(lows, highs, 20, rng):
        expected = naive_value(lows, highs, sets, width, y, x)
        assert g.value(y, x) == pytest.approx(expected, rel=1e-11, abs=1e-11)
    # a bank of outputs sharing the antecedents: each output is its own system
    Y = rng.normal(0.0, 1.0, (2, 3, g.n_rules))
    x = random_points(lows, highs, 1, rng)[0]
    v = g.value(Y, x)
    assert v.shape == (2, 3)
    for i in range(2):
        for j in range(3):
            assert v[i, j] == pytest.approx(naive_value(lows, highs, sets, width, Y[i, j], x), rel=1e-11, abs=1e-11)


@pytest.mark.parametrize("lows, highs, sets, width", CONFIGS[:4])
def test_gradient_equals_finite_differences(lows, highs, sets, width):
    g = FuzzyGrid(lows, highs, sets, width)
    rng = np.random.default_rng(2)
    phi = rng.normal(0.0, 1.0, g.n_rules)
    x = random_points(lows, highs, 1, rng)[0]
    grad = g.gradient(x)
    h = 1e-3
    fd = np.empty(g.n_rules)
    for l in range(g.n_rules):
        e = np.zeros(g.n_rules)
        e[l] = h
        fd[l] = (naive_value(lows, highs, sets, width, phi + e, x) - naive_value(lows, highs, sets, width, phi - e, x)) / (2 * h)
    np.testing.assert_allclose(grad, fd, rtol=1e-7, atol=1e-10)
    # directional derivative of a bank along a random direction
    Phi = rng.normal(0.0, 1.0, (2, g.n_rules))
    D = rng.normal(0.0, 1.0, (2, g.n_rules))
    fd_dir = (g.value(Phi + h * D, x) - g.value(Phi - h * D, x)) / (2 * h)
    np.testing.assert_allclose(D @ grad, fd_dir, rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("lows, highs, sets, width", CONFIGS)
def test_separable_equals_full_product_form(lows, highs, sets, width):
    g = FuzzyGrid(lows, highs, sets, width)
    rng = np.random.default_rng(3)
    xs = random_points(lows, highs, 50, rng, spill=1.0)
    batch = g.basis_batch(xs)
    for x, xb in zip(xs, batch):
        full = g.basis_full(x)
        np.testing.assert_allclose(g.basis(x), full, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(xb, full, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(g.basis_view(np.asarray(x, float)), full, rtol=1e-12, atol=1e-15)
    # memberships are per-input and normalised, and their outer product is xi
    nus = g.memberships(xs[0])
    assert [nu.size for nu in nus] == list(sets)
    outer = nus[0]
    for nu in nus[1:]:
        outer = np.multiply.outer(outer, nu).ravel()
    np.testing.assert_allclose(outer, g.basis(xs[0]), rtol=1e-12, atol=1e-15)


def test_rule_centres_order_is_c_order():
    g = FuzzyGrid([0.0, 10.0], [1.0, 12.0], [2, 3])
    np.testing.assert_allclose(
        g.rule_centres(), [[0, 10], [0, 11], [0, 12], [1, 10], [1, 11], [1, 12]]
    )
    # the rule whose centre is the input carries the largest weight
    for l, c in enumerate(g.rule_centres()):
        assert int(np.argmax(g.basis(c))) == l


def test_shared_basis_equals_each_grid():
    f = FuzzyGrid([-0.2, -0.2, -5.0, -5.0], [1.3, 1.8, 5.0, 5.0], [1, 5, 5, 5])
    h = FuzzyGrid([-0.2, -0.2], [1.3, 1.8], [1, 7])
    k = FuzzyGrid([-1.0], [1.0], [1])
    bank = SharedBasis([f, h, k], [(0, 1, 2, 3), (0, 1), (3,)])
    rng = np.random.default_rng(4)
    for x in random_points([-0.2, -0.2, -5, -5], [1.3, 1.8, 5, 5], 20, rng, spill=1.0):
        xf, xh, xk = bank.evaluate(x)
        np.testing.assert_allclose(xf, f.basis_full(x), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(xh, h.basis_full(x[:2]), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(xk, [1.0])


def test_extreme_inputs_give_the_edge_rule():
    g = FuzzyGrid([-1.0, -1.0], [1.0, 1.0], [5, 3])
    for x, rule in [((1e300, -1e300), 12), ((-1e300, 1e300), 2), ((1e3, 40.0), 14)]:
        xi = g.basis(np.array(x))
        assert np.all(np.isfinite(xi)) and abs(xi.sum() - 1.0) < 1e-12
        assert xi[rule] == pytest.approx(1.0, abs=1e-12)


def test_least_squares_fit_improves_as_sets_are_added():
    """A smooth function of two inputs: the fitted system's error falls as the grid is refined."""
    rng = np.random.default_rng(5)

    def target(x):
        return np.sin(2.0 * x[:, 0]) * np.cos(x[:, 1]) + 0.3 * x[:, 0] * x[:, 1]

    train = rng.uniform(-1.5, 1.5, (3000, 2))
    test = rng.uniform(-1.5, 1.5, (2000, 2))
    errors = []
    for k in (2, 3, 5, 8, 12):
        g = FuzzyGrid([-1.5, -1.5], [1.5, 1.5], [k, k])
        phi = g.fit(train, target(train))
        err = g.basis_batch(test) @ phi - target(test)
        errors.append(float(np.sqrt(np.mean(err**2))))
    assert all(b < a for a, b in zip(errors, errors[1:])), errors
    assert errors[-1] < 0.02 * float(np.std(target(test))), errors
    # the fit equals the least-squares solution computed from the reference basis
    g = FuzzyGrid([-1.5, -1.5], [1.5, 1.5], [4, 4])
    A = np.array([g.basis_full(x) for x in train[:400]])
    ref = np.linalg.lstsq(A, target(train[:400]), rcond=None)[0]
    np.testing.assert_allclose(g.fit(train[:400], target(train[:400])), ref, rtol=1e-8, atol=1e-10)


def test_separable_evaluation_is_cheap():
    """625 rules (5 sets on 4 inputs): the separable form beats the (R x m) product form."""
    g = FuzzyGrid([-0.2, -0.2, -5.0, -5.0], [1.3, 1.8, 5.0, 5.0], [5, 5, 5, 5])
    x = np.array([0.3, 0.7, 1.2, -2.5])

    def best(fn, reps=300):
        t = []
        for _ in range(5):
            t0 = time.thread_time()  # CPU time: waiting for a core on a loaded machine does not count
            for _ in range(reps):
                fn()
            t.append((time.thread_time() - t0) / reps)
        return min(t)

    sep = best(lambda: g.basis_view(x))
    full = best(lambda: g.basis_full(x), reps=100)
    assert sep < full
    assert sep < 100e-6  # ~8 us of CPU on the project's 2-core machines


@pytest.mark.parametrize(
    "args, message",
    [
        (([0.0], [1.0], []), "at least one input"),
        (([0.0, 0.0], [1.0], [2, 2]), "one entry per input"),
        (([0.0], [1.0], [0]), "at least one set"),
        (([1.0], [0.0], [3]), "low < high"),
        (([0.0], [float("inf")], [3]), "low < high"),
    ],
)
def test_invalid_grids_are_rejected(args, message):
    with pytest.raises(ValueError, match=message):
        FuzzyGrid(*args)
    with pytest.raises(ValueError, match="width"):
        FuzzyGrid([0.0], [1.0], [3], width=0.0)


def test_wrong_shapes_are_rejected():
    g = FuzzyGrid([0.0, 0.0], [1.0, 1.0], [3, 3])
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        g.basis([0.5])
    with pytest.raises(ValueError, match=r"\(\.\.\., 9\)"):
        g.value(np.zeros(8), [0.5, 0.5])
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        g.basis_batch(np.zeros((4, 3)))


def test_narrow_sets_far_from_every_centre_stay_finite():
    """Found in review: width 0.05 made every membership underflow far from the centres (0/0)."""
    from tt3000.controllers.fuzzy import FuzzyGrid

    g = FuzzyGrid([-1.0, 0.0], [1.0, 1.0], [41, 5], width=0.01)
    for x in ([0.025, 0.5], [50.0, -3.0], [-1e6, 1e6], [0.0125, 0.125]):
        xi = g.basis(x)
        assert np.all(np.isfinite(xi)) and xi.sum() == pytest.approx(1.0)
        np.testing.assert_allclose(xi, g.basis_full(x), atol=1e-12)
        np.testing.assert_allclose(xi, g.basis_batch(np.array([x]))[0], atol=1e-12)
    # halfway between two sets of a narrow grid: the two share the input equally
    nu = g.memberships([0.025, 0.5])[0]
    assert nu[20] == pytest.approx(0.5) and nu[21] == pytest.approx(0.5)


# -- pinned for the mutation score (docs/mutation.md) ----------------------------------------

def message(exc_info) -> str:
    return str(exc_info.value)


def gauss_nu(x, centres, sigma):
    """Normalised Gaussian memberships of one input, written out."""
    mu = np.array([math.exp(-(((x - c) / sigma) ** 2)) for c in centres])
    return mu / mu.sum()


def test_layout_of_the_grid():
    g = FuzzyGrid([0.0, -1.0, 2.0], [4.0, 1.0, 3.0], [5, 1, 3], width=0.5)
    assert g.n_inputs == 3 and g.sets == (5, 1, 3) and g.n_rules == 15 and g.width == 0.5
    np.testing.assert_array_equal(g.lows, [0.0, -1.0, 2.0])
    np.testing.assert_array_equal(g.highs, [4.0, 1.0, 3.0])
    np.testing.assert_array_equal(g.centres[0], [0.0, 1.0, 2.0, 3.0, 4.0])
    np.testing.assert_array_equal(g.centres[1], [0.0])  # one set: the middle of the range
    np.testing.assert_array_equal(g.centres[2], [2.0, 2.5, 3.0])
    np.testing.assert_array_equal(g.sigmas, [0.5, np.inf, 0.25])  # width x spacing
    assert FuzzyGrid([0.0], [2.0], [3]).sigmas[0] == 1.0  # default width 1
    assert repr(g) == "FuzzyGrid(sets=[5, 1, 3], lows=[0.0, -1.0, 2.0], highs=[4.0, 1.0, 3.0], width=0.5, rules=15)"
    assert FuzzyGrid([[0.0]], [[1.0]], [[2]]).n_inputs == 1  # any shape is flattened


@pytest.mark.parametrize("x", [[0.3, 0.7, 2.2], [3.9, -0.5, 2.9], [-2.0, 5.0, 2.6]])
def test_memberships_and_basis_by_hand(x):
    g = FuzzyGrid([0.0, -1.0, 2.0], [4.0, 1.0, 3.0], [5, 1, 3], width=0.5)
    nus = g.memberships(x)
    np.testing.assert_allclose(nus[0], gauss_nu(x[0], [0, 1, 2, 3, 4], 0.5), rtol=1e-12, atol=1e-300)
    np.testing.assert_array_equal(nus[1], [1.0])
    np.testing.assert_allclose(nus[2], gauss_nu(x[2], [2.0, 2.5, 3.0], 0.25), rtol=1e-12, atol=1e-300)
    want = np.multiply.outer(nus[0], nus[2]).ravel()
    np.testing.assert_allclose(g.basis(x), want, rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(g.basis_batch(np.array([x, x]))[1], want, rtol=1e-12, atol=1e-300)
    nus[0][:] = -1.0  # copies: the next evaluation is not affected
    np.testing.assert_allclose(g.memberships(x)[0], gauss_nu(x[0], [0, 1, 2, 3, 4], 0.5), rtol=1e-12, atol=1e-300)


def test_single_set_inputs_only():
    g = FuzzyGrid([0.0, 5.0], [1.0, 6.0], [1, 1])
    assert g.n_rules == 1
    np.testing.assert_array_equal(g.basis([10.0, -3.0]), [1.0])
    assert [nu.tolist() for nu in g.memberships([0.2, 0.3])] == [[1.0], [1.0]]
    np.testing.assert_array_equal(g.basis_batch(np.array([[0.0, 0.0], [9.0, 9.0]])), [[1.0], [1.0]])
    assert g.value(np.array([2.5]), [0.0, 0.0]) == 2.5


def test_basis_writes_into_out_and_returns_copies():
    g = FuzzyGrid([0.0, 0.0], [1.0, 1.0], [3, 2])
    out = np.full(6, np.nan)
    r = g.basis([0.2, 0.9], out=out)
    assert r is out
    np.testing.assert_allclose(out, g.basis_full([0.2, 0.9]), rtol=1e-12)
    a = g.basis([0.2, 0.9])
    g.basis([0.8, 0.1])
    np.testing.assert_allclose(a, out, rtol=0)  # a copy, not the work array
    v = g.basis_view(np.array([0.8, 0.1]))
    assert v is g.basis_view(np.array([0.3, 0.3]))  # the view is the work array


def test_inputs_beyond_the_clip_give_the_same_basis():
    """Clipping at CLIP_SPACINGS spacings beyond the outer centres changes nothing in double precision."""
    g = FuzzyGrid([0.0], [1.0], [3])
    edge = g.basis([1.0 + CLIP_SPACINGS * 0.5])
    np.testing.assert_array_equal(g.basis([1e6]), edge)
    # at x = 11 the middle set's share is exp(-(21^2 - 20^2)) = exp(-41), the first's exp(-(22^2 - 20^2))
    assert edge[1] == pytest.approx(math.exp(-41.0), rel=1e-9)
    assert edge[0] == pytest.approx(math.exp(-84.0), rel=1e-9)
    np.testing.assert_array_equal(g.basis([-1e6]), g.basis([0.0 - CLIP_SPACINGS * 0.5]))


def test_value_and_gradient():
    g = FuzzyGrid([0.0, 0.0], [1.0, 1.0], [3, 2])
    x = [0.3, 0.6]
    phi = np.arange(6.0)
    v = g.value(phi, x)
    assert isinstance(v, float) and v == pytest.approx(float(phi @ g.basis_full(x)), rel=1e-12)
    bank = np.stack([phi, -phi])
    np.testing.assert_allclose(g.value(bank, x), [v, -v], rtol=1e-12)
    np.testing.assert_array_equal(g.gradient(x), g.basis(x))
    with pytest.raises(ValueError) as e:
        g.value(np.zeros((2, 5)), x)
    assert message(e) == "FuzzyGrid.value: consequents must have shape (..., 6), got (2, 5)"


def test_ridge_fit_is_the_regularised_normal_equations():
    g = FuzzyGrid([-1.0, -1.0], [1.0, 1.0], [3, 3])
    rng = np.random.default_rng(9)
    xs = rng.uniform(-1.0, 0.0, (40, 2))  # the rules near +1 see almost no samples
    ys = np.stack([np.sin(xs[:, 0]), xs[:, 1] ** 2], axis=1)  # (N, 2): a bank of two systems
    A = np.array([g.basis_full(x) for x in xs])
    ridge = 0.1
    want = np.linalg.solve(A.T @ A + ridge * np.eye(9), A.T @ ys).T
    got = g.fit(xs, ys, ridge=ridge)
    assert got.shape == (2, 9)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
    plain = np.linalg.lstsq(A, ys[:, 0], rcond=None)[0]
    np.testing.assert_allclose(g.fit(xs, ys[:, 0]), plain, rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("args, kwargs, want", [
    (([0.0], [1.0], []), {}, "FuzzyGrid: needs at least one input (sets is empty)"),
    (([0.0, 0.0], [1.0], [2, 2]), {}, "FuzzyGrid: lows (2,) and highs (1,) must have one entry per input (2,)"),
    (([0.0], [1.0, 2.0], [2]), {}, "FuzzyGrid: lows (1,) and highs (2,) must have one entry per input (1,)"),
    (([0.0, 0.0], [1.0, 1.0], [2, 0]), {}, "FuzzyGrid: every input needs at least one set, got sets = [2, 0]"),
    (([0.0, 1.0], [1.0, 1.0], [2, 2]), {}, "FuzzyGrid: each range needs finite low < high, got lows = [0.0, 1.0], highs = [1.0, 1.0]"),
    (([np.nan], [1.0], [2]), {}, "FuzzyGrid: each range needs finite low < high, got lows = [nan], highs = [1.0]"),
    (([0.0], [np.inf], [2]), {}, "FuzzyGrid: each range needs finite low < high, got lows = [0.0], highs = [inf]"),
    (([0.0], [1.0], [2]), {"width": -1.0}, "FuzzyGrid: width must be a finite number > 0, got -1.0"),
    (([0.0], [1.0], [2]), {"width": 0.0}, "FuzzyGrid: width must be a finite number > 0, got 0.0"),
    (([0.0], [1.0], [2]), {"width": math.inf}, "FuzzyGrid: width must be a finite number > 0, got inf"),
])
def test_invalid_grid_messages(args, kwargs, want):
    with pytest.raises(ValueError) as e:
        FuzzyGrid(*args, **kwargs)
    assert message(e) == want


def test_smallest_valid_grids():
    assert FuzzyGrid([0.0], [1e-12], [1]).n_rules == 1
    assert FuzzyGrid([0.0], [1.0], [2], width=1e-3).sigmas[0] == pytest.approx(1e-3)


def test_shape_messages():
    g = FuzzyGrid([0.0, 0.0], [1.0, 1.0], [3, 3])
    with pytest.raises(ValueError) as e:
        g.memberships([0.5])
    assert message(e) == "FuzzyGrid.memberships: expected an input of shape (2,), got (1,)"
    with pytest.raises(ValueError) as e:
        g.basis([0.5, 0.5, 0.5])
    assert message(e) == "FuzzyGrid.basis: expected an input of shape (2,), got (3,)"
    with pytest.raises(ValueError) as e:
        g.basis_batch(np.zeros((4, 3)))
    assert message(e) == "FuzzyGrid.basis_batch: expected inputs of shape (N, 2), got (4, 3)"
    np.testing.assert_allclose(g.basis_batch([0.5, 0.5]), [g.basis([0.5, 0.5])])  # one point, 1-D


def test_shared_basis_maps_and_messages():
    f = FuzzyGrid([0.0, 0.0], [1.0, 2.0], [2, 3])
    h = FuzzyGrid([0.0], [1.0], [4])
    one = FuzzyGrid([0.0], [1.0], [1])
    bank = SharedBasis([f, one, h], [(2, 0), (1,), (2,)])  # f reads (x2, x0); h reads x2
    assert bank.n_inputs == 3
    x = np.array([1.7, 0.2, 0.4])
    xf, xo, xh = bank.evaluate(x)
    np.testing.assert_allclose(xf, f.basis_full([0.4, 1.7]), rtol=1e-12)
    np.testing.assert_array_equal(xo, [1.0])
    np.testing.assert_allclose(xh, h.basis_full([0.4]), rtol=1e-12)
    assert bank.xi[0] is xf and bank.xi[2] is xh
    np.testing.assert_allclose(bank.evaluate(np.array([1e9, 0.0, -1e9]))[2], h.basis([-1e9]), rtol=1e-12)
    with pytest.raises(ValueError) as e:
        SharedBasis([f, h], [(0, 1)])
    assert message(e) == "SharedBasis: 2 grids but 1 input maps"
    with pytest.raises(ValueError) as e:
        SharedBasis([f], [(0, 1, 2)])
    assert message(e) == "SharedBasis: a grid with 2 inputs got an input map of length 3"
    only_single = SharedBasis([one, one], [(4,), (0,)])
    assert only_single.n_inputs == 5
    assert [v.tolist() for v in only_single.evaluate(np.zeros(5))] == [[1.0], [1.0]]
    assert SharedBasis([], []).n_inputs == 0


def test_integer_inputs_are_evaluated_as_floats():
    g = FuzzyGrid([0.0, 0.0], [2.0, 2.0], [3, 3])
    want = g.basis_full([1.0, 2.0])
    np.testing.assert_allclose(g.basis([1, 2]), want, rtol=1e-12)
    np.testing.assert_allclose(g.basis(np.array([1, 2])), want, rtol=1e-12)
    nus = g.memberships(np.array([1, 2]))
    np.testing.assert_allclose(np.multiply.outer(nus[0], nus[1]).ravel(), want, rtol=1e-12)
    np.testing.assert_allclose(g.basis_batch(np.array([[1, 2]])), [want], rtol=1e-12)
    v = g.value(np.arange(9), [1, 2])
    assert type(v) is float and v == pytest.approx(float(np.arange(9) @ want))


def test_extreme_inputs_in_every_form():
    """Beyond the clip every form gives the edge rule (without the clip, (1e300 - c)^2 overflows to nan)."""
    g = FuzzyGrid([-1.0, -1.0], [1.0, 1.0], [5, 3])
    for x in ([1e300, -1e300], [-1e300, 1e300]):
        want = g.basis(x)
        np.testing.assert_allclose(g.basis_full(x), want, atol=1e-15)
        np.testing.assert_allclose(g.basis_batch(np.array([x]))[0], want, atol=1e-15)
        assert want.max() == pytest.approx(1.0)


def test_batch_of_narrow_sets_far_apart_stays_finite():
    """Each point is shifted by its own nearest set: a batch mixing a point on a centre and one far away
    (narrow sets: the far one's memberships are all below exp(-700) of the near one's) stays finite."""
    g = FuzzyGrid([-1.0], [1.0], [41], width=0.01)
    xs = np.array([[0.0], [1.0 + 10.0 * 0.05], [-0.0125]])
    batch = g.basis_batch(xs)
    assert np.all(np.isfinite(batch))
    for x, row in zip(xs, batch):
        np.testing.assert_allclose(row, g.basis(x), atol=1e-12)


def test_fit_without_ridge_is_the_minimum_norm_least_squares_solution():
    """Rules that no sample reaches (narrow sets: their basis underflows to exactly 0) make the normal
    equations singular; without a ridge the fit is numpy's least-squares solution, which leaves them at 0."""
    g = FuzzyGrid([0.0], [1.0], [5], width=0.05)
    xs = np.linspace(0.0, 0.3, 30)[:, None]
    ys = np.sin(3.0 * xs[:, 0])
    A = np.array([g.basis_full(x) for x in xs])
    assert np.all(A[:, 3:] == 0.0)  # the sets at 0.75 and 1.0 see nothing
    phi = g.fit(xs, ys)
    np.testing.assert_allclose(phi, np.linalg.lstsq(A, ys, rcond=None)[0], rtol=1e-9, atol=1e-12)
    assert np.all(phi[3:] == 0.0)


def test_shared_basis_clips_extreme_inputs_on_both_sides():
    f = FuzzyGrid([0.0, 0.0], [1.0, 2.0], [2, 3])
    h = FuzzyGrid([0.0], [1.0], [4])
    bank = SharedBasis([f, h], [(0, 1), (1,)])
    for x in ([1e300, -1e300], [-1e300, 1e300]):
        xf, xh = bank.evaluate(np.array(x))
        assert np.all(np.isfinite(xf)) and np.all(np.isfinite(xh))
        np.testing.assert_allclose(xf, f.basis(x), atol=1e-15)
        np.testing.assert_allclose(xh, h.basis([x[1]]), atol=1e-15)


# -- added after the first full mutation run (docs/mutation.md) ---------------------------------------


def test_a_single_set_sits_mid_range_and_a_two_set_input_clips_its_spacing_times_out():
    """An input with one set has its centre at the middle of a range that is not centred on 0; an input
    with two sets on [0, 2] (spacing 2) is clipped CLIP_SPACINGS spacings below its lowest centre."""
    g = FuzzyGrid([1.0, 0.0], [3.0, 2.0], [1, 2])
    np.testing.assert_array_equal(g.centres[0], [2.0])
    np.testing.assert_array_equal(g.rule_centres(), [[2.0, 0.0], [2.0, 2.0]])
    clipped = 0.0 - CLIP_SPACINGS * 2.0
    nu = g.memberships([0.0, -1e6])[1]
    np.testing.assert_allclose(nu, gauss_nu(clipped, [0.0, 2.0], 2.0), rtol=1e-12, atol=1e-300)


def test_a_bank_of_grids_with_no_input_of_several_sets_gives_the_constant_basis():
    """Grids whose every input has a single set have the one rule xi = [1], in a shared bank too."""
    g = FuzzyGrid([0.0, 5.0], [1.0, 6.0], [1, 1])
    bank = SharedBasis([g, g], [[0, 1], [1, 0]])
    for xi in bank.evaluate(np.array([0.5, 7.0])):
        np.testing.assert_array_equal(xi, [1.0])
    np.testing.assert_array_equal(g.basis([0.2, 5.5]), [1.0])
