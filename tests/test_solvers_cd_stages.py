"""Invariants of the stages of ``"cd"`` (solvers/_cd_stages.py and the modules it draws on:
_cd_state.py, _cd_support.py, _cd_active.py, with the compiled steps of _cd_jit.py),
the composite ``"cd+clarabel"``, and the cold start (``import solvers`` compiles nothing).

Expected values come from independent routes: :func:`solvers.certificate` on ``A`` for the
Gram gap, cvxpy + Clarabel at tight tolerance (called directly) for optima, and a fresh
interpreter for the import test.
"""

from __future__ import annotations

import subprocess
import sys
import warnings

import cvxpy as cp
import numpy as np
import pytest

import solvers
from solvers import _cd_active as active
from solvers import _cd_stages as stages
from solvers import _cd_support as support
from solvers.cd import PLAN
from solvers.testing import reference_solution


def _problem(kind, n=60, p=20, seed=0, in_range=False, lam=0.05):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, p)) * np.logspace(-1, 1, p)
    b = A @ rng.standard_normal(p) if in_range else rng.standard_normal(n)
    if kind == "lasso":
        return solvers.Lasso(A, b, lam=lam * float(np.max(np.abs(2 * A.T @ b))))
    if kind == "sqrt-lasso":
        return solvers.SqrtLasso(A, b, lam=lam * float(np.max(np.abs(A.T @ b))) / float(np.linalg.norm(b)))
    return solvers.WeightedSqrtLasso(A, b)


KINDS = ["lasso", "sqrt-lasso", "wsqrt-lasso"]


# -- the one Gram gap ----------------------------------------------------------------------
@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("compiled", [False, None, True])  # numpy, the loop in Python, numba
def test_gram_gap_equals_the_certificate_at_random_points(kind, compiled):
    pr = _problem(kind, seed=1)
    gap_fn = stages.gram_gap
    if compiled is not False:
        from solvers import _cd_jit

        gap_fn = _cd_jit.gram_gap if compiled else getattr(_cd_jit.gram_gap, "py_func", _cd_jit.gram_gap)
    st = stages.State(pr, None, 1e-10, 100)
    rng = np.random.default_rng(2)
    idx = np.arange(pr.p)
    for _ in range(5):
        w = rng.standard_normal(pr.p) * (rng.random(pr.p) < 0.5)
        zeta, eta = st.zeta_eta(w)
        gap, F = gap_fn(eta, zeta, w, st.lam, 0.0, st.sqrt, idx, pr.p)
        assert F == pytest.approx(pr.objective(w), rel=1e-10)
        assert gap == pytest.approx(solvers.certificate(pr, w), rel=1e-8, abs=1e-10 * F)


def test_gram_gap_is_zero_at_the_optimum_and_positive_elsewhere():
    pr = _problem("wsqrt-lasso", seed=3)
    sol = solvers.solve(pr, "cd")
    st = stages.State(pr, None, 1e-10, 100)
    zeta, eta = st.zeta_eta(sol.w)
    gap, F = stages.gram_gap(eta, zeta, sol.w, st.lam, 0.0, True, np.arange(pr.p), pr.p)
    assert gap <= 1e-9 * F
    zeta, eta = st.zeta_eta(np.zeros(pr.p))
    assert stages.gram_gap(eta, zeta, np.zeros(pr.p), st.lam, 0.0, True, np.arange(pr.p), pr.p)[0] > 1e-3


# -- each stage on its own -------------------------------------------------------------------
@pytest.mark.parametrize("kind", KINDS)
def test_active_set_alone_is_exact_sparse_and_within_budget(kind):
    pr = _problem(kind, n=80, p=30, seed=4)
    st = stages.State(pr, None, 1e-10, 10_000)
    assert stages.active_set(st, 500)
    F, w, _, gap, stage = st.best
    assert stage == "active-set" and gap <= 1e-10 * F
    assert F == pytest.approx(reference_solution(pr).objective, rel=1e-8)
    assert 0 < st.steps <= 500
    # exact zeros off the support, and KKT holds there
    r = pr.residual(w)
    off = w == 0
    rho = np.linalg.norm(r) if pr.sqrt_loss else 0.5
    assert np.all(np.abs(pr.A[:, off].T @ r) <= rho * pr.weights[off] * (1 + 1e-7))


