"""Problem types: validation (messages pinned), objectives, SPICE weights, invariances, repr."""

import dataclasses

import numpy as np
import pytest

import solvers

RNG = np.random.default_rng(12)
A = RNG.standard_normal((8, 3))
B = RNG.standard_normal(8)

ALL = [
    lambda A, b: solvers.LeastSquares(A, b),
    lambda A, b: solvers.Ridge(A, b, lam=0.3),
    lambda A, b: solvers.Lasso(A, b, lam=0.3),
    lambda A, b: solvers.SqrtLasso(A, b, lam=0.3),
    lambda A, b: solvers.WeightedSqrtLasso(A, b),
]
IDS = ["least-squares", "ridge", "lasso", "sqrt-lasso", "wsqrt-lasso"]


@pytest.mark.parametrize("make", ALL, ids=IDS)
def test_kind_and_shapes(make):
    p = make(A, B)
    assert p.n == 8 and p.p == 3 and p.shape == (8, 3)
    assert p.kind in IDS
    assert p.weights.shape == (3,)


@pytest.mark.parametrize("make", ALL, ids=IDS)
def test_non_finite_inputs(make):
    bad = A.copy()
    bad[1, 2] = np.nan
    with pytest.raises(ValueError, match=r"A must contain only finite values, got 1 NaN/inf entries"):
        make(bad, B)
    for v in (np.inf, -np.inf):
        bad = A.copy()
        bad[0, 0] = v
        with pytest.raises(ValueError, match=r"A must contain only finite values, got 1 NaN/inf entries"):
            make(bad, B)
    for v in (np.inf, -np.inf, np.nan):
        bb = B.copy()
        bb[0] = v
        with pytest.raises(ValueError, match=r"b must contain only finite values"):
            make(A, bb)


def test_finite_entries_whose_squares_overflow_are_accepted():
    """Finiteness is checked on the sum of squares of A; an overflow there (|a| > 1e154)
    is not a non-finite entry, and the SPICE weights are still those of spice_weights(A)."""
    big = A.copy()
    big[:, 1] *= 1e200
    with np.errstate(over="ignore"):
        assert not np.isfinite(big.ravel() @ big.ravel())
    for make in ALL:
        p = make(big, B)
        np.testing.assert_array_equal(p.A, big)
    w = solvers.WeightedSqrtLasso(big, B)
    np.testing.assert_array_equal(w.weights, solvers.spice_weights(big))
    assert w.spice


@pytest.mark.parametrize("make", ALL, ids=IDS)
def test_wrong_ndim_and_rows(make):
    with pytest.raises(ValueError, match=r"A must be 2-D of shape \(n, p\), got an array with shape \(8,\)"):
        make(B, B)
    with pytest.raises(ValueError, match=r"b must be 1-D of length 8 \(the number of rows of A\), got an array with shape \(8, 1\)"):
        make(A, B[:, None])
    with pytest.raises(ValueError, match=r"b must have length 8 \(the number of rows of A\), got length 7"):
        make(A, B[:7])
    with pytest.raises(ValueError, match=r"A must have at least one row and one column, got shape \(0, 3\)"):
        make(np.zeros((0, 3)), np.zeros(0))


@pytest.mark.parametrize("make", ALL, ids=IDS)
def test_type_errors_on_strings(make):
    with pytest.raises(TypeError, match=r"A must be a 2-D array of real numbers, got str"):
        make("abc", B)
    with pytest.raises(TypeError, match=r"b must be a 1-D array of real numbers, got str"):
        make(A, "abc")
    with pytest.raises(TypeError, match=r"A must be a 2-D array of real numbers, got NoneType"):
        make(None, B)


@pytest.mark.parametrize("cls", [solvers.Ridge, solvers.Lasso, solvers.SqrtLasso])
def test_lambda_validation(cls):
    with pytest.raises(ValueError, match=r"lam must be a finite number >= 0, got -0\.1"):
        cls(A, B, lam=-0.1)
    with pytest.raises(ValueError, match=r"lam must be a finite number >= 0, got inf"):
        cls(A, B, lam=float("inf"))
    with pytest.raises(TypeError, match=r"lam must be a real number, got str '0\.1'"):
        cls(A, B, lam="0.1")
    with pytest.raises(TypeError, match=r"lam must be a real number, got bool True"):
        cls(A, B, lam=True)
    assert cls(A, B, lam=np.float32(0.5)).lam == 0.5
    assert cls(A, B, lam=0).lam == 0.0


