"""The loss × penalty model: values, conjugates, the one duality gap, exact transforms, one vocabulary of kinds."""

import numpy as np
import pytest

import solvers
from solvers import testing
from solvers._model import L1Penalty, NoPenalty, NormLoss, RidgePenalty, SquaredLoss
from solvers._problems import _ModelProblem

RNG = np.random.default_rng(5)
A = RNG.standard_normal((12, 4))
B = RNG.standard_normal(12)


def test_public_classes_are_named_pairs_of_the_model():
    pairs = {
        solvers.LeastSquares(A, B): (SquaredLoss, NoPenalty),
        solvers.Ridge(A, B, lam=0.5): (SquaredLoss, RidgePenalty),
        solvers.Lasso(A, B, lam=0.5): (SquaredLoss, L1Penalty),
        solvers.SqrtLasso(A, B, lam=0.5): (NormLoss, L1Penalty),
        solvers.WeightedSqrtLasso(A, B): (NormLoss, L1Penalty),
    }
    for p, (loss, pen) in pairs.items():
        assert type(p.loss) is loss and type(p.penalty) is pen
        assert p.kind in solvers.KINDS and solvers.Kind(p.kind).value == p.kind
    assert solvers.KINDS == ("least-squares", "ridge", "lasso", "sqrt-lasso", "wsqrt-lasso")
    assert testing.KINDS is solvers.KINDS
    # solvers declare their kinds from the same vocabulary
    for name in solvers.available_solvers():
        assert set(solvers.get_solver(name).kinds) <= set(solvers.KINDS), name


def test_values_by_hand():
    w = np.array([1.0, -2.0, 0.0, 0.5])
    r = B - A @ w
    assert solvers.SqrtLasso(A, B, lam=0.3).objective(w) == pytest.approx(np.sqrt(r @ r) + 0.3 * 3.5, rel=1e-14)
    assert solvers.Ridge(A, B, lam=0.3).objective(w) == pytest.approx(r @ r + 0.3 * 5.25, rel=1e-14)
    assert solvers.Lasso(A, B, lam=0.3).penalty(w) == pytest.approx(1.05, rel=1e-14)


def test_conjugates_by_fenchel_young():
    """L(r) + L*(u) ≥ uᵀr and R(w) + R*(z) ≥ zᵀw, with equality at u = ∇L(r), z ∈ ∂R(w)."""
    r = RNG.standard_normal(12)
    sq, nm = SquaredLoss(), NormLoss()
    u = sq.gradient(r)
    assert sq.value(r) + sq.conjugate(u) == pytest.approx(u @ r, rel=1e-13)
    u = nm.gradient(r)
    assert nm.value(r) + nm.conjugate(u) == pytest.approx(u @ r, rel=1e-13)
    w = np.array([1.0, -2.0, 0.5, 3.0])
    rho = np.array([0.1, 0.2, 0.3, 0.4])
    pen = RidgePenalty(4, rho)
    z = 2 * rho * w
    assert pen.value(w) + pen.conjugate(z) == pytest.approx(z @ w, rel=1e-13)
    for _ in range(20):
        z = RNG.standard_normal(4)
        assert pen.value(w) + pen.conjugate(z) >= z @ w - 1e-12


def test_one_gap_equals_the_closed_forms():
    """The model's gap against the textbook duals of each kind, written out independently here."""
    w = RNG.standard_normal(4)
    r = B - A @ w
    lam = 0.7
    # lasso: θ = 2r·min(1, λ/‖2Aᵀr‖∞), D = bᵀθ − ‖θ‖²/4
    th = 2 * r * min(1.0, lam / np.max(np.abs(2 * A.T @ r)))
    gap = r @ r + lam * np.abs(w).sum() - (B @ th - th @ th / 4)
    assert solvers.certificate(solvers.Lasso(A, B, lam=lam), w) == pytest.approx(gap, rel=1e-12)
    # sqrt-lasso: u = r / max(‖r‖, ‖Aᵀr‖∞/λ), D = bᵀu
    u = r / max(np.linalg.norm(r), np.max(np.abs(A.T @ r)) / lam)
    gap = np.linalg.norm(r) + lam * np.abs(w).sum() - B @ u
    assert solvers.certificate(solvers.SqrtLasso(A, B, lam=lam), w) == pytest.approx(gap, rel=1e-12)
    # ridge: θ = 2r, D = bᵀθ − ‖θ‖²/4 − ‖Aᵀθ‖²/(4λ)
    th = 2 * r
    gap = r @ r + lam * w @ w - (B @ th - th @ th / 4 - (A.T @ th) @ (A.T @ th) / (4 * lam))
    assert solvers.certificate(solvers.Ridge(A, B, lam=lam), w) == pytest.approx(gap, rel=1e-12)
    # least squares: the excess objective over the least-squares optimum (independent route: lstsq)
    r_star = B - A @ np.linalg.lstsq(A, B, rcond=None)[0]
    assert solvers.certificate(solvers.LeastSquares(A, B), w) == pytest.approx(r @ r - r_star @ r_star, rel=1e-12)


@pytest.mark.parametrize("make", [
    lambda A, b: solvers.Ridge(A, b, lam=0.4),
    lambda A, b: solvers.Lasso(A, b, lam=0.9),
    lambda A, b: solvers.SqrtLasso(A, b, lam=0.2),
    lambda A, b: solvers.WeightedSqrtLasso(A, b),
])
def test_transformed_penalty_is_exact(make):
    """w = β·diag(d)·v: P(w) = β^k·P'(v) and the gap scales the same way (powers of two: no rounding)."""
    p = make(A, B)
    d = 2.0 ** RNG.integers(-20, 20, 4).astype(float)
    beta = 2.0**7
    k = p.loss.degree
    q = _ModelProblem(A * d, B / beta, p.loss, p.penalty.transformed(d, beta, k))
    v = RNG.standard_normal(4)
    w = beta * d * v
    assert p.objective(w) == pytest.approx(beta**k * q.objective(v), rel=1e-14)
    assert solvers.certificate(p, w) == pytest.approx(beta**k * solvers.certificate(q, v), rel=1e-9)


def test_support_dual_certifies_a_zero_residual_optimum():
    """b = A w₀ and small λ: the optimum interpolates; the residual-based dual is u = 0 and certifies
    nothing, the support dual (exact at the optimum) certifies it."""
    rng = np.random.default_rng(1)
    X = rng.standard_normal((6, 12))
    b = X[:, :3] @ np.array([1.0, -1.0, 2.0])
    p = solvers.SqrtLasso(X, b, lam=1e-3)
    sol = solvers.solve(p, "clarabel")
    assert np.linalg.norm(p.residual(sol.w)) <= 1e-9 * np.linalg.norm(b)
    loose = solvers.certificate(p, sol.w)
    tight = solvers.certificate(p, sol.w, dual=sol.info["dual"], refine=True)
    assert tight <= 1e-9 * sol.objective < loose