@pytest.mark.parametrize("kind", KINDS)
def test_residual_mode_ends_where_the_gram_does(kind):
    """p > 2n without a cached Gram: the active set runs on the columns of ``A`` (no Gram is
    formed) and ends as it does on the Gram of the same problem (same steps, support and
    signs, objective to 1e-12), at the reference optimum."""
    pr, same = _problem(kind, n=30, p=90, seed=15, lam=0.1), _problem(kind, n=30, p=90, seed=15, lam=0.1)
    _ = same.gram
    st, st_gram = stages.State(pr, None, 1e-10, 10_000), stages.State(same, None, 1e-10, 10_000)
    assert st.residual_mode and not st_gram.residual_mode
    assert stages.active_set(st, 1000) and stages.active_set(st_gram, 1000)
    assert "gram" not in pr.__dict__ and st._G is None
    assert st.steps == st_gram.steps
    np.testing.assert_array_equal(np.sign(st.best[1]), np.sign(st_gram.best[1]))
    assert st.best[0] == pytest.approx(st_gram.best[0], rel=1e-12)
    assert st.best[0] == pytest.approx(reference_solution(pr).objective, rel=1e-8)


def _badly_scaled(seed, n=300, p=60):
    """Columns well conditioned once normalized, with norms over 10 orders (RBF features
    far from the data look like this under SPICE weights)."""
    rng = np.random.default_rng(seed)
    return rng.standard_normal((n, p)) * 10.0 ** rng.uniform(-10, 0, p), rng.standard_normal(n)


def test_support_factor_is_invariant_to_column_scaling():
    A, _ = _badly_scaled(0)
    G = A.T @ A
    R = support._factor(G)  # a test on R_kk / max R_jj rejects this Gram for its scaling alone
    assert R is not None
    d = 1.0 / np.sqrt(np.diag(G))
    np.testing.assert_allclose(d[:, None] * (R.T @ R) * d, d[:, None] * G * d, atol=1e-12)
    # a column (numerically) in the span of the others is still singular
    B = np.column_stack([A, A[:, :3] @ np.array([1.0, -2.0, 0.5])])
    assert support._factor(B.T @ B) is None


def test_appended_columns_factor_the_gram_and_skip_dependent_ones():
    A, b = _badly_scaled(3, n=200, p=30)
    # column 30 is in the span of the support {0, 1, 2}; column 32 repeats column 31
    A = np.column_stack([A, A[:, :3] @ np.array([1.0, -2.0, 0.5]), A[:, 10] + A[:, 11], A[:, 10] + A[:, 11]])
    st = stages.State(solvers.WeightedSqrtLasso(A, b), None, 1e-10, 100)
    S = np.array([0, 1, 2])
    R = support._factor(st.block(S, S))
    J = np.array([5, 30, 31, 32, 7])
    R2, ok = support._append(st, R, S, J)
    assert ok.tolist() == [True, False, True, False, True]
    T = np.concatenate([S, J[ok]])
    G = A[:, T].T @ A[:, T]  # the Gram of the accepted columns, from A
    d = 1.0 / np.sqrt(np.diag(G))
    np.testing.assert_allclose(d[:, None] * (R2.T @ R2) * d, d[:, None] * G * d, atol=1e-12)
    assert np.allclose(np.tril(R2, -1), 0.0)
    # from an empty support
    R3, ok3 = support._append(st, np.zeros((0, 0), order="F"), np.zeros(0, dtype=np.intp), np.array([31, 32, 4]))
    assert ok3.tolist() == [True, False, True] and R3.shape == (2, 2)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_warm_active_set_certifies_badly_scaled_columns(seed):
    A, b = _badly_scaled(seed)
    w0 = solvers.solve(solvers.WeightedSqrtLasso(A, b), "cd").w
    pr = solvers.WeightedSqrtLasso(A, b + 0.05 * np.random.default_rng(seed + 10).standard_normal(b.size))
    sol = solvers.solve(pr, "cd", warm_start=w0, max_iter=200)
    # the warm start's support is factored, not rejected: the active set finishes in a few steps
    assert sol.status == "optimal" and sol.info["stage"] == "active-set"
    assert sol.info["steps"]["active-set"] <= 10
    assert sol.objective == pytest.approx(reference_solution(pr).objective, rel=1e-8)