def test_weights_validation():
    with pytest.raises(ValueError, match=r"weights must have length 3 \(the number of columns of A\), got length 2"):
        solvers.WeightedSqrtLasso(A, B, weights=[1.0, 2.0])
    with pytest.raises(ValueError, match=r"weights must be >= 0, got minimum -1"):
        solvers.WeightedSqrtLasso(A, B, weights=[1.0, -1.0, 2.0])
    with pytest.raises(ValueError, match=r"weights must contain only finite values"):
        solvers.WeightedSqrtLasso(A, B, weights=[1.0, np.nan, 2.0])
    with pytest.raises(TypeError, match=r"weights must be a 1-D array of real numbers, got str"):
        solvers.WeightedSqrtLasso(A, B, weights="spice")
    p = solvers.WeightedSqrtLasso(A, B, weights=[0.0, 1.0, 2.0])
    np.testing.assert_array_equal(p.weights, [0.0, 1.0, 2.0])


def test_w_and_warm_start_validation():
    p = solvers.Lasso(A, B, lam=0.1)
    with pytest.raises(ValueError, match=r"w must have shape \(3,\) \(the number of columns of A\), got shape \(4,\)"):
        p.objective(np.zeros(4))
    with pytest.raises(ValueError, match=r"w must contain only finite values"):
        p.objective([0.0, np.nan, 0.0])
    with pytest.raises(ValueError, match=r"warm_start must have shape \(3,\) \(the number of columns of A\), got shape \(2, 3\)"):
        solvers.solve(p, "clarabel", warm_start=np.zeros((2, 3)))
    with pytest.raises(TypeError, match=r"problem must be a solvers.Problem"):
        solvers.solve((A, B), "clarabel")


def test_arrays_are_read_only_copies():
    A2, b2 = A.copy(), B.copy()
    p = solvers.Lasso(A2, b2, lam=0.1)
    A2[0, 0] = 1e6
    b2[0] = 1e6
    assert p.A[0, 0] == A[0, 0] and p.b[0] == B[0]
    assert not p.A.flags.writeable and not p.b.flags.writeable and not p.weights.flags.writeable
    with pytest.raises(ValueError):
        p.A[0, 0] = 1.0
    with pytest.raises(AttributeError):
        p.lam = 2.0  # frozen


COPY_FALSE = [
    lambda A, b: solvers.LeastSquares(A, b, copy=False),
    lambda A, b: solvers.Ridge(A, b, lam=0.3, copy=False),
    lambda A, b: solvers.Lasso(A, b, lam=0.3, copy=False),
    lambda A, b: solvers.SqrtLasso(A, b, lam=0.3, copy=False),
    lambda A, b: solvers.WeightedSqrtLasso(A, b, copy=False),
]


@pytest.mark.parametrize("make", COPY_FALSE, ids=IDS)
def test_copy_false_uses_contiguous_float64_arrays_and_freezes_them(make):
    A2, b2 = A.copy(), B.copy()
    p = make(A2, b2)
    assert p.A is A2 and p.b is b2 and p.copy is False
    if p.kind != "wsqrt-lasso":  # (whose own __init__ takes weights, not the field _weights)
        assert dataclasses.replace(p).A is A2  # a replaced problem shares the read-only arrays
    assert not A2.flags.writeable and not b2.flags.writeable
    with pytest.raises(ValueError):
        A2[0, 0] = 1.0  # the caller can no longer write to them by accident
    q = make(A, B)  # the same problem as with a copy
    assert q.objective(np.ones(3)) == ALL[IDS.index(q.kind)](A.copy(), B.copy()).objective(np.ones(3))


