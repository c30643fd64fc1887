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

Two held-out families (issue 25) are counted against an optimum computed in extended
precision, independently of every solver:

* **near-collinear least squares** ``A = [A0, A0[:, :k] + ε·N]`` (ε = 1e-10…1e-8, optional
  column scales 1e±1, ``b`` random or near ``range(A)``) as ``LeastSquares``, ``Ridge``,
  ``Lasso`` and ``SqrtLasso`` at ``λ = 0``: the minimum by Björck's iterative refinement
  in doubled precision (:func:`solvers.testing._least_squares_optimum`), every objective
  evaluated with the same compensated residual;
* **column-scaled LASSO** (column norms 1e±8, ``λ`` from 1e-3 to 1e60 times ``λ_max``;
  square-root LASSO too): a lower bound ``max D(u)`` (long double, compensated
  residuals) over the dual points built from every solver's residual and dual, and the
  reference must not fail.
"""

import math
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import solvers
from solvers.testing import _bounded_gaussian, _exact_residual, _least_squares_optimum, dual_lower_bound, objective_error

LD = np.longdouble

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


# -- held-out families: near-collinear least squares, column-scaled LASSO ------------------------

FAMILY_STATS: dict = {}


def _count(*key):
    FAMILY_STATS[key] = FAMILY_STATS.get(key, 0) + 1


def _dd_residual(A, b, w):
    """``b − Aw`` with compensated (error-free) products, as long doubles."""
    return np.asarray(_exact_residual(A, b, np.asarray(w, dtype=np.float64)), LD)


@st.composite
def collinear_cases(draw):
    seed = draw(st.integers(0, 2**32 - 1))
    n = draw(st.integers(6, 40))
    p0 = draw(st.integers(2, min(n, 10)))
    k = draw(st.integers(1, p0))
    e = draw(st.floats(8.0, 10.0))
    scaled = draw(st.booleans())
    near_range = draw(st.booleans())
    return seed, n, p0, k, e, scaled, near_range


def check_collinear(case):
    seed, n, p0, k, e, scaled, near_range = case
    rng = np.random.default_rng(seed)
    A0 = rng.standard_normal((n, p0))
    A = np.hstack([A0, A0[:, :k] + 10.0**-e * rng.standard_normal((n, k))])
    if scaled:
        A = A * 10.0 ** rng.uniform(-1, 1, A.shape[1])  # cond(A) stays ≲ 1e13: within float64's reach
    b = A @ rng.standard_normal(A.shape[1]) + 1e-6 * rng.standard_normal(n) if near_range else rng.standard_normal(n)
    f2 = _least_squares_optimum(A, b)
    nb = float(np.linalg.norm(b))
    for problem in (solvers.LeastSquares(A, b), solvers.Ridge(A, b, lam=0.0), solvers.Lasso(A, b, lam=0.0),
                    solvers.SqrtLasso(A, b, lam=0.0)):
        deg = problem.loss.degree
        f_star = f2 if deg == 2 else math.sqrt(f2)
        floor = 1e-4 * nb**deg  # the floor of solvers.certificate_scale without a duality gap
        for name in solvers.available_solvers(problem):
            try:
                sol = _quiet(problem, name)
            except solvers.SolverError as exc:  # named, with what to use instead
                assert name == "osqp" and "solver='closed-form'" in str(exc), (name, exc)
                _count("collinear", name, "SolverError")
                continue
            _count("collinear", name, "solves")
            if sol.status is not solvers.Status.OPTIMAL:
                continue
            _count("collinear", name, "optimal")
            r = _dd_residual(A, b, sol.w)
            f = float(r @ r) if deg == 2 else float(np.sqrt(r @ r))
            excess = (f - f_star) / max(f_star, floor)
            if excess > 1e-7:
                _count("collinear", name, "optimal > 1e-7 above the minimum")
            # the promise: F − F* ≤ tol·max(F, 1e-4·f(0)), up to the long-double evaluation
            assert excess <= sol.info["tol"] * max(f, floor) / max(f_star, floor) + 1e-9, (name, problem.kind, case, f, f_star)
            # and the target, for every solver (OSQP's looser 1e-6 included): the excess
            # objective is exact, so no "optimal" least-squares answer is > 1e-7 above F*
            assert excess <= 1e-7, (name, problem.kind, case, f, f_star, sol.info["tol"])


@st.composite
def column_scaled_cases(draw):
    seed = draw(st.integers(0, 2**32 - 1))
    n = draw(st.integers(5, 30))
    p = draw(st.integers(2, 15))
    frac = draw(st.sampled_from([1e-3, 1e-2, 0.1, 0.5, 0.9, 1.5, 1e20, 1e60]))
    kind = draw(st.sampled_from(["lasso", "sqrt-lasso"]))
    return seed, n, p, frac, kind


def check_column_scaled(case):
    seed, n, p, frac, kind = case
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, p)) * 10.0 ** rng.uniform(-8, 8, p)
    b = rng.standard_normal(n)
    corr = float(np.max(np.abs(A.T @ b)))
    if kind == "lasso":
        problem = solvers.Lasso(A, b, lam=frac * 2.0 * corr)  # λ_max = 2‖Aᵀb‖∞
    else:
        problem = solvers.SqrtLasso(A, b, lam=frac * corr / float(np.linalg.norm(b)))  # λ_max = ‖Aᵀb‖∞/‖b‖
    sols = {}
    for name in solvers.available_solvers(problem):
        try:
            sols[name] = _quiet(problem, name)
        except solvers.SolverError as exc:
            assert name != "clarabel", (case, exc)  # the reference solves every valid problem
            _count("column-scaled", name, "SolverError")
    residuals = [_dd_residual(A, b, np.zeros(p))] + [_dd_residual(A, b, s.w) for s in sols.values()]
    residuals += [np.asarray(s.info["dual"], LD) for s in sols.values() if s.info.get("dual") is not None]
    lo = dual_lower_bound(problem, residuals)
    for name, sol in sols.items():
        _count("column-scaled", name, "solves")
        if sol.status is not solvers.Status.OPTIMAL:
            continue
        _count("column-scaled", name, "optimal")
        r = _dd_residual(A, b, sol.w)
        f = (float(r @ r) if kind == "lasso" else float(np.sqrt(r @ r))) + problem.lam * float(np.abs(np.asarray(sol.w, LD)).sum())
        if f - lo > 1e-7 * f:
            _count("column-scaled", name, "optimal > 1e-7 above the dual bound")
        assert f - lo <= sol.info["tol"] * f + 1e-9 * f, (name, case, f, lo)


@settings(max_examples=60, **_SETTINGS)
@given(collinear_cases())
def test_property_near_collinear_least_squares(case):
    check_collinear(case)


@settings(max_examples=60, **_SETTINGS)
@given(column_scaled_cases())
def test_property_column_scaled_lasso(case):
    check_column_scaled(case)


@pytest.mark.slow
@settings(max_examples=5_000, **_SETTINGS)
@given(collinear_cases())
def test_property_near_collinear_least_squares_slow(case):
    """5·10³ cases × 4 kinds = 2·10⁴ problems."""
    check_collinear(case)


@pytest.mark.slow
@settings(max_examples=10_000, **_SETTINGS)
@given(column_scaled_cases())
def test_property_column_scaled_lasso_slow(case):
    check_column_scaled(case)