def _unbounded_warm_start(seed):
    """A sqrt-LASSO at λ = λmax/2 warm-started from its solution at λmax/20: on that
    support and signs the restricted objective is unbounded below (ν² > 1)."""
    rng = np.random.default_rng(seed)
    A, b = rng.standard_normal((100, 60)), rng.standard_normal(100)
    lmax = float(np.max(np.abs(A.T @ b))) / float(np.linalg.norm(b))
    w0 = solvers.solve(solvers.SqrtLasso(A, b, lam=0.05 * lmax), "cd").w
    return solvers.SqrtLasso(A, b, lam=0.5 * lmax), w0


def _one_step(st, face):
    """One compiled active-set step from ``face`` (in place): the new ``w``."""
    run = active.run_steps(st, face, 1)
    assert run.steps == 1 and run.code == active.BUDGET
    return face.w


@pytest.mark.parametrize("seed", [0, 1])
def test_active_set_leaves_an_unbounded_warm_face(seed):
    pr, w0 = _unbounded_warm_start(seed)
    st = stages.State(pr, w0, 1e-10, 10_000)
    S = np.flatnonzero(w0)
    c = st.lam[S] * np.sign(w0[S])
    R = support._factor(st.block(S, S))
    assert support._restricted(st, R, S, c, why=True)[1] == "unbounded"
    # one descent step: the objective decreases and the crossing coordinates are exact zeros
    face = active._Face.start(st)
    assert face.m == S.size and not face.at_min
    w = _one_step(st, face)
    drop = w[S] == 0
    assert np.any(drop) and face.m == S.size - np.count_nonzero(drop)
    assert set(face.support) == set(S[~drop]) and np.all(np.sign(w[S[~drop]]) == np.sign(w0[S[~drop]]))
    assert pr.objective(w) < pr.objective(w0)
    Lm = np.tril(face.L[:face.m, :face.m])  # the factor of the face left, from A
    AS = pr.A[:, face.support]
    np.testing.assert_allclose(Lm @ Lm.T, AS.T @ AS, rtol=1e-10, atol=1e-10)
    # the stage alone then certifies (it used to stop at once and leave the solve to CD)
    st = stages.State(pr, w0, 1e-10, 10_000)
    assert stages.active_set(st, 200)
    assert st.best[0] == pytest.approx(reference_solution(pr).objective, rel=1e-8)


@pytest.mark.parametrize("kind", KINDS)
def test_warm_start_with_wrong_signs_drops_them_together(kind):
    # every sign of the warm start is wrong: the step to the face's minimum crosses zero on
    # most coordinates at once; cut at the first crossing it drops one coordinate per step
    pr = _problem(kind, n=400, p=80, seed=5, lam=0.01)
    w_star = solvers.solve(pr, "cd").w
    S = np.flatnonzero(w_star)
    assert S.size >= 20
    st = stages.State(pr, -w_star, 1e-10, 10_000)
    assert stages.active_set(st, 10_000)
    assert st.best[0] == pytest.approx(reference_solution(pr).objective, rel=1e-8)
    # cut at every crossing: 29–64 steps here (at least one per coordinate); measured 7–14
    assert st.steps < S.size / 2