@pytest.mark.parametrize("make", COPY_FALSE, ids=IDS)
def test_copy_false_still_copies_what_it_cannot_use_as_is(make):
    A_f, A_int, b_strided = np.asfortranarray(A), np.arange(24).reshape(8, 3), np.repeat(B, 2)[::2]
    for A2, b2 in ((A_f, B.copy()), (A_int, B.copy()), (A.copy(), b_strided)):
        p = make(A2, b2)
        assert p.A is not A2 or p.b is not b2
        assert p.A.flags.c_contiguous and p.A.dtype == np.float64 and not p.A.flags.writeable
        assert A2.flags.writeable or A2 is p.A  # a copied input is left writeable
    with pytest.raises(ValueError, match="finite"):  # and the input is validated all the same
        make(np.full((8, 3), np.nan), B.copy())


def test_copy_must_be_a_bool_and_copies_are_c_ordered():
    with pytest.raises(TypeError, match="copy must be a bool, got str 'no'"):
        solvers.Lasso(A, B, lam=0.1, copy="no")
    p = solvers.LeastSquares(np.asfortranarray(A), B)
    assert p.A.flags.c_contiguous and np.array_equal(p.A, A)


def test_objectives_by_hand():
    w = np.array([0.5, -1.0, 2.0])
    r = B - A @ w
    assert solvers.LeastSquares(A, B).objective(w) == pytest.approx(r @ r, rel=1e-14)
    assert solvers.Ridge(A, B, lam=0.3).objective(w) == pytest.approx(r @ r + 0.3 * (w @ w), rel=1e-14)
    assert solvers.Lasso(A, B, lam=0.3).objective(w) == pytest.approx(r @ r + 0.3 * 3.5, rel=1e-14)
    assert solvers.SqrtLasso(A, B, lam=0.3).objective(w) == pytest.approx(np.linalg.norm(r) + 0.3 * 3.5, rel=1e-14)
    lam = np.linalg.norm(A, axis=0) / np.sqrt(8)
    assert solvers.WeightedSqrtLasso(A, B).objective(w) == pytest.approx(np.linalg.norm(r) + lam @ np.abs(w), rel=1e-14)


@pytest.mark.parametrize("make", ALL, ids=IDS)
def test_objective_equals_to_cvxpy_value(make):
    import cvxpy as cp

    p = make(A, B)
    prob, w = p.to_cvxpy()
    assert isinstance(prob, cp.Problem) and w.shape == (3,)
    assert prob.is_dcp()
    for _ in range(3):
        x = RNG.standard_normal(3)
        w.value = x
        assert prob.objective.value == pytest.approx(p.objective(x), rel=1e-12)


def test_spice_weights_use_rows():
    # columns (3, 4, 0) and (0, 0, 2): norms 5 and 2; n = 3 rows (docs/errata.md item 8)
    M = np.array([[3.0, 0.0], [4.0, 0.0], [0.0, 2.0]])
    np.testing.assert_allclose(solvers.spice_weights(M), [5 / np.sqrt(3), 2 / np.sqrt(3)], rtol=1e-15)
    p = solvers.WeightedSqrtLasso(M, np.ones(3))
    np.testing.assert_allclose(p.weights, [5 / np.sqrt(3), 2 / np.sqrt(3)], rtol=1e-15)
    assert p.spice
    # the fixed instance of docs/errata.md: Λ = [1.0801234497, 1.5811388301, 1.1547005384]
    E = np.array([[1, 2, 0], [0, 1, 1], [2, 0, 1], [1, 1, 1], [0, 3, 1], [1, 0, 2]], float)
    np.testing.assert_allclose(solvers.spice_weights(E), [1.0801234497, 1.5811388301, 1.1547005384], atol=1e-10)


def test_weighted_sqrt_lasso_column_scaling_invariance():
    """docs/errata.md item 8: A → A·diag(s) gives w → w/s and the same optimal value (SPICE weights)."""
    rng = np.random.default_rng(5)
    M = rng.standard_normal((30, 6))
    b = M @ np.array([1.0, 0, 0, -2.0, 0, 0.5]) + 0.3 * rng.standard_normal(30)
    s = np.logspace(-3, 3, 6)
    p1 = solvers.WeightedSqrtLasso(M, b)
    p2 = solvers.WeightedSqrtLasso(M * s, b)
    np.testing.assert_allclose(p2.weights, p1.weights * s, rtol=1e-13)
    s1 = solvers.solve(p1, "clarabel")
    s2 = solvers.solve(p2, "clarabel")
    assert s2.objective == pytest.approx(s1.objective, rel=1e-10)
    np.testing.assert_allclose(s2.w * s, s1.w, atol=1e-8)


