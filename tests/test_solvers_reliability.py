"""Reliability of the solver side: one status rule in ``solve()`` for every solver.

``optimal`` only when the certificate recomputed by ``solve()`` holds at the solver's
declared tolerance (``certificate ≤ tol · S``, ``S = solvers.certificate_scale``).
"""

import warnings

import numpy as np
import pytest

import solvers
from solvers._certificate import evaluate

RNG = np.random.default_rng(12)
A = RNG.standard_normal((30, 6))
B = A @ np.array([1.0, -2, 0, 0, 0.5, 0]) + 0.1 * RNG.standard_normal(30)


class _Fixed:
    """Returns a fixed point labelled 'optimal', declaring the tolerance it is given."""

    name = "fixed"

    def __init__(self, w, tol, where="info"):
        self.w, self.where = w, where
        if where == "attribute":
            self.tol = tol
        self._tol = tol

    def supports(self, problem):
        return True

    def solve(self, problem, *, warm_start=None, **options):
        info = {"tol": self._tol} if self.where == "info" else {}
        return solvers.Solution(w=self.w, objective=0.0, status="optimal", solver=self.name, iterations=1, gap=0.0,
                                solve_time=0.0, info=info)


PROBLEMS = [
    solvers.LeastSquares(A, B),
    solvers.Ridge(A, B, lam=0.7),
    solvers.Lasso(A, B, lam=1.5),
    solvers.SqrtLasso(A, B, lam=0.3),
    solvers.WeightedSqrtLasso(A, B),
]


@pytest.mark.parametrize("problem", PROBLEMS, ids=lambda p: p.kind)
@pytest.mark.parametrize("where", ["info", "attribute"])
def test_status_rule_is_pinned_at_the_declared_tolerance(problem, where):
    ref = solvers.solve(problem, "clarabel")
    w = ref.w + 1e-4 * RNG.standard_normal(problem.p)
    F, g = evaluate(problem, w, refine=True)  # the certificate solve() reports before demoting
    S = solvers.certificate_scale(problem, F)
    assert g > 0
    # certificate = 2·tol·S: never optimal, with a warning naming the solver and the tolerance
    tol = g / (2.0 * S)
    with pytest.warns(solvers.ConvergenceWarning, match=r"\[fixed\] reported 'optimal'.*certificate .*declared tol="):
        bad = solvers.solve(problem, _Fixed(w, tol, where))
    assert bad.status is solvers.Status.OPTIMAL_INACCURATE
    assert bad.info["claimed_status"] == "optimal" and bad.info["tol"] == pytest.approx(tol)
    assert bad.gap == pytest.approx(g, rel=1e-9)
    # certificate = 0.5·tol·S: optimal, silently
    with warnings.catch_warnings():
        warnings.simplefilter("error", solvers.ConvergenceWarning)
        good = solvers.solve(problem, _Fixed(w, 4.0 * tol, where))
    assert good.status is solvers.Status.OPTIMAL and "claimed_status" not in good.info


def test_undeclared_tolerance_is_the_default():
    class Bare:
        name = "bare"

        def supports(self, problem):
            return True

        def solve(self, problem, *, warm_start=None, **options):
            return solvers.Solution(w=np.zeros(problem.p), objective=0.0, status="optimal", solver="bare", iterations=0,
                                    gap=0.0, solve_time=0.0)

    with pytest.warns(solvers.ConvergenceWarning, match=r"declared tol=1e-08"):
        sol = solvers.solve(PROBLEMS[1], Bare())
    assert sol.info["tol"] == solvers.DEFAULT_TOL and sol.status is solvers.Status.OPTIMAL_INACCURATE


def test_declared_tolerance_is_validated():
    w = np.zeros(6)
    for bad in (-1.0, 1.5, float("nan")):
        with pytest.raises(ValueError, match=r"solver 'fixed' declares tol=.*expected a float in \[0, 1\)"):
            solvers.solve(PROBLEMS[0], _Fixed(w, bad))
    with pytest.raises(TypeError, match=r"declares tol='x'"):
        solvers.solve(PROBLEMS[0], _Fixed(w, "x"))


@pytest.mark.parametrize("name", ["clarabel", "osqp", "closed-form", "cd", "cvxpy:CLARABEL", "cvxpy:SCS"])
def test_every_builtin_declares_its_tolerance(name):
    impl = solvers.get_solver(name)
    problem = next(p for p in PROBLEMS if impl.supports(p))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", solvers.ConvergenceWarning)
        sol = solvers.solve(problem, impl)
    assert 0 < sol.info["tol"] < 1
    assert sol.info["certificate_scale"] > 0
    if sol.status is solvers.Status.OPTIMAL:
        assert sol.gap <= sol.info["tol"] * sol.info["certificate_scale"]


