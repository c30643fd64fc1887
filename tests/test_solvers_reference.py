"""The Clarabel reference, closed forms, statuses, the registry and the certificate.

Expected values come from independent routes: the "Reference values" of docs/errata.md (CD and
Clarabel, and re-derived here with mpmath Newton on the KKT system to 1e-15), closed
forms, and the normal equations.
"""

import warnings

import numpy as np
import pytest

import solvers
from solvers.closed_form import ClosedFormSolver
from solvers.osqp_solver import OSQPSolver
from solvers.reference import ClarabelSolver, CvxpySolver

# "Reference values" of docs/errata.md: weighted square-root LASSO, fixed instance
EA = np.array([[1, 2, 0], [0, 1, 1], [2, 0, 1], [1, 1, 1], [0, 3, 1], [1, 0, 2]], float)
EB = np.array([3, 1, 4, 1, 5, 9], float)
W_STAR = np.array([0.2176240605, 0.0025142322, 2.669143944])
V_STAR = 8.9902363979


def _quiet_solve(problem, solver, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", solvers.ConvergenceWarning)
        return solvers.solve(problem, solver, **kw)


# -- the fixed instance of docs/errata.md --------------------------------------------------------------


@pytest.mark.parametrize("formulation", ["compressed", "stated"])
def test_errata_weighted_sqrt_lasso_instance(formulation):
    p = solvers.WeightedSqrtLasso(EA, EB)
    sol = solvers.solve(p, "clarabel", formulation=formulation)
    assert sol.status is solvers.Status.OPTIMAL and sol.solver == "clarabel"
    np.testing.assert_allclose(sol.w, W_STAR, atol=1e-9)  # the errata prints 10 digits
    assert sol.objective == pytest.approx(V_STAR, abs=1e-9)
    assert sol.gap <= 1e-12
    assert sol.info["formulation"] == formulation and sol.info["polished"]
    assert sol.iterations > 0 and sol.solve_time > 0 and sol.raw_status == "Solved"


def test_errata_instance_why_polish():
    """The interior point alone stops at gap ~1e-10: objective fine, w only ~√gap accurate."""
    p = solvers.WeightedSqrtLasso(EA, EB)
    raw = solvers.solve(p, "clarabel", polish=False)
    assert raw.objective == pytest.approx(V_STAR, abs=1e-8)
    assert 1e-8 < np.max(np.abs(raw.w - W_STAR)) < 1e-3
    assert not raw.info["polished"]


def test_errata_dual_point_from_clarabel():
    p = solvers.WeightedSqrtLasso(EA, EB)
    sol = solvers.solve(p, "clarabel")
    u = sol.info["dual"]
    assert np.linalg.norm(u) <= 1 + 1e-8
    assert np.all(np.abs(EA.T @ u) <= p.weights * (1 + 1e-6))
    assert EB @ u == pytest.approx(V_STAR, abs=1e-8)  # strong duality (docs/errata.md item 15)


@pytest.mark.parametrize(
    "alpha,beta,g,lam,expected",
    [(5, 2, 3, 0.5, 1.3110177635), (5, 2, -3, 1.2, -0.6982162743), (5, 2, 3, 1.5, 0.0), (9, 1, 3, 0.5, 3.0)],
)
def test_errata_coordinate_minimizer_cases(alpha, beta, g, lam, expected):
    """argmin_x ‖b̃ − c x‖ + λ|x| for (α=‖b̃‖², β=‖c‖², g=cᵀb̃, λ) — one-column SqrtLasso."""
    c = np.array([[np.sqrt(beta)], [0.0]])
    bt = np.array([g / np.sqrt(beta), np.sqrt(max(alpha - g * g / beta, 0.0))])
    sol = solvers.solve(solvers.SqrtLasso(c, bt, lam=lam), "clarabel")
    assert sol.w[0] == pytest.approx(expected, abs=1e-8)


# -- stated vs compressed ---------------------------------------------------------------


@pytest.mark.parametrize(
    "make",
    [
        lambda A, b: solvers.LeastSquares(A, b),
        lambda A, b: solvers.Ridge(A, b, lam=0.5),
        lambda A, b: solvers.Lasso(A, b, lam=2.0),
        lambda A, b: solvers.SqrtLasso(A, b, lam=0.3),
        lambda A, b: solvers.WeightedSqrtLasso(A, b),
    ],
    ids=["least-squares", "ridge", "lasso", "sqrt-lasso", "wsqrt-lasso"],
)
@pytest.mark.parametrize("shape", [(50, 8), (8, 20)], ids=["tall", "wide"])
def test_compressed_equals_stated(make, shape):
    rng = np.random.default_rng(shape[0])
    A = rng.standard_normal(shape)
    b = rng.standard_normal(shape[0])
    p = make(A, b)
    s1 = solvers.solve(p, "clarabel", formulation="stated", polish=False)
    s2 = solvers.solve(p, "clarabel", formulation="compressed", polish=False)
    assert s2.objective == pytest.approx(s1.objective, rel=1e-8, abs=1e-10)
    s1 = solvers.solve(p, "clarabel", formulation="stated")
    s2 = solvers.solve(p, "clarabel", formulation="compressed")
    assert s2.objective == pytest.approx(s1.objective, rel=1e-12, abs=1e-14)
    if p.kind != "least-squares" or shape[0] > shape[1]:  # unique optimum
        np.testing.assert_allclose(s2.w, s1.w, atol=1e-8)


def test_compressed_equals_stated_medium_laplace_like():
    """A medium BRPI-like design (n=700, p=130 Laplace-type features, ill-conditioned)."""
    rng = np.random.default_rng(3)
    n, M = 700, 8
    x = rng.uniform(-1, 1, (n, 2))
    k = np.arange(1, M + 1)
    f0 = np.sin(np.pi * k * (x[:, :1] + 1.1) / 2.2)
    f1 = np.sin(np.pi * k * (x[:, 1:] + 1.1) / 2.2)
    psi = np.column_stack([np.ones(n), (f0[:, :, None] * f1[:, None, :]).reshape(n, -1)])
    a = rng.integers(0, 2, n)
    phi = np.zeros((n, 2 * psi.shape[1]))
    for i in range(2):
        phi[a == i, i * psi.shape[1] : (i + 1) * psi.shape[1]] = psi[a == i]
    A = phi - 0.95 * np.roll(phi, 1, axis=0)
    b = -x[:, 0] ** 2
    p = solvers.WeightedSqrtLasso(A, b)
    s1 = solvers.solve(p, "clarabel", formulation="stated")
    s2 = solvers.solve(p, "clarabel", formulation="compressed")
    assert s1.status is solvers.Status.OPTIMAL and s2.status is solvers.Status.OPTIMAL
    assert s2.objective == pytest.approx(s1.objective, rel=1e-10)
    assert s2.gap <= 1e-9 * np.linalg.norm(b) and s1.gap <= 1e-9 * np.linalg.norm(b)


def test_clarabel_options_validated():
    p = solvers.Lasso(EA, EB, lam=0.1)
    with pytest.raises(ValueError, match=r"formulation must be 'compressed' or 'stated', got 'qr'"):
        solvers.solve(p, "clarabel", formulation="qr")
    with pytest.raises(ValueError, match=r"unknown Clarabel settings \['tol_gap'\]"):
        solvers.solve(p, "clarabel", tol_gap=1e-3)
    with pytest.raises(TypeError, match=r"polish must be a bool, got str"):
        ClarabelSolver(polish="yes")
    loose = solvers.solve(p, ClarabelSolver(tol_gap_abs=1e-4, tol_gap_rel=1e-4, tol_feas=1e-4, polish=False))
    assert loose.objective == pytest.approx(solvers.solve(p, "clarabel").objective, rel=1e-3)


# -- closed forms -------------------------------------------------------------------------


def test_ridge_closed_form_corrected_sign():
    """docs/errata.md item 6: ŵ = (AᵀA + λI)⁻¹Aᵀb has zero gradient; the printed (AᵀA − λI)⁻¹Aᵀb does not."""
    rng = np.random.default_rng(6)
    A, b, lam = rng.standard_normal((40, 6)), rng.standard_normal(40), 3.0
    p = solvers.Ridge(A, b, lam=lam)
    sol = solvers.solve(p, "closed-form")

    def grad(w):
        return -2 * A.T @ (b - A @ w) + 2 * lam * w

    assert np.linalg.norm(grad(sol.w)) < 1e-12 * np.linalg.norm(2 * A.T @ b)
    printed = np.linalg.solve(A.T @ A - lam * np.eye(6), A.T @ b)
    assert np.linalg.norm(grad(printed)) > 1e-2
    ref = solvers.solve(p, "clarabel", polish=False)
    assert ref.objective == pytest.approx(sol.objective, rel=1e-9)
    np.testing.assert_allclose(ref.w, sol.w, atol=1e-4)
    assert sol.gap < 1e-12 * p.objective(np.zeros(6))


@pytest.mark.parametrize("shape", [(40, 6), (6, 40)], ids=["tall", "wide"])
def test_ridge_closed_form_matches_normal_equations(shape):
    rng = np.random.default_rng(7)
    A, b = rng.standard_normal(shape), rng.standard_normal(shape[0])
    sol = solvers.solve(solvers.Ridge(A, b, lam=0.7), "closed-form")
    np.testing.assert_allclose(sol.w, np.linalg.solve(A.T @ A + 0.7 * np.eye(shape[1]), A.T @ b), rtol=1e-10, atol=1e-12)


def test_least_squares_closed_form_and_minimum_norm():
    rng = np.random.default_rng(8)
    A, b = rng.standard_normal((30, 5)), rng.standard_normal(30)
    ls = solvers.solve(solvers.LeastSquares(A, b), "closed-form")
    np.testing.assert_allclose(A.T @ (b - A @ ls.w), 0, atol=1e-12)  # normal equations
    ref = solvers.solve(solvers.LeastSquares(A, b), "clarabel", polish=False)
    assert ref.objective == pytest.approx(ls.objective, rel=1e-9)
    # rank deficient: duplicate column; the closed form is the minimum-norm minimizer
    D = np.column_stack([A, A[:, 0]])
    sol = solvers.solve(solvers.LeastSquares(D, b), "closed-form")
    assert sol.info["rank"] == 5
    assert sol.w[0] == pytest.approx(sol.w[5], rel=1e-10)  # the norm is minimal when split evenly
    np.testing.assert_allclose(D @ sol.w, A @ ls.w, atol=1e-10)
    # λ = 0 ridge is least squares
    r0 = solvers.solve(solvers.Ridge(A, b, lam=0.0), "closed-form")
    np.testing.assert_allclose(r0.w, ls.w, atol=1e-13)


def test_closed_form_rejects_options_and_kinds():
    p = solvers.LeastSquares(EA, EB)
    with pytest.raises(TypeError, match=r"closed-form takes no options, got \['tol'\]"):
        solvers.solve(p, "closed-form", tol=1e-3)
    with pytest.raises(ValueError, match=r"solver 'closed-form' does not support 'lasso' problems; solvers that do: \[.*'clarabel'.*'osqp'"):
        solvers.solve(solvers.Lasso(EA, EB, lam=0.1), "closed-form")


# -- statuses and backend failures --------------------------------------------------------


def test_clarabel_max_iter_is_honest():
    p = solvers.SqrtLasso(EA, EB, lam=0.3)
    with pytest.warns(solvers.ConvergenceWarning, match=r"\[clarabel\] stopped with status 'max_iter'"):
        sol = solvers.solve(p, "clarabel", max_iter=2, polish=False)
    assert sol.status is solvers.Status.MAX_ITER and sol.raw_status == "MaxIterations"
    assert not sol.ok
    assert sol.objective > solvers.solve(p, "clarabel").objective


def test_osqp_max_iter_is_honest():
    rng = np.random.default_rng(9)
    p = solvers.Lasso(rng.standard_normal((30, 8)), rng.standard_normal(30), lam=0.5)
    with pytest.warns(solvers.ConvergenceWarning, match=r"\[osqp\] stopped with status 'max_iter'"):
        sol = solvers.solve(p, "osqp", max_iter=5)
    assert sol.status is solvers.Status.MAX_ITER and sol.raw_status == "maximum iterations reached"


def _backend(name, *args):
    """A cvxpy backend parameter, skipped with a reason where the backend is not installed."""
    import cvxpy as cp

    missing = name not in cp.installed_solvers()
    reason = f"cvxpy backend {name} is not installed (optional: the test extra ships SCS and Clarabel)"
    return pytest.param(name, *args, marks=pytest.mark.skipif(missing, reason=reason), id=name)


@pytest.mark.parametrize("backend,opts", [_backend("ECOS", {"max_iters": 1}), _backend("SCS", {"max_iters": 2})])
def test_cvxpy_backend_iteration_limit_is_honest(backend, opts):
    p = solvers.SqrtLasso(EA, EB, lam=0.3)
    with pytest.warns(solvers.ConvergenceWarning, match=rf"\[cvxpy:{backend}\] stopped"):
        sol = solvers.solve(p, f"cvxpy:{backend}", **opts)
    assert sol.status in (solvers.Status.MAX_ITER, solvers.Status.OPTIMAL_INACCURATE)
    assert sol.raw_status in ("user_limit", "optimal_inaccurate")


def test_cvxpy_backend_failure_raises_solver_error():
    p = solvers.SqrtLasso(EA, EB, lam=0.3)  # an SOCP: OSQP (a QP solver) cannot solve it
    with pytest.raises(solvers.SolverError, match=r"\[cvxpy:OSQP\].*backend status: 'solver_error'") as info:
        solvers.solve(p, "cvxpy:OSQP")
    assert info.value.solver == "cvxpy:OSQP" and info.value.raw_status == "solver_error"


def test_cvxpy_unknown_backend():
    with pytest.raises(ValueError, match=r"backend must be an installed cvxpy solver, one of \[.*'SCS'.*\], got 'NOPE'"):
        solvers.solve(solvers.Lasso(EA, EB, lam=0.1), "cvxpy:nope")
    with pytest.raises(TypeError, match=r"backend must be a non-empty str"):
        CvxpySolver("")


@pytest.mark.parametrize(
    "backend,rtol", [_backend("SCS", 1e-4), _backend("ECOS", 1e-6), _backend("CLARABEL", 1e-6)]
)
def test_cvxpy_backends_agree(backend, rtol):
    p = solvers.WeightedSqrtLasso(EA, EB)
    sol = solvers.solve(p, f"cvxpy:{backend}", **({"eps": 1e-8} if backend == "SCS" else {}))
    assert sol.solver == f"cvxpy:{backend}" and sol.status is solvers.Status.OPTIMAL
    assert sol.objective == pytest.approx(V_STAR, rel=rtol)
    assert sol.raw_status == "optimal" and sol.info["backend"] == backend


def test_warm_start_accepted_everywhere():
    rng = np.random.default_rng(10)
    p = solvers.Lasso(rng.standard_normal((30, 8)), rng.standard_normal(30), lam=0.5)
    ref = solvers.solve(p, "clarabel")
    for name in ["clarabel", "osqp", "cvxpy:SCS"]:
        sol = _quiet_solve(p, name, warm_start=ref.w)
        assert sol.objective == pytest.approx(ref.objective, rel=1e-4)
    assert solvers.solve(p, "clarabel", warm_start=ref.w).info["warm_start"] == "ignored"
    assert solvers.solve(p, "osqp", warm_start=ref.w).info["warm_start"] is True


# -- registry -----------------------------------------------------------------------------


class _NumpyLstsq:
    """A user's own solver: numpy lstsq for least squares."""

    name = "my-lstsq"

    def supports(self, problem):
        return problem.kind == "least-squares"

    def solve(self, problem, *, warm_start=None, **options):
        w = np.linalg.lstsq(problem.A, problem.b, rcond=None)[0]
        return solvers.Solution(w=w, objective=0.0, status="optimal", solver=self.name, iterations=1, gap=0.0, solve_time=0.0)


@pytest.fixture
def clean_registry(monkeypatch):
    from solvers import _registry

    monkeypatch.setattr(_registry, "_INSTANCES", dict(_registry._INSTANCES))
    return _registry


def test_available_solvers():
    names = solvers.available_solvers()
    assert {"clarabel", "osqp", "closed-form", "cd"} <= set(names)
    assert names == sorted(names)
    sq = solvers.available_solvers(solvers.SqrtLasso(EA, EB, lam=0.1))
    assert "clarabel" in sq and "osqp" not in sq and "closed-form" not in sq
    ls = solvers.available_solvers(solvers.LeastSquares(EA, EB))
    assert {"clarabel", "osqp", "closed-form"} <= set(ls)


def test_register_user_solver(clean_registry):
    mine = _NumpyLstsq()
    solvers.register_solver("my-lstsq", mine)
    assert "my-lstsq" in solvers.available_solvers()
    assert solvers.get_solver("my-lstsq") is mine
    p = solvers.LeastSquares(EA, EB)
    sol = solvers.solve(p, "my-lstsq")
    # objective and gap are recomputed by solve(), whatever the solver claimed
    assert sol.objective == pytest.approx(p.objective(sol.w)) and sol.objective > 0
    assert sol.status is solvers.Status.OPTIMAL and sol.gap < 1e-10
    assert sol.solve_time > 0
    with pytest.raises(ValueError, match=r"a solver named 'my-lstsq' is already registered; pass overwrite=True"):
        solvers.register_solver("my-lstsq", mine)
    solvers.register_solver("my-lstsq", _NumpyLstsq(), overwrite=True)
    with pytest.raises(ValueError, match=r"a solver named 'osqp' is already registered"):
        solvers.register_solver("osqp", mine)
    with pytest.raises(ValueError, match=r"name must not start with 'cvxpy:'"):
        solvers.register_solver("cvxpy:MINE", mine)
    with pytest.raises(TypeError, match=r"solver must implement the Solver protocol"):
        solvers.register_solver("broken", object())
    with pytest.raises(ValueError, match=r"solver 'my-lstsq' does not support 'ridge' problems; solvers that do: \[.*'closed-form'"):
        solvers.solve(solvers.Ridge(EA, EB, lam=1.0), "my-lstsq")


def test_user_instance_in_solve_without_registering():
    sol = solvers.solve(solvers.LeastSquares(EA, EB), _NumpyLstsq())
    assert sol.solver == "my-lstsq"
    np.testing.assert_allclose(sol.w, solvers.solve(solvers.LeastSquares(EA, EB), "closed-form").w, atol=1e-12)
    assert isinstance(solvers.get_solver(OSQPSolver()), OSQPSolver)


def test_unknown_solver_lists_the_solvers():
    with pytest.raises(ValueError, match=r"solver must be one of \[.*'clarabel'.*'closed-form'.*'osqp'.*\] or 'cvxpy:NAME', got 'gurobi'"):
        solvers.solve(solvers.Lasso(EA, EB, lam=0.1), "gurobi")
    with pytest.raises(TypeError, match=r"solver must be a registered name \(str\) or a Solver instance, got int"):
        solvers.solve(solvers.Lasso(EA, EB, lam=0.1), 3)


def test_unsupported_kind_lists_capable_solvers():
    with pytest.raises(ValueError, match=r"solver 'osqp' does not support 'sqrt-lasso' problems; solvers that do: \[.*'clarabel'.*\]") as e:
        solvers.solve(solvers.SqrtLasso(EA, EB, lam=0.1), "osqp")
    assert "'osqp'" not in str(e.value).split("do:")[1] and "closed-form" not in str(e.value)


def test_solver_reprs():
    assert repr(ClarabelSolver()) == "ClarabelSolver(formulation='compressed', polish=True)"
    assert repr(CvxpySolver("scs")) == "CvxpySolver(backend='SCS')"
    assert repr(OSQPSolver()) == "OSQPSolver()"
    assert repr(ClosedFormSolver()) == "ClosedFormSolver(name='closed-form')"
    sol = solvers.solve(solvers.LeastSquares(EA, EB), "closed-form")
    assert repr(sol).startswith("Solution(solver='closed-form', status='optimal', objective=")


# -- the certificate ------------------------------------------------------------------------


def _problems():
    rng = np.random.default_rng(11)
    A, b = rng.standard_normal((25, 6)), rng.standard_normal(25)
    return [
        solvers.LeastSquares(A, b),
        solvers.Ridge(A, b, lam=0.5),
        solvers.Lasso(A, b, lam=2.0),
        solvers.SqrtLasso(A, b, lam=0.2),
        solvers.WeightedSqrtLasso(A, b),
        solvers.WeightedSqrtLasso(EA, EB),
    ]


@pytest.mark.parametrize("p", _problems(), ids=repr)
def test_certificate_zero_at_optimum_positive_elsewhere(p):
    ref = solvers.solve(p, "clarabel")
    scale = p.objective(np.zeros(p.p))
    assert 0 <= solvers.certificate(p, ref.w) <= 1e-10 * scale
    rng = np.random.default_rng(0)
    for _ in range(5):
        w = ref.w + 1e-3 * rng.standard_normal(p.p)
        c = solvers.certificate(p, w)
        assert c > 0
        if p.l1 or p.ridge > 0:  # a duality gap bounds the suboptimality
            assert c >= p.objective(w) - ref.objective - 1e-12 * scale


@pytest.mark.parametrize("p", [q for q in _problems() if q.l1], ids=repr)
def test_dual_point_is_feasible(p):
    rng = np.random.default_rng(1)
    for _ in range(5):
        u = solvers.dual_point(p, rng.standard_normal(p.p))
        if p.sqrt_loss:
            assert np.linalg.norm(u) <= 1 + 1e-12
        assert np.all(np.abs(p.A.T @ u) <= p.weights * (1 + 1e-12))


def test_certificate_zero_residual_needs_the_dual():
    """b in range(A): the residual-based dual is u = 0 (loose); Clarabel's dual certifies (docs/errata.md item 15)."""
    rng = np.random.default_rng(2)
    A = rng.standard_normal((30, 8))
    w0 = np.array([1.0, -2.0, 0, 0, 0.5, 0, 0, 3.0])
    p = solvers.SqrtLasso(A, A @ w0, lam=0.01)
    sol = solvers.solve(p, "clarabel")
    np.testing.assert_allclose(sol.w, w0, atol=1e-9)
    # without a dual: the residual is rounding noise and so is the dual point scaled from it;
    # the gap F − bᵀu lies anywhere in (0, 2F] with the machine's rounding (0.45·F on one, over 0.5·F on
    # another), far above tol·F
    assert solvers.certificate(p, sol.w) > 1e-3 * p.penalty(sol.w)
    assert sol.gap <= 1e-9 * np.linalg.norm(p.b)  # solve() passes Clarabel's dual
    with pytest.raises(ValueError, match=r"dual must be a finite array of shape \(30,\), got shape \(3,\)"):
        solvers.certificate(p, sol.w, dual=np.zeros(3))


def test_closed_form_square_systems_lu_or_minimum_norm():
    """Square LSTD-like systems: LU when well conditioned, min-norm lstsq when singular."""
    rng = np.random.default_rng(7)
    A = rng.standard_normal((30, 30))
    b = rng.standard_normal(30)
    sol = solvers.solve(solvers.LeastSquares(A, b), solver="closed-form")
    assert sol.info["method"].startswith("LU")
    np.testing.assert_allclose(sol.w, np.linalg.solve(A, b), rtol=1e-10, atol=1e-12)
    A[:, 3] = A[:, 5]  # exactly singular: the minimizers form a line; min-norm = pinv
    sol = solvers.solve(solvers.LeastSquares(A, b), solver="closed-form")
    assert sol.info["method"].startswith("lstsq")
    np.testing.assert_allclose(sol.w, np.linalg.pinv(A) @ b, rtol=1e-8, atol=1e-10)
