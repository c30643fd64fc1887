"""Public conformance check for solvers (like ``sklearn.utils.estimator_checks.check_estimator``).

>>> import solvers
>>> from solvers.testing import check_solver
>>> report = check_solver("closed-form")          # raises AssertionError on any failure
>>> report.passed
True

:func:`fixtures` generates the problem set: every kind × the regimes

``tall`` (n > p), ``square`` (n = p, an LSPI-like ``Φᵀ(Φ − γΦ')``), ``wide`` (n < p),
``rank-deficient`` (duplicate and dependent columns), ``zero-column``, ``scaled``
(column norms over 6 orders of magnitude) and ``in-range`` (``b = A w₀``: the
square-root kinds then have optima with a zero residual, docs/errata.md item 14)

× a few λ given as fractions of ``λ_max`` (the smallest λ with ``w* = 0``). The
conditioning of the unscaled designs is bounded (singular values of the
non-degenerate part within a factor ~30).

:func:`check_solver` compares a solver with the reference — Clarabel on the problem as
stated in cvxpy (``ClarabelSolver(formulation="stated")``, polished) — by objective,
by ``w`` where the optimum is unique (:func:`unique_optimum`), and checks honest
statuses (``optimal`` ⇒ small certificate), warm starts and the output types.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from ._exceptions import ConvergenceWarning, SolverError
from ._model import KINDS  # re-exported: the one vocabulary of problem kinds
from ._problems import Lasso, LeastSquares, Problem, Ridge, SqrtLasso, WeightedSqrtLasso, spice_weights
from ._registry import get_solver, solve
from ._solution import Solution, Status

__all__ = [
    "Fixture",
    "dual_lower_bound",
    "CheckResult",
    "ConformanceReport",
    "fixtures",
    "reference_solution",
    "unique_optimum",
    "objective_error",
    "w_error",
    "check_solver",
    "check_fixture",
    "random_problem",
    "KINDS",
    "REGIMES",
]

REGIMES = ("tall", "square", "wide", "rank-deficient", "zero-column", "scaled", "in-range")
#: λ as fractions of λ_max (the smallest λ for which w* = 0).
LAMBDA_FRACTIONS = (0.001, 0.01, 0.1, 1.0)


@dataclass(frozen=True, eq=False)
class Fixture:
    """One test problem: ``name`` is ``"<kind>/<regime>/<λ label>"``."""

    name: str
    kind: str
    regime: str
    problem: Problem

    def __repr__(self) -> str:
        return f"Fixture({self.name!r}, {self.problem!r})"


def _bounded_gaussian(rng, n, p, spread=30.0):
    """A random n × p matrix with singular values spread log-uniformly over [1, spread]·√max(n,p)."""
    k = min(n, p)
    U, _ = np.linalg.qr(rng.standard_normal((n, k)))
    V, _ = np.linalg.qr(rng.standard_normal((p, k)))
    s = np.exp(rng.uniform(0.0, math.log(spread), k)) * math.sqrt(max(n, p)) / spread**0.5
    return (U * s) @ V.T


def _design(regime: str, rng) -> tuple[np.ndarray, np.ndarray]:
    if regime == "tall":
        A = _bounded_gaussian(rng, 40, 12)
        b = A @ rng.standard_normal(12) + rng.standard_normal(40)
    elif regime == "square":
        # LSPI: A = Φᵀ(Φ − γΦ') with Φ' a perturbed copy of Φ — square and non-symmetric
        Phi = _bounded_gaussian(rng, 60, 16, spread=5.0)
        Phi_next = Phi + 0.3 * rng.standard_normal(Phi.shape)
        A = Phi.T @ (Phi - 0.9 * Phi_next) / 60.0
        b = Phi.T @ rng.standard_normal(60) / math.sqrt(60.0)
    elif regime == "wide":
        A = _bounded_gaussian(rng, 15, 40)
        b = rng.standard_normal(15) * 3.0
    elif regime == "rank-deficient":
        B = _bounded_gaussian(rng, 40, 9)
        A = np.column_stack([B, B[:, 2], B[:, 0] - 2.0 * B[:, 4], B[:, 7]])  # 12 columns, rank 9
        b = B @ rng.standard_normal(9) + rng.standard_normal(40)
    elif regime == "zero-column":
        A = _bounded_gaussian(rng, 40, 12)
        A[:, 5] = 0.0
        b = A @ rng.standard_normal(12) + rng.standard_normal(40)
    elif regime == "scaled":
        A = _bounded_gaussian(rng, 40, 12) * np.logspace(-3, 3, 12)
        b = A @ (rng.standard_normal(12) / np.logspace(-3, 3, 12)) + rng.standard_normal(40)
    elif regime == "in-range":
        A = _bounded_gaussian(rng, 40, 12)
        w0 = rng.standard_normal(12)
        w0[rng.permutation(12)[:4]] = 0.0
        b = A @ w0
    else:  # pragma: no cover - guarded by fixtures()
        raise ValueError(f"regime must be one of {REGIMES}, got {regime!r}")
    return A, b


def _lam_max(kind: str, A: np.ndarray, b: np.ndarray) -> float:
    corr = float(np.max(np.abs(A.T @ b)))
    if kind == "lasso":
        return 2.0 * corr
    if kind == "sqrt-lasso":
        return corr / float(np.linalg.norm(b))
    if kind == "ridge":  # no λ_max; use the scale of AᵀA
        return float(np.linalg.norm(A, 2) ** 2)
    raise ValueError(kind)


def fixtures(kinds=None, regimes=None, seed: int | None = 0) -> list[Fixture]:
    """The conformance problem set.

    Parameters
    ----------
    kinds : iterable of str, optional
        Subset of :data:`KINDS` (default: all).
    regimes : iterable of str, optional
        Subset of :data:`REGIMES` (default: all).
    seed : int or None, default 0
        Seed of the generator; the same seed gives the same problems.

    Returns
    -------
    list of Fixture
        Least squares: one per regime. Ridge: λ/‖A‖₂² ∈ {0.001, 0.01, 0.1}. Lasso and
        square-root LASSO: λ/λ_max ∈ {0.001, 0.01, 0.1, 1}. Weighted square-root
        LASSO: SPICE weights, and 0.3 × SPICE.
    """
    kinds = KINDS if kinds is None else tuple(kinds)
    regimes = REGIMES if regimes is None else tuple(regimes)
    for k in kinds:
        if k not in KINDS:
            raise ValueError(f"kinds must be a subset of {KINDS}, got {k!r}")
    for r in regimes:
        if r not in REGIMES:
            raise ValueError(f"regimes must be a subset of {REGIMES}, got {r!r}")
    out: list[Fixture] = []
    for ri, regime in enumerate(REGIMES):
        if regime not in regimes:
            continue
        rng = np.random.default_rng(None if seed is None else [seed, ri])
        A, b = _design(regime, rng)
        for kind in kinds:
            if kind == "least-squares":
                out.append(Fixture(f"{kind}/{regime}", kind, regime, LeastSquares(A, b)))
            elif kind == "ridge":
                scale = _lam_max(kind, A, b)
                for frac in LAMBDA_FRACTIONS[:3]:
                    out.append(Fixture(f"{kind}/{regime}/lam={frac:g}", kind, regime, Ridge(A, b, lam=frac * scale)))
            elif kind in ("lasso", "sqrt-lasso"):
                cls = Lasso if kind == "lasso" else SqrtLasso
                lmax = _lam_max(kind, A, b)
                for frac in LAMBDA_FRACTIONS:
                    out.append(Fixture(f"{kind}/{regime}/lam={frac:g}", kind, regime, cls(A, b, lam=frac * lmax)))
            else:
                out.append(Fixture(f"{kind}/{regime}/spice", kind, regime, WeightedSqrtLasso(A, b)))
                out.append(
                    Fixture(f"{kind}/{regime}/0.3spice", kind, regime, WeightedSqrtLasso(A, b, weights=0.3 * spice_weights(A)))
                )
    return out


def random_problem(kind: str, n: int, p: int, lam_fraction: float = 0.1, *, in_range: bool = False, seed: int | None = None) -> Problem:
    """A random problem of bounded conditioning (singular values within a factor 30).

    ``lam_fraction`` is λ/λ_max (lasso, square-root LASSO), λ/‖A‖₂² (ridge) or the
    multiplier of the SPICE weights (weighted square-root LASSO); ignored for least
    squares. ``in_range=True`` makes ``b = A w₀`` with a sparse ``w₀``.

    Parameters
    ----------
    kind : str
        One of :data:`~solvers.KINDS`.
    n, p : int
        Number of rows and columns of ``A``.
    lam_fraction : float, default 0.1
        The penalty level, relative as above.
    in_range : bool, default False
        Make ``b`` exactly ``A w₀`` (no noise), a zero-residual problem.
    seed : int, optional
        Seed of :func:`numpy.random.default_rng`.

    Returns
    -------
    Problem
        The problem of that kind.

    Raises
    ------
    ValueError
        An unknown ``kind``.
    """
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    rng = np.random.default_rng(seed)
    A = _bounded_gaussian(rng, n, p)
    w0 = rng.standard_normal(p) * (rng.uniform(size=p) < 0.5)
    b = A @ w0 + (0.0 if in_range else rng.standard_normal(n))
    if not np.any(b):
        b = A[:, 0].copy()
    if kind == "least-squares":
        return LeastSquares(A, b)
    if kind == "ridge":
        return Ridge(A, b, lam=lam_fraction * _lam_max(kind, A, b))
    if kind == "lasso":
        return Lasso(A, b, lam=lam_fraction * _lam_max(kind, A, b))
    if kind == "sqrt-lasso":
        return SqrtLasso(A, b, lam=lam_fraction * _lam_max(kind, A, b))
    return WeightedSqrtLasso(A, b, weights=lam_fraction * spice_weights(A))


# --------------------------------------------------------------------------------------
# reference and comparisons


@lru_cache(maxsize=512)
def _reference_cached(key: int, problem: Problem) -> Solution:
    from .reference import ClarabelSolver

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return solve(problem, ClarabelSolver(formulation="stated"))


def reference_solution(problem: Problem) -> Solution:
    """Reference optimum: cvxpy + Clarabel on :meth:`Problem.to_cvxpy` (tight, polished); cached.

    Parameters
    ----------
    problem : Problem
        The problem (cached by identity: the same object gives the same solution).

    Returns
    -------
    Solution
        The reference solution.
    """
    return _reference_cached(id(problem), problem)


def _f0(problem: Problem) -> float:
    return problem.objective(np.zeros(problem.p))


def objective_error(problem: Problem, f: float, f_ref: float) -> float:
    """``|f − f_ref| / max(|f_ref|, 1e-4·f(0))`` — relative, with a floor for zero optima.

    Parameters
    ----------
    problem : Problem
        The problem (gives ``f(0)``, the objective at ``w = 0``).
    f : float
        The objective value to check.
    f_ref : float
        The reference optimal value.

    Returns
    -------
    float
        The relative error.
    """
    denom = max(abs(f_ref), 1e-4 * _f0(problem), 1e-300)
    return abs(f - f_ref) / denom


def w_error(problem: Problem, w, w_ref) -> float:
    """``maxᵢ ‖aᵢ‖·|wᵢ − w_refᵢ| / max(‖b‖, 1)`` — ``w`` error in the column-scaled norm.

    Invariant under column scaling (a column scaled by ``s`` has its weight scaled by
    ``1/s``), so the regime with column norms over 6 orders is not dominated by one entry.

    Parameters
    ----------
    problem : Problem
        The problem (gives the column norms ``‖aᵢ‖`` and ``‖b‖``).
    w : array_like of shape (p,)
        The point to check.
    w_ref : array_like of shape (p,)
        The reference optimum.

    Returns
    -------
    float
        The scaled error.
    """
    norms = np.linalg.norm(problem.A, axis=0)
    return float(np.max(np.abs(np.asarray(w) - np.asarray(w_ref)) * norms) / max(float(np.linalg.norm(problem.b)), 1.0))


def unique_optimum(problem: Problem, ref: Solution | None = None) -> bool:
    """Sufficient condition (checked at the reference optimum) for a unique minimizer.

    Ridge with λ > 0 is strictly convex. Otherwise let ``E`` be the equicorrelation set
    at the reference (``|aᵢᵀu| ≥ (1 − 10⁻⁶)λᵢ``, and every coordinate with ``λᵢ = 0``;
    every minimizer is supported in ``E``). The optimum is unique if the reduced problem
    on ``E`` has a positive definite Hessian: ``A_E`` of full column rank, and for the
    square-root loss with ``r ≠ 0`` also ``u = r/‖r‖ ∉ range(A_E)`` (Tibshirani 2013,
    Lemma 2, extended to the square-root loss).

    Parameters
    ----------
    problem : Problem
        The problem.
    ref : Solution, optional
        Its reference solution (default: :func:`reference_solution`).

    Returns
    -------
    bool
        True if the minimizer is provably unique; False when the test is inconclusive.
    """
    if problem.kind == "ridge" and problem.ridge > 0:
        return True
    ref = reference_solution(problem) if ref is None else ref
    A, b, lam = problem.A, problem.b, problem.weights
    r = b - A @ ref.w
    nr = float(np.linalg.norm(r))
    nb = max(float(np.linalg.norm(b)), 1e-300)
    if problem.l1:
        if problem.sqrt_loss:
            u = r / nr if nr > 1e-9 * nb else ref.info.get("dual")
            if u is None:
                return False
            corr = np.abs(A.T @ u)
        else:
            corr = np.abs(2.0 * (A.T @ r))
        E = (lam <= 0) | (corr >= (1.0 - 1e-6) * lam)
    else:
        E = np.ones(problem.p, dtype=bool)
    if not E.any():
        return True
    AE = A[:, E]
    norms = np.linalg.norm(AE, axis=0)
    if np.any(norms == 0):
        return False
    AE = AE / norms
    s = np.linalg.svd(AE, compute_uv=False)
    if AE.shape[1] > AE.shape[0] or s[-1] < 1e-8 * s[0]:
        return False
    if problem.sqrt_loss and nr > 1e-9 * nb:
        u = r / nr
        coef, *_ = np.linalg.lstsq(AE, u, rcond=None)
        if np.linalg.norm(u - AE @ coef) < 1e-6:
            return False
    return True


def _gap_scale(problem: Problem) -> float:
    """Scale of the certificate: ``f(0)`` (duality gaps and excess objectives both bound ``f(w) − f*``)."""
    return max(_f0(problem), 1e-300)


# --------------------------------------------------------------------------------------
# the check


@dataclass(frozen=True)
class CheckResult:
    """Outcome of one fixture (``passed`` and the reasons of any failure)."""

    fixture: str
    passed: bool
    failures: tuple[str, ...] = ()
    objective_error: float = float("nan")
    w_error: float = float("nan")
    unique: bool = False
    status: str = ""
    gap: float = float("nan")


@dataclass(frozen=True)
class ConformanceReport:
    """All results of :func:`check_solver`."""

    solver: str
    results: tuple[CheckResult, ...] = field(default_factory=tuple)

    @property
    def passed(self) -> bool:
        return all(r.passed for r in self.results)

    @property
    def failures(self) -> tuple[CheckResult, ...]:
        return tuple(r for r in self.results if not r.passed)

    def summary(self) -> str:
        """A readable report: the count of passed fixtures, then one line per failure.

        Returns
        -------
        str
            The report (the message of :func:`check_solver`'s ``AssertionError``).
        """
        lines = [f"check_solver({self.solver!r}): {len(self.results) - len(self.failures)}/{len(self.results)} fixtures passed"]
        for r in self.failures:
            lines.append(f"  FAIL {r.fixture}: " + "; ".join(r.failures))
        return "\n".join(lines)


def check_fixture(
    solver,
    fixture: Fixture,
    *,
    rtol: float = 1e-8,
    wtol: float = 1e-6,
    check_warm_start: bool = True,
    check_certificate: bool = True,
) -> CheckResult:
    """Run one fixture through ``solver`` and compare with the reference (see :func:`check_solver`).

    Parameters
    ----------
    solver : str or Solver
        Registry name or instance.
    fixture : Fixture
        The test problem.
    rtol : float, default 1e-8
        Relative objective tolerance (:func:`objective_error`), also the relative
        tolerance of the certificate of an ``optimal`` result.
    wtol : float, default 1e-6
        Tolerance of :func:`w_error` where :func:`unique_optimum` holds.
    check_warm_start : bool, default True
        Also solve warm-started at the reference optimum; it must not make things worse.
    check_certificate : bool, default True
        Require ``certificate ≤ rtol·scale`` for ``optimal`` results.

    Returns
    -------
    CheckResult
        ``passed`` and the reasons of any failure, with the measured errors.
    """
    impl = get_solver(solver)
    problem = fixture.problem
    fails: list[str] = []
    ref = reference_solution(problem)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ConvergenceWarning)
            sol = solve(problem, impl)
    except SolverError as exc:
        return CheckResult(fixture.name, False, (f"SolverError: {exc}",))
    warned = any(issubclass(w.category, ConvergenceWarning) for w in caught)
    # output types and shapes
    if not isinstance(sol.w, np.ndarray) or sol.w.shape != (problem.p,) or sol.w.dtype != np.float64:
        fails.append(f"w must be a float64 array of shape ({problem.p},), got {type(sol.w).__name__} {getattr(sol.w, 'shape', None)}")
    if not isinstance(sol.status, Status):
        fails.append(f"status must be a solvers.Status, got {sol.status!r}")
    if not isinstance(sol.iterations, (int, np.integer)) or sol.iterations < 0:
        fails.append(f"iterations must be an int >= 0, got {sol.iterations!r}")
    if not (isinstance(sol.solve_time, float) and sol.solve_time >= 0):
        fails.append(f"solve_time must be a float >= 0, got {sol.solve_time!r}")
    claimed = sol.info.get("claimed_status")
    if claimed == Status.OPTIMAL.value:
        fails.append(
            f"the solver claimed 'optimal' but its certificate {sol.gap:.3g} fails its declared tol={sol.info.get('tol'):g} "
            f"(solve() reports {sol.status.value!r})"
        )
    if sol.status is Status.ERROR:
        return CheckResult(fixture.name, False, tuple(fails + ["status 'error' (no usable w)"]), status=str(sol.status))
    if sol.status is not Status.OPTIMAL and not warned:
        fails.append(f"status {sol.status.value!r} without a ConvergenceWarning")
    oerr = objective_error(problem, sol.objective, ref.objective)
    unique = unique_optimum(problem, ref)
    werr = w_error(problem, sol.w, ref.w) if unique else float("nan")
    if sol.status is Status.OPTIMAL:
        if oerr > rtol:
            fails.append(f"objective {sol.objective!r} vs reference {ref.objective!r}: relative error {oerr:.3g} > {rtol:g}")
        if unique and werr > wtol:
            fails.append(f"w differs from the (unique) reference optimum by {werr:.3g} > {wtol:g}")
        # honest status: 'optimal' must come with a small certificate, unless the certificate
        # is known to be loose (square-root loss at a zero residual, no dual offered)
        gtol = max(rtol, 1e-12) * _gap_scale(problem)
        loose = problem.sqrt_loss and float(np.linalg.norm(problem.residual(sol.w))) <= 1e-8 * float(
            np.linalg.norm(problem.b)
        ) and "dual" not in sol.info
        if check_certificate and sol.gap > gtol and not loose:
            fails.append(f"status 'optimal' but certificate {sol.gap:.3g} > {gtol:.3g}")
    if check_warm_start:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ConvergenceWarning)
                ws = solve(problem, impl, warm_start=ref.w)
            if ws.status is Status.OPTIMAL and objective_error(problem, ws.objective, ref.objective) > rtol:
                fails.append(f"warm-started at the optimum, the objective error is {objective_error(problem, ws.objective, ref.objective):.3g}")
            if ws.status is Status.ERROR:
                fails.append("warm-started at the optimum, status 'error'")
        except SolverError as exc:
            fails.append(f"warm start raised SolverError: {exc}")
    return CheckResult(fixture.name, not fails, tuple(fails), oerr, werr, unique, sol.status.value, float(sol.gap))


def check_solver(
    solver,
    kinds=None,
    rtol: float | None = 1e-8,
    *,
    wtol: float = 1e-6,
    regimes=None,
    seed: int | None = 0,
    check_certificate: bool = True,
    raise_on_failure: bool = True,
) -> ConformanceReport:
    """Check a solver against the Clarabel reference on :func:`fixtures`.

    Parameters
    ----------
    solver : str or Solver
        Registry name or instance.
    kinds : iterable of str, optional
        Restrict to these kinds (default: every kind the solver supports).
    rtol : float or None, default 1e-8
        Relative objective tolerance (:func:`objective_error`); ``None`` uses the solver's
        ``tolerance`` attribute if it declares one, else 1e-8. Also the relative
        tolerance of the certificate of ``optimal`` results.
    wtol : float, default 1e-6
        Tolerance of :func:`w_error` where :func:`unique_optimum` holds.
    regimes, seed
        Passed to :func:`fixtures`.
    check_certificate : bool, default True
        Require ``certificate ≤ rtol·scale`` for ``optimal`` results. Generic
        interior-point backends at their default tolerances (``"cvxpy:ECOS"``...) stop at
        points whose certificate is only ~√tolerance; pass False to check them.
    raise_on_failure : bool, default True
        Raise ``AssertionError`` with a summary if any fixture fails.

    Returns
    -------
    ConformanceReport

    Notes
    -----
    Per fixture: output types/shapes; status ``error`` fails; a non-optimal status must
    come with a :class:`~solvers.ConvergenceWarning`; ``optimal`` ⇒ objective within
    ``rtol``, ``w`` within ``wtol`` if unique, certificate ≤ ``rtol``·scale; a warm start
    at the reference optimum must not make things worse.
    """
    impl = get_solver(solver)
    if rtol is None:
        rtol = float(getattr(impl, "tolerance", 1e-8))
    if kinds is not None:
        kinds = tuple(kinds)
    results = []
    for fx in fixtures(kinds=kinds, regimes=regimes, seed=seed):
        if not impl.supports(fx.problem):
            continue
        results.append(check_fixture(impl, fx, rtol=rtol, wtol=wtol, check_certificate=check_certificate))
    if not results:
        raise ValueError(f"solver {getattr(impl, 'name', impl)!r} supports none of the fixture kinds {kinds or KINDS}")
    report = ConformanceReport(getattr(impl, "name", type(impl).__name__), tuple(results))
    if raise_on_failure and not report.passed:
        raise AssertionError(report.summary())
    return report


# --------------------------------------------------------------------------------------
# an independent least-squares optimum, in doubled precision


def _split(a: np.ndarray):
    """Dekker's split of float64 ``a`` into two 26-bit halves, ``a = hi + lo`` exactly."""
    c = 134217729.0 * a  # 2**27 + 1
    hi = c - (c - a)
    return hi, a - hi


def _two_prod(a: np.ndarray, b: np.ndarray):
    """``a·b = x + y`` exactly (Dekker's TwoProduct; no overflow at the magnitudes used here)."""
    x = a * b
    ah, al = _split(a)
    bh, bl = _split(b)
    return x, al * bl - (((x - ah * bh) - al * bh) - ah * bl)


def _two_sum(a: np.ndarray, b: np.ndarray):
    """``a + b = x + y`` exactly (Knuth's TwoSum)."""
    x = a + b
    z = x - a
    return x, (a - (x - z)) + (b - z)


def _exact_residual(A: np.ndarray, b: np.ndarray, *ws: np.ndarray, minus: tuple = ()) -> np.ndarray:
    """``b − Σ minus − A(w₁ + w₂ + …)`` rounded once to float64 (compensated sums, Ogita–Rump–Oishi Dot2).

    Error-free products and sums carry the residual to about ``eps·|r| + (p·eps)²·Σ|aᵢⱼwⱼ|``,
    so it stays accurate where the float64 (and even the long-double) product is all
    rounding: columns so nearly collinear that ``w`` has entries ``≫ ‖b‖/‖aⱼ‖``.
    """
    s = np.array(b, dtype=np.float64)
    c = np.zeros_like(s)
    for v in minus:
        s, q = _two_sum(s, -np.asarray(v, dtype=np.float64))
        c += q
    for w in ws:
        for j in range(A.shape[1]):
            p, e = _two_prod(A[:, j], np.full(A.shape[0], -float(w[j])))
            s, q = _two_sum(s, p)
            c += q + e
    return s + c


def _least_squares_optimum(A: np.ndarray, b: np.ndarray, steps: int = 8) -> float:
    """``min ‖b − Aw‖²`` by iterative refinement with doubled-precision residuals.

    For ``n > p``, Björck's refinement of the augmented system ``r + Aw = b``, ``Aᵀr = 0``
    (corrections from one float64 QR of ``A``; ``r`` and ``w`` kept as sums of float64
    vectors, both residuals from :func:`_exact_residual`), which converges to the solution
    of the float64 data whenever ``cond(A)·eps < 1`` — unlike refining ``w`` alone, whose
    float64 corrections keep an error of order ``eps·cond(A)²·‖r*‖``. For ``n ≤ p``
    (``r* = 0`` when ``A`` has full row rank) ``w`` alone is refined. The value returned is
    the smallest ``‖b − Aw‖²`` over the iterates, each evaluated to rounding: independent of
    every solver and certificate.
    """
    A = np.asarray(A, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    n, p = A.shape
    ws: list[np.ndarray] = []
    best = float(b @ b)
    if n <= p:
        for _ in range(steps):
            r = _exact_residual(A, b, *ws)
            best = min(best, float(r @ r))
            d, *_ = np.linalg.lstsq(A, r, rcond=None)
            ws.append(d)
        r = _exact_residual(A, b, *ws)
        return min(best, float(r @ r))
    import scipy.linalg

    Q, R = scipy.linalg.qr(A, mode="economic")
    rs: list[np.ndarray] = []
    zero = np.zeros(p)
    for _ in range(steps):
        f = _exact_residual(A, b, *ws, minus=tuple(rs))  # b − r − Aw
        g = _exact_residual(A.T, zero, *rs)  # −Aᵀr
        h = scipy.linalg.solve_triangular(R, g, trans="T")
        Qf = Q.T @ f
        ws.append(scipy.linalg.solve_triangular(R, Qf - h))
        rs.append(Q @ h + (f - Q @ Qf))
        r = _exact_residual(A, b, *ws)
        best = min(best, float(r @ r))
    return best


def dual_lower_bound(problem, residuals) -> float:
    """``max D(u)`` of a lasso or square-root lasso over dual points scaled from ``residuals``.

    Each residual ``r`` (any vector of length n, e.g. ``b − Aw`` of a candidate, or a
    solver's dual point) is scaled into the dual feasible set, ``θ = 2r·min(1, λ/(2‖Aᵀr‖∞))``
    for the lasso and ``u = r / max(‖r‖, ‖Aᵀr‖∞/λ)`` for the square-root lasso, and the dual
    objective is evaluated in long double. By weak duality the result is a lower bound on
    the optimum, independent of any solver.

    Parameters
    ----------
    problem : Lasso or SqrtLasso
        The problem.
    residuals : iterable of array_like
        Vectors of length n.

    Returns
    -------
    float
        The best lower bound found.
    """
    LD = np.longdouble
    A, b, lam = np.asarray(problem.A, LD), np.asarray(problem.b, LD), LD(problem.lam)
    best = -np.inf
    for r in residuals:
        r = np.asarray(r, LD)
        corr = np.max(np.abs(A.T @ r))
        if problem.kind == "lasso":
            th = 2 * r * min(LD(1), lam / max(2 * corr, LD(1e-300)))
            best = max(best, float(b @ th - th @ th / 4))
        else:
            u = r / max(np.sqrt(r @ r), corr / lam, LD(1e-300))
            best = max(best, float(b @ u))
    return best