def test_declared_tolerances_follow_the_options():
    p = PROBLEMS[2]
    assert solvers.solve(p, "clarabel").info["tol"] == pytest.approx(1e-8)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", solvers.ConvergenceWarning)
        assert solvers.solve(p, "clarabel", tol_gap_rel=1e-6, tol_gap_abs=1e-6).info["tol"] == pytest.approx(1e-4)
        assert solvers.solve(p, "osqp", eps_abs=1e-5, eps_rel=1e-5).info["tol"] == pytest.approx(1e-2)
        assert solvers.solve(p, "cd", tol=1e-7).info["tol"] == 1e-7
    assert solvers.get_solver("cvxpy:SCS").tol == 1e-3
    assert solvers.reference.CvxpySolver("SCS", tol=1e-2).tol == 1e-2
    with pytest.raises(ValueError, match=r"tol must be a float in \(0, 1\), got -1"):
        solvers.reference.CvxpySolver("SCS", tol=-1)


def test_cd_status_comes_from_the_one_certificate():
    """cd at tol=1e-15: whatever its own stop rule says, solve() judges the recomputed certificate."""
    rng = np.random.default_rng(3)
    for _ in range(5):
        X = rng.standard_normal((35, 5))
        p = solvers.Lasso(X, X @ rng.standard_normal(5) + rng.standard_normal(35), lam=0.5)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", solvers.ConvergenceWarning)
            sol = solvers.solve(p, "cd", tol=1e-15)
        if sol.status is solvers.Status.OPTIMAL:
            assert sol.gap <= 1e-15 * sol.objective


def test_the_judge_reuses_the_certificate_of_the_same_point_only(monkeypatch):
    """solve() recomputes the certificate by the very formula a solver certified with: on
    the same point and dual it is not computed twice, on any other input it is."""
    import solvers._certificate as cert

    rng = np.random.default_rng(4)
    X = rng.standard_normal((40, 6))
    y = X @ rng.standard_normal(6) + rng.standard_normal(40)
    w_cd = solvers.solve(solvers.WeightedSqrtLasso(X, y), "cd").w
    pr = solvers.WeightedSqrtLasso(X, y)
    w = solvers.solve(solvers.WeightedSqrtLasso(X, y), "clarabel").w
    calls = []
    real = cert._evaluate
    monkeypatch.setattr(cert, "_evaluate", lambda *a: calls.append(a[1].copy()) or real(*a))
    sol = solvers.solve(pr, "cd", warm_start=w_cd)  # certified at its start point
    assert len(calls) == 1 and sol.status is solvers.Status.OPTIMAL  # cd's own check; the judge reuses it
    F, gap = evaluate(pr, w)
    assert len(calls) == 2 and evaluate(pr, w) == (F, gap) and len(calls) == 2
    evaluate(pr, w, dual=np.full(pr.n, 0.01))
    assert len(calls) == 3  # another dual: computed
    w2 = w.copy()
    w2[0] += 1e-3
    assert evaluate(pr, w2)[0] > F and len(calls) == 4
    assert evaluate(pr, w, refine=True)[0] == F and len(calls) == 5
    # another problem with the same arrays (another λ) has its own result
    pr2 = solvers.WeightedSqrtLasso(pr.A, pr.b, weights=2 * pr.weights)
    assert evaluate(pr2, w)[0] > F and len(calls) == 6


def test_non_finite_point_or_objective_is_an_error():
    with pytest.warns(solvers.ConvergenceWarning, match=r"gives status 'error'"):
        sol = solvers.solve(PROBLEMS[0], _Fixed(np.full(6, np.nan), 0.1))
    assert sol.status is solvers.Status.ERROR and sol.info["claimed_status"] == "optimal"
    # a finite w whose objective overflows
    big = solvers.LeastSquares(1e200 * A, B)
    with pytest.warns(solvers.ConvergenceWarning, match=r"not both finite"):
        sol = solvers.solve(big, _Fixed(np.full(6, 1e200), 0.1))
    assert sol.status is solvers.Status.ERROR and not np.isfinite(sol.objective)


# -- the reference stays a reference on badly scaled data ------------------------------------


def _repro():
    rng = np.random.default_rng(0)
    X = rng.standard_normal((30, 6))
    y = X @ np.array([1.0, -2, 0, 0, 0.5, 0]) + 0.1 * rng.standard_normal(30)
    return X, y