def _wrong_sign_face(n, p):
    """A weighted sqrt-LASSO, its optimum's support ``S`` and a state at ``−w*`` (every sign
    wrong) with the factor of ``G_SS``."""
    pr = _problem("wsqrt-lasso", n=n, p=p, seed=5, lam=0.01)
    w_star = solvers.solve(pr, "cd").w
    S = np.flatnonzero(w_star)
    st = stages.State(pr, -w_star, 1e-10, 10_000)
    return pr, w_star, S, st, support._factor(st.block(S, S))


def _objective_on(pr, S, z):
    """The objective on ``A`` (an independent route from the Gram's) of ``z`` on support ``S``."""
    full = np.zeros(pr.p)
    full[S] = z
    return pr.objective(full)


def test_projected_step_descends_at_least_as_far_as_the_cut_step():
    pr, w_star, S, st, R = _wrong_sign_face(200, 60)
    wS, sgn = -w_star[S], -np.sign(w_star[S])
    c = st.lam[S] * sgn
    x = support._restricted(st, R, S, c)
    pen = np.ones(S.size, dtype=bool)
    y, crossed = support._truncate(wS, x, pen)  # the cut step, in numpy
    assert crossed and np.count_nonzero(y == 0) == 1
    face = active._Face.start(st)
    assert np.array_equal(face.support, S)
    v = _one_step(st, face)[S]  # the kernel's step: the projected arc
    assert np.all(v * sgn >= 0)  # in the closed orthant of the face: the penalty is c·v
    assert np.count_nonzero(v == 0) > 1 and _objective_on(pr, S, v) <= _objective_on(pr, S, y) * (1 + 1e-12)
    assert _objective_on(pr, S, y) < _objective_on(pr, S, wS)


def test_a_single_crossing_takes_the_cut_step():
    """When one sign alone would flip (the optimum's signs with one of them reversed), the
    kernel's step is the cut step, computed in numpy: one new zero, the rest on the segment."""
    pr, w_star, S, st, R = _wrong_sign_face(200, 60)
    pen = np.ones(S.size, dtype=bool)
    checked = 0
    for j in range(S.size):
        wS = w_star[S].copy()
        wS[j] = -wS[j]
        sgn = np.sign(wS)
        x = support._restricted(st, R, S, st.lam[S] * sgn)
        if np.count_nonzero(x * sgn <= 0) != 1:
            continue
        y, crossed = support._truncate(wS, x, pen)
        w0 = np.zeros(pr.p)
        w0[S] = wS
        st_j = stages.State(pr, w0, 1e-10, 10_000)
        v = _one_step(st_j, active._Face.start(st_j))[S]
        assert crossed and np.count_nonzero(v == 0) == 1 and np.array_equal(v == 0, y == 0)
        np.testing.assert_allclose(v, y, rtol=1e-8, atol=1e-12 * np.abs(wS).max())
        checked += 1
    assert checked >= 3


def test_projected_step_keeps_a_joining_coordinate():
    # a coordinate that joins the face (w_j = 0, the sign of its violation) and moves the
    # right way is not a sign change: the projection keeps it
    pr, w_star, S, st, R = _wrong_sign_face(400, 80)
    pen = np.ones(S.size, dtype=bool)
    checked = 0
    for j in range(S.size):
        wS, sgn = -w_star[S], -np.sign(w_star[S])
        wS[j], sgn[j] = 0.0, -sgn[j]
        x = support._restricted(st, R, S, st.lam[S] * sgn)
        if x[j] * sgn[j] <= 0:
            continue
        y, crossed = support._truncate(wS, x, pen)
        face = active._Face.start(st)  # the face of −w*, with coordinate j joining
        face.w[S[j]], face.sgn[j] = 0.0, sgn[j]
        v = _one_step(st, face)[S]
        arc = not np.allclose(v, y, rtol=1e-8, atol=0.0)  # (else the cut step)
        if crossed and arc:
            assert v[j] * sgn[j] > 0
            checked += 1
    assert checked >= 5


