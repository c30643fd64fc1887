"""Cross-validation: EVERY registered solver × every kind it supports × the fixture set
against the Clarabel reference of record (cvxpy + Clarabel on the problem as stated,
tight tolerances, polished).

Objective within 1e-8 relative (or the solver's declared ``tolerance``, e.g. OSQP), ``w``
within 1e-6 (column-scaled) where the optimum is unique (:func:`solvers.testing.unique_optimum`),
honest statuses (``optimal`` ⇒ certificate small), warm starts. The solver list is
``solvers.available_solvers()`` at collection time, so ``"cd"`` (and any newly registered
built-in) is included automatically; a built-in whose module does not import yet is
reported as skipped with the import error.
"""

import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import solvers
from solvers.testing import (
    KINDS,
    check_fixture,
    fixtures,
    objective_error,
    random_problem,
    reference_solution,
    w_error,
    unique_optimum,
)

FIXTURES = fixtures()


def _tolerance(impl) -> float:
    return max(float(getattr(impl, "tolerance", 1e-8)), 1e-8)


def _cases():
    cases = []
    for name in solvers.available_solvers():
        try:
            impl = solvers.get_solver(name)
        except ImportError as exc:  # e.g. solvers.cd while it is being written
            cases.append(pytest.param(name, None, marks=pytest.mark.skip(reason=f"{name!r} does not import: {exc}"), id=f"{name}"))
            continue
        for fx in FIXTURES:
            if impl.supports(fx.problem):
                cases.append(pytest.param(name, fx, id=f"{name}:{fx.name}"))
    return cases


CASES = _cases()


def test_every_registered_solver_is_cross_validated():
    names = {c.values[0] for c in CASES}
    assert names == set(solvers.available_solvers())
    # every kind is covered by at least two solvers (one of them the reference)
    for kind in KINDS:
        covering = {c.values[0] for c in CASES if c.values[1] is not None and c.values[1].kind == kind}
        assert "clarabel" in covering and len(covering) >= 2, (kind, covering)


def test_fixture_set_covers_the_regimes():
    regimes = {fx.regime for fx in FIXTURES}
    assert regimes == {"tall", "square", "wide", "rank-deficient", "zero-column", "scaled", "in-range"}
    assert all(fx.problem.n <= 60 and fx.problem.p <= 60 for fx in FIXTURES)
    # the square fixture is square (LSPI), the in-range ones have a zero-residual LS optimum
    sq = next(fx for fx in FIXTURES if fx.regime == "square")
    assert sq.problem.n == sq.problem.p
    ls = next(fx for fx in FIXTURES if fx.regime == "in-range" and fx.kind == "least-squares")
    assert reference_solution(ls.problem).objective <= 1e-20 * float(ls.problem.b @ ls.problem.b)
    # some optima are unique, some (duplicate columns, wide least squares) are not
    flags = [unique_optimum(fx.problem) for fx in FIXTURES]
    assert any(flags) and not all(flags)


@pytest.mark.parametrize("name,fx", CASES)
def test_solver_agrees_with_reference(name, fx):
    impl = solvers.get_solver(name)
    res = check_fixture(impl, fx, rtol=_tolerance(impl), wtol=1e-6)
    assert res.passed, f"{name} on {fx.name}: " + "; ".join(res.failures)


def test_reference_is_self_consistent():
    """The reference of record is certified: gap tiny where a certificate exists."""
    for fx in FIXTURES:
        ref = reference_solution(fx.problem)
        assert ref.status is solvers.Status.OPTIMAL, fx.name
        if fx.problem.kind in ("lasso", "ridge"):
            assert ref.gap <= 1e-10 * fx.problem.objective(np.zeros(fx.problem.p)), fx.name


# -- property tests ---------------------------------------------------------------------------


@st.composite
def problems(draw):
    kind = draw(st.sampled_from(KINDS))
    n = draw(st.integers(3, 30))
    p = draw(st.integers(1, 30))
    frac = draw(st.sampled_from([0.003, 0.03, 0.3, 0.9]))
    in_range = draw(st.booleans()) if n > p else False
    seed = draw(st.integers(0, 2**31 - 1))
    return random_problem(kind, n, p, frac, in_range=in_range, seed=seed)


