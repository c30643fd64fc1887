"""Property test of honest statuses over every registered solver (issue: reliability).

For generated problems of every kind, shape, column scales 1e±8 and magnitudes 1e±100:
``status == "optimal"`` ⇒ objective and certificate finite, and the objective within the
solver's declared tolerance of an independent reference.

The reference comes from a well-scaled base problem (bounded conditioning), solved by
Clarabel and by cd (the better of the two certified optima), mapped by an exact
transform: ``(αA, βb)`` with λ transformed gives ``β^k·F₀`` for every kind; column scaling
``A·diag(s)`` leaves least squares and the SPICE-weighted square-root LASSO unchanged.
Where no exact transform exists (ridge and uniform-λ kinds under column scaling) the
reference is Clarabel (equilibrated, tight) on the problem itself, kept only when the
certificate holds at 1e-10.

``test_property_statuses_are_honest_slow`` runs 10⁴ examples (``-m slow``); the default
run has a 200-example version.
"""

import math
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import solvers
from solvers.testing import _bounded_gaussian, objective_error

SOLVERS = solvers.available_solvers()


@st.composite
def cases(draw):
    kind = draw(st.sampled_from(solvers.KINDS))
    n = draw(st.integers(2, 14))
    p = draw(st.integers(1, 10))
    seed = draw(st.integers(0, 2**32 - 1))
    in_range = draw(st.booleans())
    frac = draw(st.sampled_from([1e-3, 1e-2, 0.1, 0.5, 1.5]))
    col = draw(st.sampled_from(["none", "uniform", "spread"]))
    ea = draw(st.integers(-100, 100))
    eb = draw(st.integers(-100, 100))
    return kind, n, p, seed, in_range, frac, col, ea, eb


def _base(kind, n, p, seed, in_range, frac):
    rng = np.random.default_rng(seed)
    A = _bounded_gaussian(rng, n, p)
    w0 = rng.standard_normal(p) * (rng.uniform(size=p) < 0.6)
    b = A @ w0 + (0.0 if in_range else rng.standard_normal(n))
    if not np.any(np.abs(b) > 1e-12):
        b = rng.standard_normal(n)
    corr = float(np.max(np.abs(A.T @ b)))
    lam = {
        "least-squares": None,
        "ridge": frac * float(np.linalg.norm(A, 2) ** 2),
        "lasso": frac * 2.0 * corr,
        "sqrt-lasso": frac * corr / float(np.linalg.norm(b)),
        "wsqrt-lasso": None,
    }[kind]
    return A, b, lam, rng


def _make(kind, A, b, lam):
    if kind == "least-squares":
        return solvers.LeastSquares(A, b)
    if kind == "wsqrt-lasso":
        return solvers.WeightedSqrtLasso(A, b)
    return {"ridge": solvers.Ridge, "lasso": solvers.Lasso, "sqrt-lasso": solvers.SqrtLasso}[kind](A, b, lam=lam)


def _quiet(problem, name):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", solvers.ConvergenceWarning)
        return solvers.solve(problem, name)


def _certified(problem, names=("clarabel", "cd")):
    """The lowest objective among the reference solvers that certify optimality at 1e-10."""
    best = math.inf
    for name in names:
        if name not in solvers.available_solvers(problem):
            continue
        try:
            sol = _quiet(problem, name)
        except solvers.SolverError:
            continue
        if sol.status is solvers.Status.OPTIMAL and sol.gap <= 1e-10 * sol.info["certificate_scale"]:
            best = min(best, sol.objective)
    return best


STATS = {"cases": 0, "solves": 0, "optimal": 0, "refused": 0, "no_reference": 0}


def check_case(case):
    kind, n, p, seed, in_range, frac, col, ea, eb = case
    A0, b0, lam0, rng = _base(kind, n, p, seed, in_range, frac)
    base = _make(kind, A0, b0, lam0)
    alpha, beta = 10.0**ea, 10.0**eb
    k = base.loss.degree
    s = {"none": np.ones(p), "uniform": np.full(p, 10.0 ** rng.uniform(-8, 8)), "spread": 10.0 ** rng.uniform(-8, 8, p)}[col]
    if lam0 is not None:
        lam = lam0 * {"ridge": alpha**2, "lasso": alpha * beta, "sqrt-lasso": alpha}[kind]
        if not (0 < lam < 1e300):
            return
    else:
        lam = None
    try:
        problem = _make(kind, alpha * A0 * s, beta * b0, lam)
    except ValueError:
        return  # the scaled data themselves overflow
    exact = col == "none" or kind in ("least-squares", "wsqrt-lasso") or (col == "uniform" and kind == "least-squares")
    STATS["cases"] += 1
    if exact:
        f_ref = beta**k * _certified(base)
    else:
        f_ref = _certified(problem, names=("clarabel",))
    if not math.isfinite(f_ref):
        STATS["no_reference"] += 1
    for name in SOLVERS:
        impl = solvers.get_solver(name)
        if not impl.supports(problem):
            continue
        try:
            sol = _quiet(problem, name)
        except ValueError as exc:  # refused by name: the answer is not representable
            assert "not representable" in str(exc) or "unit scale" in str(exc) or "underflow" in str(exc), exc
            STATS["refused"] += 1
            continue
        except solvers.SolverError as exc:  # an honest, named backend failure (never a false 'optimal')
            assert exc.solver == name and exc.raw_status, exc
            STATS["refused"] += 1
            continue
        STATS["solves"] += 1
        if sol.status is not solvers.Status.OPTIMAL:
            continue
        STATS["optimal"] += 1
        assert math.isfinite(sol.objective) and math.isfinite(sol.gap), (name, case)
        assert sol.gap <= sol.info["tol"] * sol.info["certificate_scale"], (name, case)
        if not math.isfinite(f_ref):
            continue
        tol = sol.info["tol"]
        if problem.penalty.has_gap:
            # F − F* ≤ gap ≤ tol·F, and the reference is itself certified to 1e-10
            assert sol.objective - f_ref <= tol * sol.objective + 1e-9 * f_ref, (name, case, sol.objective, f_ref)
        else:
            assert objective_error(problem, sol.objective, f_ref) <= max(tol, 1e-8), (name, case, sol.objective, f_ref)


_SETTINGS = dict(deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


@settings(max_examples=200, **_SETTINGS)
@given(cases())
def test_property_statuses_are_honest(case):
    check_case(case)


def test_property_regressions():
    """Cases the 10⁴-example run found (a solver's info["dual"] = None under rescaling)."""
    check_case(("lasso", 2, 6, 4_174_695_472, True, 0.1, "spread", -85, -1))


@pytest.mark.slow
@settings(max_examples=10_000, **_SETTINGS)
@given(cases())
def test_property_statuses_are_honest_slow(case):
    check_case(case)