@pytest.mark.parametrize("kind", KINDS)
def test_kernel_cd_alone_decreases_and_is_exact(kind):
    pr = _problem(kind, n=80, p=30, seed=5)
    st = stages.State(pr, None, 1e-10, 10_000)
    F0 = pr.objective(st.w)
    assert stages.kernel_cd(st, 5000)
    F, w, _, gap, stage = st.best
    assert stage in ("cd", "support") and F < F0 and gap <= 1e-10 * F
    assert F == pytest.approx(reference_solution(pr).objective, rel=1e-8)


def test_budgets_are_respected_and_reported():
    pr = _problem("sqrt-lasso", n=100, p=40, seed=6)
    for budget in (1, 3, 7):
        st = stages.State(pr, None, 1e-10, 10_000)
        stages.active_set(st, budget)
        assert st.steps <= budget
        st = stages.State(pr, None, 1e-10, 10_000)
        stages.kernel_cd(st, budget)
        assert st.steps <= budget + 200  # one kernel epoch may finish its inner sweeps


@pytest.mark.parametrize("kind", ["sqrt-lasso", "wsqrt-lasso"])
def test_basis_pursuit_finds_the_zero_residual_optimum(kind):
    pr = _problem(kind, n=20, p=50, seed=7, in_range=True, lam=0.01)
    if kind == "wsqrt-lasso":  # b = A·(sparse w): the SPICE optimum interpolates
        rng = np.random.default_rng(7)
        A = rng.standard_normal((30, 50))
        pr = solvers.WeightedSqrtLasso(A, A @ (rng.standard_normal(50) * (rng.random(50) < 0.2)))
    st = stages.State(pr, None, 1e-10, 100)
    st.interpolates = True
    certified = stages.basis_pursuit(st, 1)
    w = st.w if certified else st.bp_point
    assert st.steps == 1 and st.history[0]["stage"] == "basis-pursuit"
    assert np.linalg.norm(pr.residual(w)) <= 1e-9 * np.linalg.norm(pr.b)
    assert pr.objective(w) == pytest.approx(reference_solution(pr).objective, rel=1e-8)
    assert np.count_nonzero(w) <= pr.n  # a vertex: exact zeros
    if certified:  # the LP's marginals (or the shorter dual on the support) have norm <= 1
        assert st.best[3] <= 1e-10 * st.best[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sol = solvers.solve(pr, "cd")
    assert sol.objective == pytest.approx(pr.objective(w), rel=1e-9)
    if kind == "sqrt-lasso":
        assert sol.status == "optimal"
    else:  # at this interpolating SPICE optimum no dual point found (Clarabel's included) reaches 1e-10
        assert sol.status == "optimal" or sol.gap > 1e-10 * sol.objective


def test_basis_pursuit_is_not_tried_when_a_tall_system_cannot_interpolate(monkeypatch):
    import scipy.optimize

    pr = _problem("sqrt-lasso", n=300, p=40, seed=8, lam=1e-4)  # b ∉ range(A)
    st = stages.State(pr, None, 1e-10, 100)
    st.stalled = True
    monkeypatch.setattr(scipy.optimize, "linprog", lambda *a, **k: pytest.fail("the LP was tried"))
    assert not stages.basis_pursuit(st, 1)
    assert "b is not in range(A)" in st.history[-1]["skipped"]
    # b ∈ range(A) (to round-off): the LP runs
    monkeypatch.undo()
    pr = _problem("sqrt-lasso", n=300, p=40, seed=8, lam=1e-4, in_range=True)
    st = stages.State(pr, None, 1e-10, 100)
    st.stalled = True
    assert stages.basis_pursuit(st, 1)  # certified by the LP
    assert st.history[0]["stage"] == "basis-pursuit" and st.history[0]["status"] == 0


def test_basis_pursuit_is_not_tried_when_a_rank_deficient_square_system_cannot_interpolate(monkeypatch):
    """LSPI's square systems are often rank-deficient: with b off range(A) the LP is skipped too."""
    import scipy.optimize

    rng = np.random.default_rng(5)
    A = rng.standard_normal((40, 30)) @ rng.standard_normal((30, 40))  # 40 × 40 of rank 30
    b = rng.standard_normal(40)
    st = stages.State(solvers.SqrtLasso(A, b, lam=1e-4), None, 1e-10, 100)
    st.stalled = True
    monkeypatch.setattr(scipy.optimize, "linprog", lambda *a, **k: pytest.fail("the LP was tried"))
    assert not stages.basis_pursuit(st, 1)
    assert "b is not in range(A)" in st.history[-1]["skipped"]
    monkeypatch.undo()
    st = stages.State(solvers.SqrtLasso(A, A @ rng.standard_normal(40), lam=1e-4), None, 1e-10, 100)
    st.stalled = True
    stages.basis_pursuit(st, 1)
    assert st.history[0]["stage"] == "basis-pursuit" and "skipped" not in st.history[0]  # in range: the LP runs


def test_basis_pursuit_only_runs_when_it_applies():
    pr = _problem("lasso", n=20, p=50, seed=8, in_range=True)
    st = stages.State(pr, None, 1e-10, 100)
    st.interpolates = True
    assert not stages.basis_pursuit(st, 1) and st.steps == 0  # squared loss: never interpolates
    pr = _problem("sqrt-lasso", n=20, p=50, seed=8, in_range=True)
    st = stages.State(pr, None, 1e-10, 100)
    assert not stages.basis_pursuit(st, 1) and st.steps == 0  # no sign of a zero residual yet


def test_smoothing_alone_certifies_an_interpolating_optimum():
    pr = _problem("wsqrt-lasso", n=25, p=60, seed=9, in_range=True)
    st = stages.State(pr, None, 1e-10, 10_000)
    ok = stages.smoothing(st, 5000)
    F, w, _, gap, stage = st.best
    assert ok and stage == "smoothing"
    assert F == pytest.approx(reference_solution(pr).objective, rel=1e-7)


# -- the driver ------------------------------------------------------------------------------
def test_plan_is_declared_and_info_reports_the_stage():
    names = [name for name, _, _ in PLAN]
    assert names[0] == "active-set" and "cd" in names and "basis-pursuit" in names and "smoothing" in names
    for kind in KINDS:
        sol = solvers.solve(_problem(kind, seed=10), "cd")
        assert sol.status == "optimal"
        assert sol.info["stage"] in set(names) | {"support", "start"}
        assert sum(sol.info["steps"].values()) == sol.iterations
        assert sol.info["tol"] == 1e-10


@pytest.mark.parametrize("kind", KINDS)
def test_max_iter_one_is_honest(kind):
    pr = _problem(kind, n=35, p=5, seed=11)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sol = solvers.solve(pr, "cd", max_iter=1)
    assert sol.iterations <= 1
    assert np.all(np.isfinite(sol.w)) and np.isfinite(sol.objective)
    assert sol.status in ("optimal", "max_iter")
    if sol.status == "optimal":
        assert sol.gap <= 1e-10 * sol.objective


def test_cd_never_imports_its_reference_or_a_conic_solver():
    code = (
        "import sys, numpy as np, solvers\n"
        "rng = np.random.default_rng(0)\n"
        "for n, p, r in ((60, 20, False), (20, 60, True)):\n"
        "    A = rng.standard_normal((n, p)); b = A @ rng.standard_normal(p) if r else rng.standard_normal(n)\n"
        "    for pr in (solvers.WeightedSqrtLasso(A, b), solvers.Lasso(A, b, lam=0.5), solvers.SqrtLasso(A, b, lam=0.05)):\n"
        "        assert solvers.solve(pr, 'cd').status == 'optimal'\n"
        "bad = [m for m in ('solvers.reference', 'cvxpy', 'clarabel') if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_import_solvers_imports_no_numba_and_compiles_nothing():
    code = (
        "import sys, solvers, solvers.cd, solvers.path\n"
        "solvers.get_solver('cd')\n"
        "bad = [m for m in ('numba', 'llvmlite', 'solvers._cd_jit', 'cvxpy', 'osqp') if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


# -- the composite solver ----------------------------------------------------------------------
def test_composite_reports_cd_when_cd_certifies():
    pr = _problem("wsqrt-lasso", seed=12)
    sol = solvers.solve(pr, "cd+clarabel")
    assert sol.status == "optimal" and sol.solver == "cd+clarabel"
    assert sol.info["composite"] == ["cd"] and sol.info["stage"] in {n for n, _, _ in PLAN} | {"support"}


def test_composite_hands_over_to_clarabel_when_cd_cannot_certify():
    pr = _problem("sqrt-lasso", n=120, p=40, seed=13)
    sol = solvers.solve(pr, "cd+clarabel", max_iter=1)
    assert sol.info["composite"] == ["cd", "clarabel", "cd"]
    assert sol.info["stage"] == "clarabel+cd"
    assert sol.status == "optimal"
    assert sol.objective == pytest.approx(reference_solution(pr).objective, rel=1e-8)
    assert np.count_nonzero(sol.w) < pr.p  # exact zeros after the interior point


def test_interior_point_free_exact_zeros_in_every_regime():
    rng = np.random.default_rng(14)
    for n, p, in_range in ((30, 50, False), (30, 50, True), (80, 20, False)):
        A = rng.standard_normal((n, p))
        b = A @ (rng.standard_normal(p) * (rng.random(p) < 0.2)) if in_range else rng.standard_normal(n)
        sol = solvers.solve(solvers.WeightedSqrtLasso(A, b), "cd")
        assert sol.status == "optimal"
        small = (sol.w != 0) & (np.abs(sol.w) < 1e-9 * np.abs(sol.w).max())
        assert not np.any(small), sol.w[small]


def test_cvxpy_reference_is_available():  # the tests above call cvxpy directly
    assert "CLARABEL" in cp.installed_solvers()


@pytest.mark.parametrize("kind", KINDS)
def test_active_set_starts_from_a_singular_warm_support(kind):
    """A warm start on linearly dependent columns (a repeated column, rank-deficient LSPI
    systems): the face starts on the independent ones and still reaches the reference optimum."""
    rng = np.random.default_rng(11)
    A = rng.standard_normal((60, 20))
    A[:, 7] = A[:, 3]  # a repeated column
    b = rng.standard_normal(60)
    pr = {"lasso": solvers.Lasso(A, b, lam=2.0), "sqrt-lasso": solvers.SqrtLasso(A, b, lam=0.05),
          "wsqrt-lasso": solvers.WeightedSqrtLasso(A, b)}[kind]
    w0 = np.zeros(20)
    w0[[3, 7, 12]] = [0.5, 0.5, -0.2]
    st = stages.State(pr, w0, 1e-10, 1000)
    f = active._Face.start(st)
    assert list(f.support) == [3, 12] and f.w[7] == 0.0 and f.m == 2
    L = np.tril(f.L[:2, :2])
    np.testing.assert_allclose(L @ L.T, A[:, [3, 12]].T @ A[:, [3, 12]], rtol=1e-12)
    assert stages.active_set(st, 1000)
    ref = reference_solution(pr)
    assert st.best[0] == pytest.approx(ref.objective, rel=1e-9)