@pytest.mark.parametrize("formulation", ["compressed", "stated"])
def test_clarabel_is_exact_on_tiny_columns(formulation):
    """SPICE weights make the weighted sqrt-LASSO invariant to column scaling: 1e-7·X has the optimum of X."""
    X, y = _repro()
    f_star = solvers.solve(solvers.WeightedSqrtLasso(X, y), "cd").objective  # certified, on well-scaled data
    with warnings.catch_warnings():
        warnings.simplefilter("error", solvers.ConvergenceWarning)
        sol = solvers.solve(solvers.WeightedSqrtLasso(1e-7 * X, y), "clarabel", formulation=formulation)
    assert sol.status is solvers.Status.OPTIMAL
    assert sol.objective == pytest.approx(f_star, rel=1e-10) and f_star == pytest.approx(3.7268435981, rel=1e-9)
    assert sol.gap <= 1e-10 * sol.objective


@pytest.mark.parametrize("seed", range(6))
def test_clarabel_is_exact_on_rescaled_columns(seed):
    X, y = _repro()
    rng = np.random.default_rng(seed)
    scale = 10.0 ** rng.uniform(-8, 8, X.shape[1])
    f_star = solvers.solve(solvers.WeightedSqrtLasso(X, y), "cd").objective
    sol = solvers.solve(solvers.WeightedSqrtLasso(X * scale, y), "clarabel")
    assert sol.status is solvers.Status.OPTIMAL and sol.objective == pytest.approx(f_star, rel=1e-9)


def _cubic(Z):
    import itertools

    m = Z.shape[1]
    cols = [Z[:, i] for i in range(m)]
    cols += [Z[:, i] * Z[:, j] for i, j in itertools.combinations_with_replacement(range(m), 2)]
    cols += [Z[:, i] * Z[:, j] * Z[:, k] for i, j, k in itertools.combinations_with_replacement(range(m), 3)]
    return np.column_stack(cols)


