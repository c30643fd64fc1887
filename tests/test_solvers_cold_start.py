"""The compiled kernels of ``"cd"`` (solvers/_cd_jit.py) and their cold start.

The kernels are numba ``@njit(cache=True)`` functions. Checked here: the compiled code gives
bit for bit what the same functions' Python source gives when run by the interpreter (their
``py_func``, the independent route; and a whole solve under ``NUMBA_DISABLE_JIT=1``), the
active set keeps its factor and ends on the KKT conditions computed from ``A`` (on the Gram
and, in residual mode, on the columns of ``A``), bad shapes
and indices are refused before any array is touched, a process with an empty cache compiles
each kernel once and a later one loads them from numba's cache, and the stages call each
kernel with one set of argument types (one compiled version each).
(``import solvers`` importing no numba is tested in test_solvers_cd_stages.py.) No timing
is asserted: the seconds are in ``cvxlspi_bench.solve.cold_start``.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import types

import numpy as np
import pytest

from solvers import _cd_jit as J


def _python_kernels(module=J):
    """The kernels' Python source, run by the interpreter (numba's ``py_func``s re-bound so
    that they call each other in Python, not the compiled dispatchers)."""
    ns = dict(vars(module))
    for name, f in vars(module).items():
        f = getattr(f, "py_func", f)  # (with NUMBA_DISABLE_JIT numba leaves the functions as they are)
        if isinstance(f, types.FunctionType) and f.__module__ == module.__name__:
            ns[name] = types.FunctionType(f.__code__, ns, name)
    return ns


def _ro(a):
    """A read-only view, as the stages pass the Gram statistics (the kernels' one type)."""
    v = np.ascontiguousarray(a).view()
    v.flags.writeable = False
    return v


def _gram_problem(rng, n, p, data=False):
    A = rng.standard_normal((n, p))
    b = rng.standard_normal(n)
    G = A.T @ A
    stats = (_ro(G), _ro(A.T @ b), float(b @ b), _ro(np.diag(G)))
    return stats + (A, b) if data else stats


#: the arrays of the mode a kernel call does not read (as :meth:`solvers._cd_state.State.source`)
_NO_G, _NO_B = _ro(np.empty((0, 0))), _ro(np.empty(0))


def _source(G, A, b, residual):
    """``(G, At, b)`` of :func:`solvers._cd_jit.active_set_run`: the Gram, or (residual mode) the
    columns of ``A`` and ``b``."""
    return (_NO_G, _ro(A.T), _ro(b)) if residual else (G, _NO_G, _NO_B)


@pytest.mark.parametrize("sqrt_loss", [True, False])
@pytest.mark.parametrize("mu2", [0.0, 0.3])
def test_compiled_kernels_are_bit_identical_to_their_python_source(sqrt_loss, mu2):
    py = _python_kernels()
    rng = np.random.default_rng(0 if sqrt_loss else 1)
    n, p = 60, 25
    G, Atb, bb, diag = _gram_problem(rng, n, p)
    lam = rng.uniform(0.05, 0.6, p) * (np.sqrt(bb) if not sqrt_loss else 1.0)
    lam[3] = 0.0  # an unpenalized coordinate
    lam = _ro(lam)
    for ws in (np.arange(p, dtype=np.int64), np.sort(rng.choice(p, 11, replace=False)).astype(np.int64)):
        m = ws.size
        w0 = rng.standard_normal(p) * (rng.random(p) < 0.4)
        zeta0 = Atb - G @ w0
        eta0 = float(bb - 2 * w0 @ Atb + w0 @ G @ w0)
        w1, z1 = w0.copy(), zeta0.copy()
        sw1, eta1 = J.cd_epoch(G, Atb, bb, diag, lam, w1, z1, eta0, mu2, sqrt_loss, ws, m, 40, -1.0)
        w2, z2 = w0.copy(), zeta0.copy()
        sw2, eta2 = py["cd_epoch"](G, Atb, bb, diag, lam, w2, z2, eta0, mu2, sqrt_loss, ws, m, 40, -1.0)
        assert sw1 == sw2 == 40  # target < 0: all 40 sweeps, six Anderson steps tried
        assert eta1 == eta2 and np.array_equal(w1, w2) and np.array_equal(z1[ws], z2[ws])
        assert np.array_equal(z1, z2)  # off the working set ζ is left alone by both
        assert J.gram_gap(eta1, z1, w1, lam, mu2, sqrt_loss, ws, m) == py["gram_gap"](eta1, z1, w1, lam, mu2, sqrt_loss, ws, m)
    # the coordinate minimizer, edge cases included (β = 0, λ² ≥ β, exact fit, negative g)
    alpha = np.r_[rng.uniform(0, 5, 50), 1.0, 1.0, 9.0, 4.0]
    beta = np.r_[rng.uniform(0, 3, 50), 0.0, 0.25, 1.0, 2.0]
    g = np.r_[rng.standard_normal(50), 1.0, 0.1, 3.0, -1.5]
    lam = np.r_[rng.uniform(0, 1, 50), 0.5, 0.6, 0.5, 0.3]
    out1, out2 = np.empty(54), np.empty(54)
    J.cmin_sqrt_array(alpha, beta, g, lam, out1)
    py["cmin_sqrt_array"](alpha, beta, g, lam, out2)
    assert np.array_equal(out1, out2) and out1[50] == 0.0 and out1[52] == 3.0


#: positions of the face in the arguments of :func:`solvers._cd_jit.active_set_run`
W, S_, SGN, L_, BANNED, M, K_ADD = 8, 9, 10, 11, 12, 13, 16


def _active_set_inputs(rng, sqrt_loss, n=80, p=30, residual=False):
    """A warm start with wrong signs and a support to leave and to enter, as the stage gives it:
    the arguments of :func:`solvers._cd_jit.active_set_run` before ``budget`` (``residual``:
    ``G`` left out, the kernel reads the columns of ``A``)."""
    import scipy.linalg as sla

    G, Atb, bb, diag, A, b = _gram_problem(rng, n, p, data=True)
    lam = _ro(rng.uniform(0.02, 0.2, p) * (1.0 if sqrt_loss else np.sqrt(bb)))
    w = np.zeros(p)
    S = np.sort(rng.choice(p, 9, replace=False)).astype(np.int64)
    w[S] = rng.standard_normal(S.size)
    L = np.zeros((p, p))  # the factor's transpose, as the kernel keeps it
    L[:S.size, :S.size] = sla.cholesky(G[np.ix_(S, S)], lower=True)
    sgn = np.zeros(p)
    sgn[:S.size] = np.sign(w[S])
    S_full = np.zeros(p, dtype=np.int64)
    S_full[:S.size] = S
    zero_col = _ro(np.zeros(p, dtype=bool))
    return [*_source(G, A, b, residual), Atb, bb, diag, lam, zero_col, w, S_full, sgn, L, np.zeros(p, dtype=bool), S.size,
            False, 0, 4]


def _copy(args):
    return [a.copy() if isinstance(a, np.ndarray) and a.flags.writeable else a for a in args]


def _stage_inputs(problem, warm_start):
    """The arguments the active-set stage gives :func:`solvers._cd_jit.active_set_run` from
    ``warm_start`` (before ``budget``), built by the stage's own :class:`_Face`."""
    from solvers import _cd_active, _cd_stages

    st = _cd_stages.State(problem, warm_start, 1e-10, 1000)
    f = _cd_active._Face.start(st)
    return [*st.source(), st.Atb, st.bb, st.diag, st.lam, st.zero_col, f.w, f.S, f.sgn, f.L, f.banned, f.m, f.at_min,
            f.n_new, f.k_add]


def _unbounded_face(seed):
    """A sqrt-LASSO at λ = λmax/2 and its solution at λmax/20, on whose support and signs the
    restricted objective is unbounded below (ν² > 1)."""
    import solvers

    rng = np.random.default_rng(seed)
    A, b = rng.standard_normal((100, 60)), rng.standard_normal(100)
    lmax = float(np.max(np.abs(A.T @ b))) / float(np.linalg.norm(b))
    w0 = solvers.solve(solvers.SqrtLasso(A, b, lam=0.05 * lmax), "cd").w
    return solvers.SqrtLasso(A, b, lam=0.5 * lmax), w0


def _assert_same_run(args1, args2, out1, out2):
    """Two runs of the active set from the same inputs ended on the same bits."""
    code, m = out1[0], out1[1]
    assert code == out2[0] and tuple(out1[1:6]) == tuple(out2[1:6])
    assert np.array_equal(args1[W], args2[W])
    for a1, a2 in zip(args1[S_:SGN + 1], args2[S_:SGN + 1]):  # S, sgn
        assert np.array_equal(a1[:m], a2[:m])
    assert np.array_equal(np.tril(args1[L_][:m, :m]), np.tril(args2[L_][:m, :m]))
    assert np.array_equal(args1[BANNED], args2[BANNED])
    if code == 1:
        assert np.array_equal(out1[6], out2[6]) and out1[7] == out2[7]  # ζ and η of the last KKT check


@pytest.mark.parametrize("residual", [False, True])
@pytest.mark.parametrize("sqrt_loss", [True, False])
def test_compiled_active_set_is_bit_identical_to_its_python_source(sqrt_loss, residual):
    py = _python_kernels(J)
    for seed in range(3):
        for budget in (7, 400):  # stopped on the budget, and run to the KKT conditions
            args1 = _active_set_inputs(np.random.default_rng(seed), sqrt_loss, residual=residual)
            args2 = _copy(args1)
            out1 = J.active_set_run(*args1, budget, sqrt_loss, 4)
            out2 = py["active_set_run"](*args2, budget, sqrt_loss, 4)
            assert out1[0] == (0 if budget == 7 else 1) and out1[5] <= budget
            _assert_same_run(args1, args2, out1, out2)


@pytest.mark.parametrize("seed", [0, 1])
def test_compiled_active_set_leaves_an_unbounded_face_as_its_python_source_does(seed):
    """From a face on which the objective is unbounded below (the descent to the first zero
    crossing, then the KKT steps), compiled and interpreted runs end on the same bits."""
    py = _python_kernels(J)
    pr, w0 = _unbounded_face(seed)
    for budget in (1, 3, 400):
        args1 = _stage_inputs(pr, w0)
        args2 = _copy(args1)
        out1 = J.active_set_run(*args1, budget, True, 4)
        out2 = py["active_set_run"](*args2, budget, True, 4)
        assert out1[1] < args2[M] or budget > 1  # the first step drops coordinates
        _assert_same_run(args1, args2, out1, out2)
    assert out1[0] == 1


@pytest.mark.parametrize("residual", [False, True])
def test_compiled_active_set_keeps_its_factor_and_ends_on_the_kkt_conditions(residual):
    """After appends and Givens deletions, LLᵀ (= RᵀR) is G on the support, computed afresh from A;
    at the end no coordinate violates |ζᵢ| ≤ ρλᵢ, with ζ and ρ from A, and w is the exact
    minimum on its support and signs (the closed form solved with numpy)."""
    rng = np.random.default_rng(7)
    n, p = 80, 30
    args = _active_set_inputs(rng, True, n, p, residual=residual)
    A, b = _gram_problem(np.random.default_rng(7), n, p, data=True)[4:]  # the same draw
    w, S_full, sgn, L = args[W], args[S_], args[SGN], args[L_]
    mid = _copy(args)
    code, m, *_ = J.active_set_run(*mid, 3, True, 4)  # mid-way: the factor after a few updates
    assert code == 0
    Lm, Sm = np.tril(mid[L_][:m, :m]), mid[S_][:m]
    np.testing.assert_allclose(Lm @ Lm.T, A[:, Sm].T @ A[:, Sm], rtol=1e-12, atol=1e-10)
    code, m, *_, zeta, eta = J.active_set_run(*args, 400, True, 4)
    assert code == 1
    S = S_full[:m]
    assert set(np.flatnonzero(w)) == set(S) and np.array_equal(np.sign(w[S]), sgn[:m])
    Lm = np.tril(L[:m, :m])
    np.testing.assert_allclose(Lm @ Lm.T, A[:, S].T @ A[:, S], rtol=1e-12, atol=1e-10)
    lam = args[6]
    r = b - A @ w
    rho = np.linalg.norm(r)
    off = np.setdiff1d(np.arange(p), S)
    assert np.all(np.abs(A[:, off].T @ r) <= rho * lam[off] * (1 + 1e-8))
    # on its face, the gradient of ‖b − A_S x‖ + cᵀx vanishes: A_Sᵀr/‖r‖ = λ_S ⊙ s
    np.testing.assert_allclose(A[:, S].T @ r / rho, lam[S] * sgn[:m], rtol=1e-9, atol=1e-12)
    # the ζ and η of the last KKT check are Aᵀ(b − Aw) and ‖b − Aw‖² at the returned w (from A)
    np.testing.assert_allclose(zeta, A.T @ r, rtol=1e-10, atol=1e-10)
    assert eta == pytest.approx(r @ r, rel=1e-10)


def _drop_one_row_at_a_time(L, m, k, cs, sn):
    """The deletion of column ``k`` from ``L = Rᵀ`` row by row (the order before rows were grouped)."""
    for r in range(k, m - 1):
        src, dst = L[r + 1], L[r]
        dst[:k] = src[:k]
        carry = src[k]
        for j in range(k, r):
            b = src[j + 1]
            dst[j] = cs[j] * carry + sn[j] * b
            carry = cs[j] * b - sn[j] * carry
        b = src[r + 1]
        rr = math.sqrt(carry * carry + b * b)
        cs[r], sn[r] = (carry / rr, b / rr) if rr > 0.0 else (1.0, 0.0)
        dst[r] = rr


@pytest.mark.parametrize("m", [2, 5, 9, 14])
def test_a_deletion_rotates_grouped_rows_to_the_same_bits_and_keeps_the_factor(m):
    """The kernel's deletion (four rows at a time) gives the row-by-row result to the bit, and
    LLᵀ is G of the remaining columns (computed afresh from A)."""
    py = _python_kernels(J)
    rng = np.random.default_rng(m)
    p = 16
    A = rng.standard_normal((40, m))
    for k in range(m):
        L = np.zeros((p, p))
        L[:m, :m] = np.linalg.cholesky(A.T @ A)
        L_ref, cs_ref, sn_ref = L.copy(), np.zeros(p), np.zeros(p)
        _drop_one_row_at_a_time(L_ref, m, k, cs_ref, sn_ref)
        S, sgn, in_s = np.arange(p), np.ones(p), np.ones(p, dtype=np.int64)
        cs, sn = np.zeros(p), np.zeros(p)
        assert py["_drop"](L, np.ones(p), np.ones(p), S, sgn, in_s, m, k, cs, sn) == m - 1
        assert np.array_equal(np.tril(L[:m - 1, :m - 1]), np.tril(L_ref[:m - 1, :m - 1]))
        assert np.array_equal(cs[k:m - 1], cs_ref[k:m - 1]) and np.array_equal(sn[k:m - 1], sn_ref[k:m - 1])
        keep = np.delete(np.arange(m), k)
        Lm = np.tril(L[:m - 1, :m - 1])
        np.testing.assert_allclose(Lm @ Lm.T, A[:, keep].T @ A[:, keep], rtol=1e-12, atol=1e-10)
        assert np.array_equal(S[:m - 1], keep) and in_s[k] == 0


@pytest.mark.parametrize("drop", [[0], [7], [11], [0, 5, 11], [2, 3]])
def test_deleted_columns_leave_the_factor_of_the_rest_whatever_their_scaling(drop):
    """Columns with norms over 10 orders (RBF features far from the data under SPICE weights):
    after the kernel's deletions, LLᵀ is the Gram of the remaining columns computed from A, to
    1e-12 once the columns are normalized (the accuracy of the factor is scale-free)."""
    py = _python_kernels(J)
    rng = np.random.default_rng(4)
    A = rng.standard_normal((100, 12)) * 10.0 ** rng.uniform(-10, 0, 12)
    p, m = 12, 12
    L = np.linalg.cholesky(A.T @ A)
    S, sgn, in_s, cs, sn = np.arange(p), np.ones(p), np.ones(p, dtype=np.int64), np.zeros(p), np.zeros(p)
    for k in sorted(drop, reverse=True):
        m = py["_drop"](L, np.ones(p), np.ones(p), S, sgn, in_s, m, k, cs, sn)
    keep = np.delete(np.arange(p), drop)
    assert m == keep.size and np.array_equal(S[:m], keep)
    G = A[:, keep].T @ A[:, keep]
    d = 1.0 / np.sqrt(np.diag(G))
    Lm = np.tril(L[:m, :m])
    np.testing.assert_allclose(d[:, None] * (Lm @ Lm.T) * d, d[:, None] * G * d, atol=1e-12)


@pytest.mark.parametrize("residual", [False, True])
@pytest.mark.parametrize("sqrt_loss", [True, False])
def test_the_arc_objective_equals_the_objective_formed_from_the_point(sqrt_loss, residual):
    """The O(m + |Z|²) objective of a point of the projected arc, from ``G_SS w`` and the face
    minimum's ``G_SS x = A_Sᵀb − f·c``, against ``bᵀb − 2A_Sᵀb·v + vᵀG_SS v`` formed from ``v``
    itself, with none, one, three and half of the coordinates zeroed (fails if a term of the
    expansion or the corrections ``e`` on ``Z`` is wrong), from the Gram or from the columns."""
    py = _python_kernels(J)
    rng = np.random.default_rng(7)
    n, p = 70, 24
    G, Atb, bb, _, A, b = _gram_problem(rng, n, p, data=True)
    G_, At, _ = _source(G, A, b, residual)
    rbuf = np.full(At.shape[1], np.nan)
    lam = rng.uniform(0.05, 0.3, p)
    m = 11
    S = rng.choice(p, m, replace=False).astype(np.int64)
    sgn = np.sign(rng.standard_normal(m))
    sgn[2] = 0.0  # an unpenalized coordinate
    w = np.zeros(p)
    w[S] = sgn * rng.uniform(0.1, 1.0, m)
    w[S[2]] = 0.4
    f = 0.37 if sqrt_loss else 0.5
    c = lam[S] * sgn
    G_SS = G[np.ix_(S, S)]
    x = np.linalg.solve(G_SS, Atb[S] - f * c)
    gw = G_SS @ w[S]
    zc, zi = np.empty(p), np.empty(p, dtype=np.int64)
    d = x - w[S]
    quad0 = (w[S] @ gw, d @ gw, d @ (Atb[S] - f * c - gw))
    for s in (1.0, 0.5, 0.25, 0.03):
        for zeros in ([], [0], [1, 4, 7], list(range(0, m, 2))):
            v = w[S] + s * (x - w[S])
            v[zeros] = 0.0
            eta = bb - 2.0 * Atb[S] @ v + v @ G_SS @ v
            want = (np.sqrt(eta) if sqrt_loss else eta) + c @ v
            got = py["_arc_objective"](G_, At, residual, rbuf, S, m, w, x, v, s, f, gw, quad0, Atb, lam, sgn, bb,
                                       sqrt_loss, zc, zi)
            assert got == pytest.approx(want, rel=1e-12, abs=0.0)


@pytest.mark.parametrize("residual", [False, True])
@pytest.mark.parametrize("sqrt_loss", [True, False])
def test_the_active_set_keeps_g_equal_to_the_gram_times_w_along_its_steps(sqrt_loss, residual):
    """``gw[:m]``, which the projected arc reads, equals ``G_SS w_S`` computed afresh after every
    step that leaves a face to solve (cut steps, set-aside steps, KKT checks that add): fails if
    an update along a cut step, a shift at a deletion or the reset from ζ is wrong."""
    py = _python_kernels(J)
    made = []  # the kernel's work arrays, as it allocates them (in the interpreter)

    def empty(shape, dtype=np.float64):
        a = np.full(shape, np.nan) if np.dtype(dtype) == np.float64 else np.empty(shape, dtype)
        made.append(a)
        return a

    py["np"] = types.SimpleNamespace(empty=empty, zeros=np.zeros, int64=np.int64, bool_=np.bool_)
    checked = 0
    for seed in range(3):
        G = _gram_problem(np.random.default_rng(seed), 80, 30)[0]
        for budget in range(1, 40):
            args = _active_set_inputs(np.random.default_rng(seed), sqrt_loss, residual=residual)
            made.clear()
            code, m, at_min, *_ = py["active_set_run"](*args, budget, sqrt_loss, 4)
            if code != 0 or at_min:
                continue  # at a face's minimum g is not needed (the next step recomputes ζ)
            gw = made[5]  # x, y, yu, yv, zeta, gw: the order of the kernel's allocations
            w, S = args[W], args[S_][:m]
            np.testing.assert_allclose(gw[:m], G[np.ix_(S, S)] @ w[S], rtol=1e-9, atol=1e-12 * np.abs(G).max())
            checked += 1
    assert checked >= 20


def test_kernels_refuse_shapes_and_indices_they_cannot_trust():
    """The kernels index their arrays without bounds checks: a wrong shape, an index off
    0..p−1, a repeated support index or an invalid face is refused before anything is touched."""
    args = _active_set_inputs(np.random.default_rng(1), True)
    p = args[W].size
    w0 = args[W].copy()
    for i, bad in ((M, p + 1), (M, -1), (K_ADD, 0)):  # m > p; m < 0; k_add < 1
        with pytest.raises(ValueError, match="m must be between|k_add and add0"):
            J.active_set_run(*args[:i], bad, *args[i + 1:], 10, True, 4)
    with pytest.raises(ValueError, match="add0 must be >= 1"):
        J.active_set_run(*args, 10, True, 0)
    dup = _copy(args)
    dup[S_][1] = dup[S_][0]  # a repeated support index
    with pytest.raises(ValueError, match="distinct coordinates"):
        J.active_set_run(*dup, 10, True, 4)
    out = _copy(args)
    out[S_][0] = p  # out of range
    with pytest.raises(ValueError, match="coordinates 0..p-1"):
        J.active_set_run(*out, 10, True, 4)
    with pytest.raises(ValueError, match="L must be c × c"):
        J.active_set_run(*args[:L_], np.zeros((p, p - 1)), *args[L_ + 1:], 10, True, 4)
    with pytest.raises(ValueError, match="m must be at most the size of L"):
        J.active_set_run(*args[:L_], np.zeros((5, 5)), *args[L_ + 1:], 10, True, 4)
    with pytest.raises(ValueError, match="G must be the p × p Gram matrix"):
        J.active_set_run(_ro(np.eye(p + 1)), *args[1:], 10, True, 4)
    res = _active_set_inputs(np.random.default_rng(1), True, residual=True)  # no G: At and b are read
    with pytest.raises(ValueError, match="At must be the p × n transpose of A"):
        J.active_set_run(res[0], res[1][:-1], *res[2:], 10, True, 4)
    with pytest.raises(ValueError, match="b must have n entries"):
        J.active_set_run(*res[:2], res[2][:-1], *res[3:], 10, True, 4)
    assert np.array_equal(args[W], w0) and np.array_equal(res[W], w0)  # refused calls touched nothing
    rng = np.random.default_rng(2)
    G, Atb, bb, diag = _gram_problem(rng, 20, 8)
    lam, w, zeta, ws = _ro(np.full(8, 0.1)), np.zeros(8), Atb.copy(), np.arange(8)
    epoch = dict(G=G, Atb=Atb, bb=bb, diag=diag, lam=lam, w=w, zeta=zeta, eta=bb, mu2=0.0, sqrt_loss=True, ws=ws, m=8,
                 max_sweeps=3, target=0.0)
    with pytest.raises(ValueError, match="G must be the p × p Gram matrix"):
        J.cd_epoch(**{**epoch, "G": _ro(np.eye(9))})
    with pytest.raises(ValueError, match="zeta must have the size of w"):
        J.cd_epoch(**{**epoch, "zeta": np.zeros(9)})
    with pytest.raises(ValueError, match="coordinates 0..p-1"):
        J.cd_epoch(**{**epoch, "ws": np.r_[ws[:-1], 8]})
    with pytest.raises(ValueError, match="m must be between"):
        J.cd_epoch(**{**epoch, "m": 9})
    assert np.array_equal(w, np.zeros(8)) and np.array_equal(zeta, Atb)  # refused calls touched nothing
    sw, eta = J.cd_epoch(**epoch)  # and the same call with good arrays runs
    assert sw >= 1 and 0.0 <= eta <= bb
    empty = np.empty(0, dtype=np.int64)  # an empty working set: no coordinate, the loss alone
    assert J.gram_gap(eta, zeta, w, lam, 0.0, True, empty, 0) == J.gram_gap(eta, zeta, w, lam, 0.0, True, ws, 0)


def test_an_array_whose_buffer_was_swapped_is_written_at_its_new_address():
    """``ndarray.__setstate__`` moves a living array's buffer (and frees the old one): the
    kernels must write the new buffer, never an address remembered from an earlier call."""
    p = 4

    def call(w):
        return J.cd_epoch(_ro(np.eye(p)), _ro(np.ones(p)), 4.0, _ro(np.ones(p)), _ro(np.full(p, 0.1)), w, np.ones(p), 4.0,
                          0.0, False, np.arange(p), p, 1, 0.0)

    expected = np.zeros(p)
    call(expected)
    w = np.zeros(p)
    call(w)
    before = w.ctypes.data
    n = 1 << 20
    w.__setstate__((1, (n,), np.dtype(float), False, np.zeros(n).tobytes()))  # the old buffer is freed
    others = [np.full(p, 7.0) for _ in range(50)]  # and may now be one of these
    w.__setstate__((1, (p,), np.dtype(float), False, np.zeros(p).tobytes()))
    assert w.ctypes.data != before
    call(w)
    assert np.array_equal(w, expected) and all(np.array_equal(o, np.full(p, 7.0)) for o in others)


_CHILD = """\
import json, sys, warnings, numpy as np, solvers
from solvers import _cd_jit as J
rng = np.random.default_rng(3); A = rng.standard_normal((90, 30)); b = rng.standard_normal(90)
with warnings.catch_warnings():
    warnings.simplefilter('ignore')
    auto = solvers.solve(solvers.WeightedSqrtLasso(A, b), 'cd')
    plain = solvers.solve(solvers.WeightedSqrtLasso(A, b), 'cd', strategy='plain')
used = {n: f for n, f in vars(J).items() if n in J.__all__ and hasattr(f, 'stats')}
print(json.dumps(dict(w=auto.w.tobytes().hex() + plain.w.tobytes().hex(), jit=bool(used),
                      hits={n: sum(f.stats.cache_hits.values()) for n, f in used.items()},
                      misses={n: sum(f.stats.cache_misses.values()) for n, f in used.items()})))
"""


def _child(env):
    res = subprocess.run([sys.executable, "-c", _CHILD], env=env, capture_output=True, text=True, check=True)
    return json.loads(res.stdout.splitlines()[-1])


def test_an_empty_cache_compiles_once_and_a_later_process_loads_the_kernels(tmp_path):
    """A fresh process with an empty numba cache compiles the kernels a solve needs (cache
    misses), a later one loads them (hits, no miss); both solve to the same bits, and so does
    the kernels' Python source under ``NUMBA_DISABLE_JIT=1``."""
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_DISABLE_JIT"}  # (compiled, whatever this process runs)
    env["NUMBA_CACHE_DIR"] = str(tmp_path)
    first, later = _child(env), _child(env)
    assert first["jit"] and first["misses"]["active_set_run"] == 1 and first["misses"]["cd_epoch"] == 1
    assert not any(first["hits"].values())
    assert not any(later["misses"].values()) and later["hits"]["active_set_run"] == later["hits"]["cd_epoch"] == 1
    assert later["w"] == first["w"]
    assert list(tmp_path.rglob("*.nbi")) and list(tmp_path.rglob("*.nbc"))  # numba's own cache files
    python = _child({**env, "NUMBA_DISABLE_JIT": "1"})
    assert not python["jit"] and python["w"] == first["w"]


_ONE_TYPE_CHILD = """\
import json, warnings, numpy as np, solvers
from solvers import _cd_jit as J
from solvers.cd import coordinate_minimizer
rng = np.random.default_rng(5)
with warnings.catch_warnings():
    warnings.simplefilter('ignore')
    for n, p in ((60, 20), (20, 60), (30, 90)):  # tall, wide, and p > 2n (no Gram: residual mode)
        A = rng.standard_normal((n, p)); b = rng.standard_normal(n)
        lmax = float(np.max(np.abs(A.T @ b)))
        for pr in (solvers.WeightedSqrtLasso(A, b), solvers.Lasso(A, b, lam=0.1 * lmax),
                   solvers.SqrtLasso(A, b, lam=0.1 * lmax / float(np.linalg.norm(b))),
                   solvers.WeightedSqrtLasso(A, A @ (rng.standard_normal(p) * (rng.random(p) < 0.2)))):
            _ = pr.gram if n > 25 else None  # with and without the Gram cached
            for strategy in ('auto', 'plain'):
                w = solvers.solve(pr, 'cd', strategy=strategy).w
                solvers.solve(pr, 'cd', strategy=strategy, warm_start=w + 0.01, max_iter=50)
    solvers.solve_path(solvers.Lasso(A, b, lam=1.0), np.geomspace(lmax, 0.01 * lmax, 5), 'cd')
coordinate_minimizer(5, 2, 3, 0.5); coordinate_minimizer(np.ones(3), 2.0, np.arange(3.0), 0.5)
print(json.dumps({n: len(f.signatures) for n, f in vars(J).items() if n in J.__all__ and hasattr(f, 'signatures')}))
"""


def test_the_stages_call_each_kernel_with_one_set_of_types():
    """Numba compiles a function again for every new combination of argument types: across the
    kinds, strategies, warm starts, residual mode, a path and the coordinate minimizer, each
    kernel is called with one (a fresh process, so that this file's own calls do not count)."""
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_DISABLE_JIT"}
    res = subprocess.run([sys.executable, "-c", _ONE_TYPE_CHILD], env=env, capture_output=True, text=True, check=True)
    counts = json.loads(res.stdout.splitlines()[-1])
    assert counts == dict.fromkeys(("active_set_run", "cd_epoch", "gram_gap", "cmin_sqrt_array"), 1)


def test_bench_cold_start_measures_a_fresh_cache_and_later_processes():
    from cvxlspi_bench.solve import cold_start

    res = cold_start(repeat=1, strategies=("plain",))  # (one strategy: a compile from an empty cache each)
    for key in ("baseline_numpy_scipy_import_s", "plain_fresh_s", "plain_cached_s"):
        assert res[key] > 0.0, key
    cols = ("numpy_scipy_import_s", "solvers_import_s", "numba_import_s", "solve_s")
    for key, q in res["parts"].items():
        assert sum(q[c] for c in cols) == pytest.approx(res[f"{key}_s"], rel=1e-9), key  # the parts add up
        assert q["compile_s"] < q["solve_s"] and q["cpu_s"] > 0.0
        assert q["kernels"] == ["cd_epoch", "gram_gap"], key  # plain CD needs these two
    fresh, cached = res["parts"]["plain_fresh"], res["parts"]["plain_cached"]
    assert fresh["compiled"] and not fresh["loaded"] and fresh["compile_s"] > 0.0  # an empty cache: compiled
    assert cached["loaded"] and not cached["compiled"] and cached["compile_s"] == 0.0  # later: loaded from the cache


def test_the_cd_modules_import_each_other_without_a_cycle():
    """The modules of ``"cd"`` form a layered graph (every import counted, those inside
    functions included): ``cd`` → ``_cd_stages`` → the active set, the support finish and the
    state → ``_cd_jit``, which imports nothing from the package (numba's cache keys a kernel by
    its file: its helpers stay beside it)."""
    import ast
    import pathlib

    import solvers

    root = pathlib.Path(solvers.__file__).parent
    names = ("cd", "_cd_stages", "_cd_active", "_cd_support", "_cd_state", "_cd_jit")
    graph = {}
    for name in names:
        tree = ast.parse((root / f"{name}.py").read_text())
        deps = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.level == 1:
                deps |= {node.module} if node.module else {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("solvers"):
                deps.add((node.module.split(".") + [""])[1])
        graph[name] = {d for d in deps if d in names}
    assert graph == {
        "cd": {"_cd_stages", "_cd_jit"},
        "_cd_stages": {"_cd_active", "_cd_state", "_cd_support"},
        "_cd_active": {"_cd_state", "_cd_support"},
        "_cd_support": {"_cd_state"},
        "_cd_state": {"_cd_jit"},
        "_cd_jit": set(),
    }
    # the graph is acyclic: each module imports only modules later in ``names``
    assert all(names.index(d) > names.index(n) for n, ds in graph.items() for d in ds)
    assert not (root / "_cd_kernels.py").exists()  # the loader is gone
    assert not (root / "_cd_jit_active.py").exists()  # every kernel in one file