def test_gram_is_cached_and_correct():
    p = solvers.Lasso(A, B, lam=0.1)
    g = p.gram
    assert p.gram is g
    np.testing.assert_allclose(g.G, A.T @ A, rtol=1e-14)
    np.testing.assert_array_equal(g.G, g.G.T)
    np.testing.assert_allclose(g.Atb, A.T @ B, rtol=1e-14)
    assert g.bb == pytest.approx(B @ B) and g.n == 8
    assert not g.G.flags.writeable


def test_repr():
    assert repr(solvers.LeastSquares(A, B)) == "LeastSquares(n=8, p=3)"
    assert repr(solvers.Ridge(A, B, lam=0.25)) == "Ridge(n=8, p=3, lam=0.25)"
    assert repr(solvers.Lasso(A, B, lam=0.1)) == "Lasso(n=8, p=3, lam=0.1)"
    assert repr(solvers.SqrtLasso(A, B, lam=1e-3)) == "SqrtLasso(n=8, p=3, lam=0.001)"
    assert repr(solvers.WeightedSqrtLasso(A, B)) == "WeightedSqrtLasso(n=8, p=3, weights=spice)"
    assert repr(solvers.WeightedSqrtLasso(A, B, weights=[1, 2, 3])) == "WeightedSqrtLasso(n=8, p=3, weights=[1 .. 3])"


@pytest.mark.parametrize("cls", [solvers.Ridge, solvers.Lasso, solvers.SqrtLasso])
def test_lam_is_required_not_silently_defaulted(cls):
    with pytest.raises(TypeError, match="lam"):
        cls(np.eye(2), np.ones(2))


@pytest.mark.parametrize("shape", [(9, 1), (9, 2), (12, 7), (30, 50)])
def test_gram_is_exactly_symmetric_and_equals_the_products_from_a(shape):
    rng = np.random.default_rng(shape[1])
    A_, b_ = rng.standard_normal(shape), rng.standard_normal(shape[0])
    g = solvers.Lasso(A_, b_, lam=0.1).gram
    assert np.array_equal(g.G, g.G.T)
    np.testing.assert_allclose(g.G, np.einsum("ki,kj->ij", A_, A_), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(g.Atb, np.einsum("ki,k->i", A_, b_), rtol=1e-13, atol=1e-13)
    assert g.bb == pytest.approx(float(np.sum(b_ * b_)), rel=1e-14)


@pytest.mark.parametrize("scale", [1e155, 1e-160])
def test_spice_weights_of_extreme_columns_are_their_scaled_norms(scale):
    # the sums of squares overflow (1e155² > 1e308) or lose their digits (1e-160² < 1e-308)
    rng = np.random.default_rng(0)
    A, b = rng.standard_normal((20, 5)), rng.standard_normal(20)
    ref = np.sqrt((A**2).sum(axis=0)) / np.sqrt(20) * scale  # independent route: the unit-scale norms, scaled
    p = solvers.WeightedSqrtLasso(A * scale, b)
    np.testing.assert_allclose(p.weights, ref, rtol=1e-14)
    np.testing.assert_allclose(solvers.spice_weights(A * scale), ref, rtol=1e-14)
    assert solvers.solve(p, solver="cd").status == "optimal"


def test_ridge_whose_lambda_dwarfs_the_gram_is_solved():
    # λ / ‖A‖² = 0.1 / 1e-400 overflows at unit scale; the answer Aᵀb/λ (to 1e-399 relative) is representable
    rng = np.random.default_rng(1)
    A, b = rng.standard_normal((20, 5)) * 1e-200, rng.standard_normal(20)
    sol = solvers.solve(solvers.Ridge(A, b, lam=0.1), solver="closed-form")
    assert str(sol.status) == "optimal"
    np.testing.assert_allclose(sol.w, A.T @ b / 0.1, rtol=1e-13)