def test_clarabel_on_cubic_polynomial_features():
    """A diabetes-like design: 10 correlated standardized features, one binary, cubic features (cond ~1e18)."""
    rng = np.random.default_rng(0)
    Z = rng.standard_normal((442, 10)) @ (rng.standard_normal((10, 10)) * 0.5 + np.eye(10))
    Z[:, 1] = (Z[:, 1] > 0).astype(float)  # x² = x: exactly dependent columns
    Z = (Z - Z.mean(0)) / Z.std(0) / np.sqrt(442)
    A = _cubic(Z)
    y = 50.0 * (Z @ rng.standard_normal(10) + 0.3 * rng.standard_normal(442))
    p = solvers.WeightedSqrtLasso(A, y - y.mean())
    assert np.linalg.cond(A) > 1e15
    ref = solvers.solve(p, "cd")
    assert ref.status is solvers.Status.OPTIMAL
    for formulation in ("compressed", "stated"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", solvers.ConvergenceWarning)
            sol = solvers.solve(p, "clarabel", formulation=formulation)
        if sol.status is solvers.Status.OPTIMAL:
            assert sol.gap <= 1e-8 * sol.objective
            assert sol.objective == pytest.approx(ref.objective, rel=1e-8)
        # (and the run that produced this test ends optimal for both forms)
        assert sol.status is solvers.Status.OPTIMAL


# -- extreme magnitudes -----------------------------------------------------------------------

X0, Y0 = _repro()
F_LS = float(np.sum((Y0 - X0 @ np.linalg.lstsq(X0, Y0, rcond=None)[0]) ** 2))  # ≈ 0.2174


def _all_solvers(problem):
    out = {}
    for name in solvers.available_solvers(problem):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", solvers.ConvergenceWarning)
            out[name] = solvers.solve(problem, name)
    return out


@pytest.mark.parametrize("scale", [1e-200, 1e-160, 1e-80, 1e80, 1e155])
def test_extreme_column_magnitudes_are_solved_exactly(scale):
    for name, sol in _all_solvers(solvers.LeastSquares(scale * X0, Y0)).items():
        assert sol.status is solvers.Status.OPTIMAL, name
        assert sol.objective == pytest.approx(F_LS, rel=1e-6), name
        assert np.all(np.isfinite(sol.w)) and sol.info["rescaled"]["A"] > 0
        assert sol.w == pytest.approx(np.linalg.lstsq(X0, Y0, rcond=None)[0] / scale, rel=1e-5), name


def test_exact_magnitude_transforms_of_every_kind():
    """(αA, βb) with λ transformed exactly has the optimum β^k·F(A, b): every solver, every kind."""
    base = {
        "ridge": (solvers.Ridge(X0, Y0, lam=0.3), lambda a, b: solvers.Ridge(a * X0, b * Y0, lam=0.3 * a * a), 2),
        "lasso": (solvers.Lasso(X0, Y0, lam=2.0), lambda a, b: solvers.Lasso(a * X0, b * Y0, lam=2.0 * a * b), 2),
        "sqrt-lasso": (solvers.SqrtLasso(X0, Y0, lam=0.1), lambda a, b: solvers.SqrtLasso(a * X0, b * Y0, lam=0.1 * a), 1),
        "wsqrt-lasso": (solvers.WeightedSqrtLasso(X0, Y0), lambda a, b: solvers.WeightedSqrtLasso(a * X0, b * Y0), 1),
    }
    for kind, (p0, make, k) in base.items():
        f0 = solvers.solve(p0, "clarabel").objective
        for a, b in [(1e140, 1.0), (1e100, 1e100), (1e-140, 1.0), (1e-100, 1e-100), (1e70, 1e-70)]:
            for name, sol in _all_solvers(make(a, b)).items():
                assert np.isfinite(sol.objective) and np.isfinite(sol.gap), (kind, a, b, name)
                if sol.status is solvers.Status.OPTIMAL:
                    assert sol.objective == pytest.approx(b**k * f0, rel=1e-6), (kind, a, b, name)
                assert sol.status in (solvers.Status.OPTIMAL, solvers.Status.OPTIMAL_INACCURATE, solvers.Status.MAX_ITER)
            assert _all_solvers(make(a, b))["clarabel"].status is solvers.Status.OPTIMAL, (kind, a, b)


def test_unrepresentable_answers_are_refused_by_name():
    with pytest.raises(ValueError, match=r"objective's scale ‖b‖\^2 is not representable"):
        solvers.solve(solvers.LeastSquares(X0, 1e160 * Y0), "closed-form")
    with pytest.raises(ValueError, match=r"solution's scale ‖b‖/‖A‖ is not representable"):
        solvers.solve(solvers.LeastSquares(1e-200 * X0, 1e150 * Y0), "closed-form")
    with pytest.raises(ValueError, match=r"lam=1e-300 becomes 0 at unit scale"):
        solvers.solve(solvers.Lasso(1e200 * X0, 1e100 * Y0, lam=1e-300), "cd")


@pytest.mark.parametrize(
    "problem",
    [
        solvers.Ridge(1e155 * X0, Y0, lam=0.3),
        solvers.SqrtLasso(1e160 * X0, 1e160 * Y0, lam=0.1),
        solvers.Lasso(1e-160 * X0, Y0, lam=1e-300),
    ],
    ids=["ridge-1e155", "sqrt-lasso-1e160", "lasso-1e-160"],
)
def test_issue_magnitude_cases_are_never_optimal_and_wrong(problem):
    """λ negligible at this scale: the optimum is the least-squares one; 'optimal' only if certified."""
    k = problem.loss.degree
    f_expected = (problem.b[0] / Y0[0]) ** k * (F_LS if k == 2 else np.sqrt(F_LS))
    for name, sol in _all_solvers(problem).items():
        assert np.isfinite(sol.objective) and np.isfinite(sol.gap), name
        assert sol.objective == pytest.approx(f_expected, rel=1e-6), name
        if sol.status is solvers.Status.OPTIMAL:
            assert sol.gap <= sol.info["tol"] * sol.info["certificate_scale"]


# -- inputs and options -----------------------------------------------------------------------

_BAD_ARRAYS = {
    "complex": lambda x: x + 1j,
    "numeric strings": lambda x: x.astype(str),
    "datetime64": lambda x: np.zeros(x.shape, dtype="datetime64[s]"),
    "object": lambda x: x.astype(object),
}


@pytest.mark.parametrize("how", list(_BAD_ARRAYS))
def test_non_real_arrays_are_refused_by_name(how):
    bad = _BAD_ARRAYS[how]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no ComplexWarning passes through: a TypeError comes first
        with pytest.raises(TypeError, match=r"^A must be a 2-D array of real numbers, got an array of dtype"):
            solvers.Lasso(bad(A), B, lam=1.0)
        with pytest.raises(TypeError, match=r"^b must be a 1-D array of real numbers, got an array of dtype"):
            solvers.Lasso(A, bad(B), lam=1.0)
        with pytest.raises(TypeError, match=r"^weights must be a 1-D array of real numbers"):
            solvers.WeightedSqrtLasso(A, B, weights=bad(np.ones(6)))
        with pytest.raises(TypeError, match=r"^warm_start must be a 1-D array of length 6 of real numbers"):
            solvers.solve(PROBLEMS[2], "clarabel", warm_start=bad(np.ones(6)))
        with pytest.raises(TypeError, match=r"^w must be a 1-D array of length 6 of real numbers"):
            PROBLEMS[2].objective(bad(np.ones(6)))


def test_real_array_likes_are_still_accepted():
    p = solvers.Lasso(A.tolist(), list(B), lam=1.0)
    assert p.A.dtype == np.float64
    assert solvers.LeastSquares(A.astype(np.float32), B.astype(int)).b.dtype == np.float64


@pytest.mark.parametrize(
    "name,opts,pattern",
    [
        ("clarabel", {"max_iter": -5}, r"\[clarabel\] option max_iter must be an int >= 1 and <= 4294967295, got -5"),
        ("clarabel", {"tol_gap_abs": -1}, r"\[clarabel\] option tol_gap_abs must be a finite float > 0, got -1"),
        ("clarabel", {"tol_feas": float("nan")}, r"\[clarabel\] option tol_feas must be a finite float > 0, got nan"),
        ("osqp", {"eps_abs": -1.0}, r"\[osqp\] option eps_abs must be a finite float >= 0, got -1.0"),
        ("osqp", {"eps_rel": float("nan")}, r"\[osqp\] option eps_rel must be a finite float >= 0, got nan"),
        ("osqp", {"alpha": 2.5}, r"\[osqp\] option alpha must be a finite float > 0 and < 2, got 2.5"),
    ],
)
def test_solver_options_are_validated_by_name(name, opts, pattern):
    with pytest.raises(ValueError, match=pattern):
        solvers.solve(PROBLEMS[2], name, **opts)


def test_option_types_are_validated():
    with pytest.raises(TypeError, match=r"\[clarabel\] option verbose must be a bool, got int 1"):
        solvers.solve(PROBLEMS[2], "clarabel", verbose=1)
    with pytest.raises(TypeError, match=r"\[osqp\] option max_iter must be an int >= 1, got float 10.5"):
        solvers.solve(PROBLEMS[2], "osqp", max_iter=10.5)
    with pytest.raises(ValueError, match=r"\[osqp\] option eps_abs"):
        solvers.osqp_solver.OSQPSolver(eps_abs=-1)


def test_backend_exceptions_become_solver_errors(monkeypatch):
    import osqp

    def boom(self, *args, **kwargs):
        raise osqp.OSQPException(4)

    monkeypatch.setattr(osqp.OSQP, "setup", boom)
    with pytest.raises(solvers.SolverError, match=r"\[osqp\] OSQP setup failed.*backend status: 'OSQPException: 4'") as info:
        solvers.solve(PROBLEMS[2], "osqp")
    assert info.value.solver == "osqp" and info.value.raw_status == "OSQPException: 4"


def test_closed_form_linalg_failure_becomes_solver_error(monkeypatch):
    import scipy.linalg

    def boom(*args, **kwargs):
        raise np.linalg.LinAlgError("injected")

    monkeypatch.setattr(scipy.linalg, "cho_factor", boom)
    monkeypatch.setattr(scipy.linalg, "lstsq", boom)
    with pytest.raises(solvers.SolverError, match=r"\[closed-form\] ridge factorization failed: injected") as info:
        solvers.solve(PROBLEMS[1], "closed-form")
    assert info.value.raw_status == "LinAlgError"


def test_osqp_least_squares_is_judged_at_the_least_squares_tolerance():
    # without a penalty the certificate is the exact excess objective of the polished
    # least-squares point: OSQP's ADMM tolerance (1e-6, or 1e-2 at eps 1e-5) does not apply
    from solvers.osqp_solver import OSQPSolver

    rng = np.random.default_rng(7)
    A0 = rng.standard_normal((30, 6))
    A = np.hstack([A0, A0[:, :3] + 1e-9 * rng.standard_normal((30, 3))])  # near-collinear
    b = rng.standard_normal(30)
    f_star = float(np.sum((b - A @ np.linalg.lstsq(A, b, rcond=None)[0]) ** 2))  # independent: LAPACK's lstsq
    for p in (solvers.LeastSquares(A, b), solvers.Lasso(A, b, lam=0.0), solvers.Ridge(A, b, lam=0.0)):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", solvers.ConvergenceWarning)
            sol = solvers.solve(p, "osqp", eps_abs=1e-5, eps_rel=1e-5)
        assert sol.info["tol"] == OSQPSolver.LS_TOL == 1e-8
        if sol.status is solvers.Status.OPTIMAL:
            assert p.objective(sol.w) - f_star <= 1e-8 * sol.info["certificate_scale"] + 1e-12