@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(problems())
def test_property_solvers_agree_and_statuses_are_honest(problem):
    ref = reference_solution(problem)
    unique = unique_optimum(problem, ref)
    f0 = problem.objective(np.zeros(problem.p))
    for name in solvers.available_solvers(problem):
        impl = solvers.get_solver(name)
        tol = _tolerance(impl)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", solvers.ConvergenceWarning)
            sol = solvers.solve(problem, impl)
        assert sol.w.shape == (problem.p,)
        assert sol.gap >= 0
        if sol.status is solvers.Status.OPTIMAL:
            assert objective_error(problem, sol.objective, ref.objective) <= tol, name
            if unique:
                assert w_error(problem, sol.w, ref.w) <= 1e-6, name
            if problem.l1 and np.any(problem.weights > 0) or problem.ridge > 0:
                # a duality gap: it bounds the true suboptimality, and 'optimal' means it is small
                assert sol.objective - ref.objective <= sol.gap + 1e-12 * f0, name
                zero_r = problem.sqrt_loss and np.linalg.norm(problem.residual(sol.w)) <= 1e-8 * np.linalg.norm(problem.b)
                if not (zero_r and "dual" not in sol.info):
                    assert sol.gap <= tol * f0, (name, sol.gap, f0)


@settings(max_examples=15, deadline=None, derandomize=True)
@given(problems(), st.floats(0.0, 1.0))
def test_property_warm_start_never_hurts(problem, t):
    ref = reference_solution(problem)
    start = t * ref.w
    for name in solvers.available_solvers(problem):
        impl = solvers.get_solver(name)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", solvers.ConvergenceWarning)
            sol = solvers.solve(problem, impl, warm_start=start)
        if sol.status is solvers.Status.OPTIMAL:
            assert objective_error(problem, sol.objective, ref.objective) <= _tolerance(impl), name


# -- the check itself can fail ------------------------------------------------------------------


class _Liar:
    """Returns a perturbed reference point labelled 'optimal' (or max_iter without warning)."""

    name = "liar"

    def __init__(self, status="optimal", eps=1e-3):
        self.status, self.eps = status, eps

    def supports(self, problem):
        return problem.kind == "lasso"

    def solve(self, problem, *, warm_start=None, **options):
        w = reference_solution(problem).w + self.eps
        return solvers.Solution(w=w, objective=0.0, status=self.status, solver=self.name, iterations=1, gap=0.0, solve_time=0.0)


def test_conformance_check_catches_wrong_solvers():
    from solvers.testing import check_solver

    with pytest.raises(AssertionError, match=r"check_solver\('liar'\): 0/\d+ fixtures passed"):
        check_solver(_Liar(), regimes=["tall"])
    rep = check_solver(_Liar(), regimes=["tall"], raise_on_failure=False)
    # solve() itself demotes the false 'optimal' claims, and the check reports the claim
    assert all(r.status == "optimal_inaccurate" for r in rep.results)
    assert all(any("claimed 'optimal'" in f for f in r.failures) for r in rep.results)
    # a liar that declares a loose tolerance keeps its 'optimal' label; the comparison with
    # the reference still catches it
    loose = _Liar()
    loose.tol = 0.9
    rep = check_solver(loose, regimes=["tall"], raise_on_failure=False)
    assert all(any("relative error" in f for f in r.failures) for r in rep.results)
    assert any(any("certificate" in f for f in r.failures) for r in rep.results)
    rep = check_solver(_Liar(status="max_iter", eps=0.0), regimes=["tall"], raise_on_failure=False)
    assert all(any("without a ConvergenceWarning" in f for f in r.failures) for r in rep.results)
    # a correct solver passes, and rtol=None uses the declared tolerance
    assert check_solver("osqp", rtol=None, regimes=["tall"]).passed
    with pytest.raises(ValueError, match=r"supports none of the fixture kinds"):
        check_solver("closed-form", kinds=["lasso"])
