"""The statistics of (A, b) live in one explicit object, and problems stay immutable.

``solvers.precompute(A, b)`` is what problems on the same arrays share (a λ grid, a path, the
polish and the certificate); the values it serves are checked against numpy on ``A`` and ``b``.
"""

import numpy as np
import pytest

import solvers

RNG = np.random.default_rng(3)
A = RNG.standard_normal((40, 6))
B = RNG.standard_normal(40)
WIDE = RNG.standard_normal((8, 30))  # p > 2n: cd's residual mode
BW = RNG.standard_normal(8)


def _problems(A, b, pre=None):
    kw = {} if pre is None else {"precomputed": pre}
    return [solvers.LeastSquares(A, b, **kw), solvers.Ridge(A, b, lam=0.3, **kw), solvers.Lasso(A, b, lam=0.5, **kw),
            solvers.SqrtLasso(A, b, lam=0.1, **kw), solvers.WeightedSqrtLasso(A, b, **kw)]


@pytest.mark.parametrize("A, b", [(A, B), (WIDE, BW)], ids=["tall", "wide"])
def test_problems_are_not_modified_by_any_solver(A, b):
    for problem in _problems(A, b):
        before = dict(vars(problem))
        for name in solvers.available_solvers(problem):
            solvers.solve(problem, name)
        assert vars(problem).keys() == before.keys(), name
        assert all(vars(problem)[k] is v for k, v in before.items()), name


def test_problems_on_one_precomputed_share_its_statistics():
    pre = solvers.precompute(A, B)
    assert pre.computed() == ()
    problems = _problems(A, B, pre)
    assert all(p.precomputed is pre and p.A is pre.A and p.b is pre.b for p in problems)
    g = problems[0].gram
    assert all(p.gram is g for p in problems)
    np.testing.assert_allclose(g.G, A.T @ A, rtol=1e-14, atol=1e-13)
    np.testing.assert_allclose(g.Atb, A.T @ B, rtol=1e-14, atol=1e-13)
    assert g.bb == pytest.approx(float(B @ B), rel=1e-15)
    np.testing.assert_allclose(pre.column_squares, np.sum(A * A, axis=0), rtol=1e-14)
    assert pre.sumsq == pytest.approx(float(np.sum(A * A)), rel=1e-14)
    for p in problems:
        solvers.solve(p, "cd" if "cd" in solvers.available_solvers(p) else "closed-form")
    assert {"gram", "column_squares"} <= set(pre.computed())
    assert "Precomputed(n=40, p=6" in repr(pre)


def test_compressed_form_comes_from_the_shared_object():
    from solvers._compress import compress

    pre = solvers.precompute(A, B)
    p1, p2 = solvers.Lasso(A, B, lam=0.1, precomputed=pre), solvers.Lasso(A, B, lam=1.0, precomputed=pre)
    c = compress(p1)
    assert compress(p2) is c and "compressed" in pre.computed()
    w = RNG.standard_normal(6)
    # ‖b − Aw‖² = ‖Rw − z‖² + c² (from numpy on A and b)
    assert float(np.sum((c.M @ w - c.z) ** 2)) + c.c**2 == pytest.approx(float(np.sum((B - A @ w) ** 2)), rel=1e-12)


def test_path_levels_share_the_first_problems_statistics():
    problem = solvers.Lasso(A, B, lam=1.0)
    path = solvers.solve_path(problem, [2.0, 1.0, 0.5, 0.1], "cd")
    assert all(s.status is solvers.Status.OPTIMAL for s in path)
    assert "gram" in problem.precomputed.computed()
    ref = [solvers.solve(solvers.Lasso(A, B, lam=lam), "clarabel") for lam in (2.0, 1.0, 0.5, 0.1)]
    for s, r in zip(path, ref):
        assert s.objective == pytest.approx(r.objective, rel=1e-7)


def test_precomputed_of_other_arrays_is_refused_by_name():
    pre = solvers.precompute(A, B)
    with pytest.raises(ValueError, match="precomputed must be solvers.precompute"):
        solvers.Lasso(A.copy(), B, lam=0.1, precomputed=pre)
    with pytest.raises(ValueError, match="precomputed must be solvers.precompute"):
        solvers.WeightedSqrtLasso(A, B.copy(), precomputed=pre)
    with pytest.raises(TypeError, match="precomputed must be a solvers.Precomputed.*got dict"):
        solvers.Ridge(A, B, lam=0.1, precomputed={})
    with pytest.raises(TypeError, match="copy must be a bool"):
        solvers.precompute(A, B, copy="no")
    with pytest.raises(ValueError, match="A must be 2-D"):
        solvers.precompute(B, B)


def test_a_copied_input_is_not_kept_alive():
    import gc
    import weakref

    X = A.copy()
    ref = weakref.ref(X)
    pre = solvers.precompute(X, B)  # copies X
    del X
    gc.collect()
    assert ref() is None and pre.A.shape == (40, 6)
