"""Cold start of ``"cd"``'s compiled kernels (solvers/_cd_kernels.py, solvers/_cd_jit.py).

The kernels are compiled by numba once and their machine code is stored; later processes
load it without numba. Checked here: that code gives bit for bit what the kernels' Python
source gives when run by the interpreter (the independent route), the ctypes prototypes
match numba's C signatures, bad arrays are refused before any pointer reaches the C code,
a second process loads the stored code without importing numba and solves identically, and
so does the Python source under ``NUMBA_DISABLE_JIT=1``.
(``import solvers`` importing no numba is tested in test_solvers_cd_stages.py.) No timing
is asserted: the seconds are in ``solvers.bench.cold_start``.
"""

from __future__ import annotations

import ctypes
import json
import math
import os
import subprocess
import sys
import types
import warnings

import numpy as np
import pytest

from solvers import _cd_kernels as K


def _python_kernels():
    """The kernels' Python source, run by the interpreter (numba's ``py_func``s re-bound so
    that they call each other in Python, not the compiled dispatchers)."""
    from solvers import _cd_jit as J

    ns = dict(vars(J))
    for name in ("_cmin_sqrt", "_sweep", "_anderson", "cd_epoch", "gram_gap", "cmin_sqrt_array", "_dot_from", "_forward",
                 "_backward", "_row_tail", "_drop", "_join", "_gd", "_arc_objective", "_face_gw", "_remove_at",
                 "_sign", "active_set_run"):
        f = getattr(J, name).py_func
        ns[name] = types.FunctionType(f.__code__, ns, name)
    return ns


def _gram_problem(rng, n, p):
    A = rng.standard_normal((n, p))
    b = rng.standard_normal(n)
    G = A.T @ A
    return G, A.T @ b, float(b @ b), np.ascontiguousarray(np.diag(G))


@pytest.mark.parametrize("sqrt_loss", [True, False])
@pytest.mark.parametrize("mu2", [0.0, 0.3])
def test_compiled_kernels_are_bit_identical_to_their_python_source(sqrt_loss, mu2):
    py = _python_kernels()
    rng = np.random.default_rng(0 if sqrt_loss else 1)
    n, p = 60, 25
    G, Atb, bb, diag = _gram_problem(rng, n, p)
    lam = rng.uniform(0.05, 0.6, p) * (np.sqrt(bb) if not sqrt_loss else 1.0)
    lam[3] = 0.0  # an unpenalized coordinate
    for ws in (np.arange(p, dtype=np.int64), np.sort(rng.choice(p, 11, replace=False)).astype(np.int64)):
        m = ws.size
        w0 = rng.standard_normal(p) * (rng.random(p) < 0.4)
        zeta0 = Atb - G @ w0
        eta0 = float(bb - 2 * w0 @ Atb + w0 @ G @ w0)
        w1, z1 = w0.copy(), zeta0.copy()
        sw1, eta1 = K.cd_epoch(G, Atb, bb, diag, lam, w1, z1, eta0, mu2, sqrt_loss, ws, m, 40, -1.0)
        w2, z2 = w0.copy(), zeta0.copy()
        work = [np.empty((K.ANDERSON_K + 1, m)), np.empty(p), np.empty(m), np.empty((K.ANDERSON_K,) * 2), np.empty(K.ANDERSON_K)]
        sw2, eta2 = py["cd_epoch"](G, Atb, bb, diag, lam, w2, z2, eta0, mu2, sqrt_loss, ws, m, 40, -1.0, *work)
        assert sw1 == sw2 == 40  # target < 0: all 40 sweeps, six Anderson steps tried
        assert eta1 == eta2 and np.array_equal(w1, w2) and np.array_equal(z1[ws], z2[ws])
        assert np.array_equal(z1, z2)  # off the working set ζ is left alone by both
        assert K.gram_gap(eta1, z1, w1, lam, mu2, sqrt_loss, ws, m) == py["gram_gap"](eta1, z1, w1, lam, mu2, sqrt_loss, ws, m)
    # the coordinate minimizer, edge cases included (β = 0, λ² ≥ β, exact fit, negative g)
    alpha = np.r_[rng.uniform(0, 5, 50), 1.0, 1.0, 9.0, 4.0]
    beta = np.r_[rng.uniform(0, 3, 50), 0.0, 0.25, 1.0, 2.0]
    g = np.r_[rng.standard_normal(50), 1.0, 0.1, 3.0, -1.5]
    lam = np.r_[rng.uniform(0, 1, 50), 0.5, 0.6, 0.5, 0.3]
    out1, out2 = np.empty(54), np.empty(54)
    K.cmin_sqrt_array(alpha, beta, g, lam, out1)
    py["cmin_sqrt_array"](alpha, beta, g, lam, out2)
    assert np.array_equal(out1, out2) and out1[50] == 0.0 and out1[52] == 3.0


def _active_set_inputs(rng, sqrt_loss, n=80, p=30):
    """A warm start with wrong signs and a support to leave and to enter, as the stage gives it."""
    import scipy.linalg as sla

    G, Atb, bb, diag = _gram_problem(rng, n, p)
    lam = rng.uniform(0.02, 0.2, p) * (1.0 if sqrt_loss else np.sqrt(bb))
    w = np.zeros(p)
    S = np.sort(rng.choice(p, 9, replace=False)).astype(np.int64)
    w[S] = rng.standard_normal(S.size)
    L = np.zeros((p, p))  # the factor's transpose, as the kernel keeps it
    L[:S.size, :S.size] = sla.cholesky(G[np.ix_(S, S)], lower=True)
    sgn = np.zeros(p)
    sgn[:S.size] = np.sign(w[S])
    state = np.array([S.size, 0, 0, 4, 0], dtype=np.int64)
    S_full = np.zeros(p, dtype=np.int64)
    S_full[:S.size] = S
    zero_col = np.zeros(p, dtype=np.int64)
    return [G, Atb, bb, diag, lam, zero_col, w, S_full, sgn, L, zero_col.copy(), np.zeros(p, dtype=np.int64), state]


@pytest.mark.parametrize("sqrt_loss", [True, False])
def test_compiled_active_set_is_bit_identical_to_its_python_source(sqrt_loss):
    py = _python_kernels()
    for seed in range(3):
        for budget in (7, 400):  # stopped on the budget, and run to the KKT conditions
            args1 = _active_set_inputs(np.random.default_rng(seed), sqrt_loss)
            args2 = [a.copy() if isinstance(a, np.ndarray) else a for a in args1]
            p = args1[6].size
            code1 = K.active_set(*args1, budget, sqrt_loss, 4)
            code2 = py["active_set_run"](*args2, budget, sqrt_loss, 4, *(np.empty(p) for _ in range(9)), np.empty(64),
                                        np.empty(64, dtype=np.int64), np.empty(p, dtype=np.int64))
            assert code1 == code2 == (0 if budget == 7 else 1)
            m = int(args1[12][0])
            assert np.array_equal(args1[12], args2[12]) and args1[12][4] == (7 if budget == 7 else args1[12][4])
            for a1, a2 in zip(args1[6:9], args2[6:9]):  # w, S, sgn
                assert np.array_equal(a1[:m] if a1 is not args1[6] else a1, a2[:m] if a2 is not args2[6] else a2)
            assert np.array_equal(np.tril(args1[9][:m, :m]), np.tril(args2[9][:m, :m]))


def test_compiled_active_set_keeps_its_factor_and_ends_on_the_kkt_conditions():
    """After appends and Givens deletions, LLᵀ (= RᵀR) is G on the support, computed afresh from A;
    at the end no coordinate violates |ζᵢ| ≤ ρλᵢ, with ζ and ρ from A, and w is the exact
    minimum on its support and signs (the closed form solved with numpy)."""
    rng = np.random.default_rng(7)
    n, p = 80, 30
    A, b = rng.standard_normal((n, p)), rng.standard_normal(n)
    G, Atb, bb = A.T @ A, A.T @ b, float(b @ b)
    args = _active_set_inputs(np.random.default_rng(7), True, n, p)
    args[:4] = G, Atb, bb, np.ascontiguousarray(np.diag(G))
    w, S_full, sgn, L, state = args[6], args[7], args[8], args[9], args[12]
    mid = [a.copy() if isinstance(a, np.ndarray) else a for a in args]
    assert K.active_set(*mid, 3, True, 4) == 0  # mid-way: the factor after a few updates
    m = int(mid[12][0])
    Lm, Sm = np.tril(mid[9][:m, :m]), mid[7][:m]
    np.testing.assert_allclose(Lm @ Lm.T, A[:, Sm].T @ A[:, Sm], rtol=1e-12, atol=1e-10)
    assert K.active_set(*args, 400, True, 4) == 1
    m = int(state[0])
    S = S_full[:m]
    assert set(np.flatnonzero(w)) == set(S) and np.array_equal(np.sign(w[S]), sgn[:m])
    Lm = np.tril(L[:m, :m])
    np.testing.assert_allclose(Lm @ Lm.T, A[:, S].T @ A[:, S], rtol=1e-12, atol=1e-10)
    lam = args[4]
    r = b - A @ w
    rho = np.linalg.norm(r)
    off = np.setdiff1d(np.arange(p), S)
    assert np.all(np.abs(A[:, off].T @ r) <= rho * lam[off] * (1 + 1e-8))
    # on its face, the gradient of ‖b − A_S x‖ + cᵀx vanishes: A_Sᵀr/‖r‖ = λ_S ⊙ s
    np.testing.assert_allclose(A[:, S].T @ r / rho, lam[S] * sgn[:m], rtol=1e-9, atol=1e-12)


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
    py = _python_kernels()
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


@pytest.mark.parametrize("sqrt_loss", [True, False])
def test_the_arc_objective_equals_the_objective_formed_from_the_point(sqrt_loss):
    """The O(m + |Z|²) objective of a point of the projected arc, from ``G_SS w`` and the face
    minimum's ``G_SS x = A_Sᵀb − f·c``, against ``bᵀb − 2A_Sᵀb·v + vᵀG_SS v`` formed from ``v``
    itself, with none, one, three and half of the coordinates zeroed (fails if a term of the
    expansion or the corrections ``e`` on ``Z`` is wrong)."""
    py = _python_kernels()
    rng = np.random.default_rng(7)
    n, p = 70, 24
    G, Atb, bb, _ = _gram_problem(rng, n, p)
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
            got = py["_arc_objective"](G, S, m, w, x, v, s, f, gw, quad0, Atb, lam, sgn, bb, sqrt_loss, zc, zi)
            assert got == pytest.approx(want, rel=1e-12, abs=0.0)


@pytest.mark.parametrize("sqrt_loss", [True, False])
def test_the_active_set_keeps_g_equal_to_the_gram_times_w_along_its_steps(sqrt_loss):
    """``gw[:m]``, which the projected arc reads, equals ``G_SS w_S`` computed afresh after every
    step that leaves a face to solve (cut steps, set-aside steps, KKT checks that add): fails if
    an update along a cut step, a shift at a deletion or the reset from ζ is wrong."""
    py = _python_kernels()
    checked = 0
    for seed in range(3):
        for budget in range(1, 40):
            args = _active_set_inputs(np.random.default_rng(seed), sqrt_loss)
            p = args[6].size
            work = [np.full(p, np.nan) for _ in range(9)]
            code = py["active_set_run"](*args, budget, sqrt_loss, 4, *work, np.empty(64), np.empty(64, dtype=np.int64),
                                        np.empty(p, dtype=np.int64))
            m, at_min = int(args[12][0]), int(args[12][1])
            if code != 0 or at_min:
                continue  # at a face's minimum g is not needed (the next step recomputes ζ)
            G, w, S = args[0], args[6], args[7][:m]
            np.testing.assert_allclose(work[5][:m], G[np.ix_(S, S)] @ w[S], rtol=1e-9, atol=1e-12 * np.abs(G).max())
            checked += 1
    assert checked >= 20


@pytest.mark.parametrize("compiled", [True, False])
def test_active_set_hands_back_the_zeta_of_its_last_kkt_check(compiled, monkeypatch):
    """``zeta_out`` is ``Aᵀ(b − Aw)`` at the returned ``w`` (computed from A) when the steps end on
    the KKT conditions, compiled or in the kernel's Python source; untouched otherwise."""
    if not compiled:  # the wrapper's path without numba (NUMBA_DISABLE_JIT), on the kernel's Python source
        monkeypatch.setattr(K, "_functions", {**K.load(), "active_set": None})
        monkeypatch.setattr(K, "_python", lambda: types.SimpleNamespace(active_set_run=_python_kernels()["active_set_run"]))
    rng = np.random.default_rng(11)
    n, p = 80, 30
    A, b = rng.standard_normal((n, p)), rng.standard_normal(n)
    args = _active_set_inputs(np.random.default_rng(11), True, n, p)
    args[:4] = A.T @ A, A.T @ b, float(b @ b), np.ascontiguousarray(np.einsum("ij,ij->j", A, A))
    mid = [a.copy() if isinstance(a, np.ndarray) else a for a in args]
    zeta = np.full(p, np.nan)
    assert K.active_set(*mid, 2, True, 4, zeta) == 0
    assert np.all(np.isnan(zeta))
    assert K.active_set(*args, 400, True, 4, zeta) == 1
    np.testing.assert_allclose(zeta, A.T @ (b - A @ args[6]), rtol=1e-10, atol=1e-10)


def test_compiled_active_set_refuses_a_state_it_cannot_trust():
    args = _active_set_inputs(np.random.default_rng(1), True)
    p = args[6].size
    w0 = args[6].copy()
    for state in ([p + 1, 0, 0, 4, 0], [3, 0, 0, 0, 0]):  # m > p; k_add < 1
        bad = [*args[:12], np.array(state, dtype=np.int64)]
        with pytest.raises(ValueError, match=r"state must be \[m, at_min, n_new, k_add, steps\]"):
            K.active_set(*bad, 10, True, 4)
    with pytest.raises(ValueError, match="add0 >= 1"):
        K.active_set(*args, 10, True, 0)
    dup = [*args]
    dup[7] = args[7].copy()
    dup[7][1] = dup[7][0]  # a repeated support index
    with pytest.raises(ValueError, match="distinct indices"):
        K.active_set(*dup, 10, True, 4)
    out = [*args]
    out[7] = args[7].copy()
    out[7][0] = p  # out of range
    with pytest.raises(ValueError, match="distinct indices"):
        K.active_set(*out, 10, True, 4)
    with pytest.raises(TypeError, match="S must be a C-contiguous int64"):
        K.active_set(*args[:7], args[7].astype(np.int32), *args[8:], 10, True, 4)
    assert np.array_equal(args[6], w0)  # refused calls touched nothing


def test_ctypes_prototypes_match_numba_c_signatures():
    from numba import types as nt

    from solvers import _cd_jit as J

    def kind(t):  # numba type -> what ctypes must pass
        if t is None or t == nt.void:
            return None
        if isinstance(t, nt.CPointer):
            return "pointer"
        return {nt.int64: ctypes.c_int64, nt.float64: ctypes.c_double}[t]

    def ckind(t):  # ctypes type -> the same
        return "pointer" if t is ctypes.c_void_p or (isinstance(t, type) and issubclass(t, ctypes._Pointer)) else t

    sigs = dict(cd_epoch=J.CD_EPOCH_SIG, gram_gap=J.GRAM_GAP_SIG, cmin_sqrt_array=J.CMIN_SQRT_ARRAY_SIG,
                active_set=J.ACTIVE_SET_SIG)
    assert set(sigs) == set(K.C_SIGNATURES)
    for name, sig in sigs.items():
        res, args = K.C_SIGNATURES[name]
        assert kind(sig.return_type) == ckind(res), name
        assert tuple(kind(a) for a in sig.args) == tuple(ckind(a) for a in args), name


def test_kernels_refuse_arrays_the_c_code_cannot_take():
    rng = np.random.default_rng(2)
    p = 8
    G, Atb, bb, diag = _gram_problem(rng, 20, p)
    lam, w, zeta, ws = np.full(p, 0.1), np.zeros(p), Atb.copy(), np.arange(p)
    args = dict(G=G, Atb=Atb, bb=bb, diag=diag, lam=lam, w=w, zeta=zeta, eta=bb, mu2=0.0, sqrt_loss=True, ws=ws, m=p,
                max_sweeps=3, target=0.0)
    with pytest.raises(TypeError, match="lam must be a C-contiguous float64"):
        K.cd_epoch(**{**args, "lam": lam.astype(np.float32)})
    with pytest.raises(TypeError, match="G must be a C-contiguous"):
        K.cd_epoch(**{**args, "G": np.asfortranarray(G + np.triu(G, 1))})
    for bad in (G.ravel(), G.reshape(p // 2, 2 * p)):  # p² entries, not p × p
        with pytest.raises(ValueError, match=r"G must be the p × p Gram matrix \(p = 8\), got shape"):
            K.cd_epoch(**{**args, "G": bad})
    with pytest.raises(TypeError, match="zeta must be"):
        K.cd_epoch(**{**args, "zeta": zeta[:-1]})
    ro = w.copy()
    ro.flags.writeable = False
    with pytest.raises(ValueError, match="w must be writable"):
        K.cd_epoch(**{**args, "w": ro})
    with pytest.raises(ValueError, match=r"ws\[:8\] must index 0..7"):
        K.cd_epoch(**{**args, "ws": np.r_[ws[:-1], p]})
    with pytest.raises(ValueError, match=r"idx\[:9\] needs 9 entries, got 8"):
        K.gram_gap(bb, zeta, w, lam, 0.0, True, ws, p + 1)
    with pytest.raises(ValueError, match=r"idx\[:3\] must index 0..7"):
        K.gram_gap(bb, zeta, w, lam, 0.0, True, np.array([0, -1, 2]), 3)
    with pytest.raises(TypeError, match="ws must be a C-contiguous int64 array"):
        K.cd_epoch(**{**args, "ws": ws.astype(np.int32)})
    assert np.array_equal(w, np.zeros(p)) and np.array_equal(zeta, Atb)  # refused calls touched nothing
    sw, eta = K.cd_epoch(**args)  # and the same call with good arrays runs
    assert sw >= 1 and 0.0 <= eta <= bb


def test_a_damaged_store_is_never_linked():
    import llvmlite.binding as llb

    K.load()
    assert K.stats["source"] in ("disk", "compiled")  # "numba" only if the object could not be built
    with open(K.stats["path"], "rb") as fh:
        blob = fh.read()
    header, _, obj = blob.partition(b"\n")
    assert set(json.loads(header)["symbols"]) == set(K.C_SIGNATURES)
    flipped = obj[:-1] + bytes([obj[-1] ^ 1])
    for bad in (b"", b"not json\n\x7fELF", blob[: len(blob) // 2], header + b"\n" + flipped):
        with pytest.raises((ValueError, KeyError)):
            K._link(llb, K._target_machine(llb), bad)


_CHILD = (
    "import json, sys, warnings, numpy as np, solvers\n"
    "from solvers import _cd_kernels as K\n"
    "{patch}\n"
    "rng = np.random.default_rng(3); A = rng.standard_normal((90, 30)); b = rng.standard_normal(90)\n"
    "with warnings.catch_warnings(record=True) as caught:\n"
    "    warnings.simplefilter('always')\n"
    "    s = solvers.solve(solvers.WeightedSqrtLasso(A, b), 'cd', strategy='plain')\n"
    "print(json.dumps(dict(source=K.stats['source'], stored=K.stats.get('stored'), numba='numba' in sys.modules,\n"
    "                      removed=K.stats.get('removed'), w=s.w.tobytes().hex(), objective=s.objective,\n"
    "                      warnings=[(str(c.message), c.filename) for c in caught if 'cd kernels' in str(c.message)])))\n"
)


def _child(env, patch=""):
    res = subprocess.run([sys.executable, "-c", _CHILD.format(patch=patch)], env=env, capture_output=True, text=True,
                         check=True)
    return json.loads(res.stdout.splitlines()[-1])


def _reference_w():
    """The children's problem solved in this process (by whichever route loaded the kernels here)."""
    import solvers

    rng = np.random.default_rng(3)
    A, b = rng.standard_normal((90, 30)), rng.standard_normal(90)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the ConvergenceWarning of 'plain' CD on this problem
        return solvers.solve(solvers.WeightedSqrtLasso(A, b), "cd", strategy="plain").w.tobytes().hex()


def test_a_later_process_loads_the_stored_kernels_without_numba(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    first, later = _child(env), _child(env)
    assert first["source"] == "compiled" and first["stored"] and first["numba"] and not first["warnings"]
    assert later["source"] == "disk" and not later["numba"] and not later["warnings"]
    assert later["w"] == first["w"] == _reference_w() and later["objective"] == first["objective"]
    assert len(list(tmp_path.glob("cd_kernels-*.bin"))) == 1
    # numba's debugging switch runs the kernels' Python source: the same solution, bit for bit
    python = _child({**env, "NUMBA_DISABLE_JIT": "1"})
    assert python["source"] == "python" and python["w"] == first["w"]


def test_an_unwritable_store_warns_at_the_callers_line_and_still_solves(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    out = _child({**os.environ, "NUMBA_CACHE_DIR": str(blocker / "cache")})
    assert out["source"] == "compiled" and out["stored"] is False and out["w"] == _reference_w()
    [(message, filename)] = out["warnings"]
    assert "the compiled cd kernels are not stored (cannot write" in message and "NUMBA_CACHE_DIR" in message
    assert filename == "<string>"  # the user's call of solvers.solve, not a line inside solvers


_PASSES_MISSING = "raise AttributeError(\"'ModulePassManager' object has no attribute 'add_ipsccp_pass'\")"


@pytest.mark.parametrize("where", ["_target_machine", "_emit", "_link"])
def test_an_llvmlite_that_cannot_build_the_object_falls_back_to_numba_code(tmp_path, where):
    """llvmlite 0.44 lacks the passes (an AttributeError in ``_emit``); a later one may change
    the target-machine or MCJIT API: each time numba's code solves, and the warning names
    the exception, not the cache directory."""
    patch = f"def _broken(*args):\n    {_PASSES_MISSING}\nK.{where} = _broken"
    out = _child({**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}, patch)
    assert out["source"] == "numba" and out["stored"] is False and out["w"] == _reference_w()
    [(message, filename)] = out["warnings"]
    assert "AttributeError: 'ModulePassManager' object has no attribute 'add_ipsccp_pass'" in message
    assert "NUMBA_CACHE_DIR" not in message and "numba's compiled code runs instead" in message
    assert filename == "<string>"
    assert not list(tmp_path.iterdir())  # nothing half-built is left behind


def test_storing_removes_the_stale_files_of_this_environment_only(tmp_path):
    import llvmlite.binding as llb

    K.load()
    cpu = K._cpu(llb)
    tag, key = K._names(llb, K._target_machine(llb, cpu), cpu)
    other_key = f"cd_kernels-{tag}-{'0' * 24}.bin"  # this environment, older sources or numba: stale
    first_format = f"cd_kernels-{'1' * 24}.bin"  # the first format's name: stale
    other_env = f"cd_kernels-{'2' * 12}-{key}.bin"  # another environment or CPU sharing the directory: kept
    old_tmp, new_tmp = f"cd_kernels-{tag}-{key}.bin.1.tmp", f"cd_kernels-{tag}-{key}.bin.2.tmp"
    for name in (other_key, first_format, other_env, old_tmp, new_tmp, "unrelated.bin"):
        (tmp_path / name).write_bytes(b"x")
    os.utime(tmp_path / old_tmp, (0, 0))  # a crashed writer's; new_tmp may be a live writer's
    out = _child({**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)})
    assert out["source"] == "compiled" and out["stored"]
    assert sorted(out["removed"]) == sorted([other_key, first_format, old_tmp])
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [f"cd_kernels-{tag}-{key}.bin", other_env, new_tmp, "unrelated.bin"])


_CPU_CHILD = r"""
import json, os, sys
import llvmlite.binding as llb
from numba.core import codegen, config
from solvers import _cd_kernels as K
llb.initialize_native_target(); llb.initialize_native_asmprinter()
ir = ("define void @add(ptr %a, ptr %b) {\n  %x = load <4 x double>, ptr %a\n  %y = load <4 x double>, ptr %b\n"
      "  %z = fadd <4 x double> %x, %y\n  store <4 x double> %z, ptr %a\n  ret void\n}\n")
out = []
for env in json.loads(sys.argv[1]):
    for k in ("NUMBA_ENABLE_AVX", "NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES"):
        os.environ.pop(k, None)
    os.environ.update(env)
    config.reload_config()
    asm = K._target_machine(llb).emit_assembly(llb.parse_assembly(ir))
    numba = [codegen.JITCPUCodegen._get_host_cpu_name(None), codegen.JITCPUCodegen._get_host_cpu_features(None)]
    out.append(dict(ours=list(K._cpu(llb)), numba=numba, ymm="ymm" in asm))
print(json.dumps(out))
"""


def test_the_target_machine_is_numbas_with_its_avx_setting():
    """The CPU name and features are numba's (asked of numba in the same environment), and
    ``NUMBA_ENABLE_AVX=0`` (or a Sandy Bridge, where numba turns AVX off) gives no AVX code."""
    envs = [{}, {"NUMBA_ENABLE_AVX": "0"}, {"NUMBA_ENABLE_AVX": "1"}, {"NUMBA_CPU_NAME": "sandybridge"},
            {"NUMBA_CPU_NAME": "sandybridge", "NUMBA_ENABLE_AVX": "1"}, {"NUMBA_CPU_NAME": "generic"},
            {"NUMBA_CPU_NAME": "haswell", "NUMBA_CPU_FEATURES": "+avx,+sse2"}]
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_ENABLE_AVX", "NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES")}
    res = subprocess.run([sys.executable, "-c", _CPU_CHILD, json.dumps(envs)], env=env, capture_output=True, text=True,
                         check=True)
    out = {json.dumps(e): r for e, r in zip(envs, json.loads(res.stdout.splitlines()[-1]))}
    for e, r in out.items():  # the same features (ours are ordered so that AVX off stays off)
        assert r["ours"][0] == r["numba"][0] and sorted(r["ours"][1].split(",")) == sorted(r["numba"][1].split(",")), e
    for e in ({"NUMBA_ENABLE_AVX": "0"}, {"NUMBA_CPU_NAME": "sandybridge"}, {"NUMBA_CPU_NAME": "generic"}):
        r = out[json.dumps(e)]
        assert not any(f.startswith("+avx") for f in r["ours"][1].split(",")) and not r["ymm"], e
    if "+avx," in out["{}"]["ours"][1] + ",":  # an AVX host: the default and the switch turned on use it
        assert out["{}"]["ymm"] and out[json.dumps({"NUMBA_ENABLE_AVX": "1"})]["ymm"]
    assert out[json.dumps({"NUMBA_CPU_NAME": "haswell", "NUMBA_CPU_FEATURES": "+avx,+sse2"})]["ymm"]


def test_an_array_whose_buffer_was_swapped_is_written_at_its_new_address():
    """``ndarray.__setstate__`` moves a living array's buffer (and frees the old one): the
    kernels must write the new buffer, never an address remembered from an earlier call."""
    p = 4

    def call(w):
        return K.cd_epoch(np.eye(p), np.ones(p), 4.0, np.ones(p), np.full(p, 0.1), w, np.ones(p), 4.0, 0.0, False,
                          np.arange(p), p, 1, 0.0)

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


def test_bench_cold_start_reports_the_parts_under_the_old_keys():
    from solvers.bench import cold_start

    res = cold_start(repeat=1)
    for key in ("baseline_numpy_scipy_import_s", "auto_fresh_s", "auto_cached_s", "plain_fresh_s", "plain_cached_s"):
        assert res[key] > 0.0, key  # the keys of earlier versions, still the totals
    cols = ("numpy_scipy_import_s", "solvers_import_s", "numba_import_s", "compile_s", "emit_s", "llvmlite_load_s", "solve_s")
    for key, q in res["parts"].items():
        assert sum(q[c] for c in cols) == pytest.approx(res[f"{key}_s"], rel=1e-9), key  # the parts add up
        assert q["above_numpy_scipy_s"] == pytest.approx(res[f"{key}_s"] - q["numpy_scipy_import_s"])
    parts = res["parts"]
    for strategy in ("auto", "plain"):  # each from its own empty store
        assert parts[f"{strategy}_fresh"]["kernel_source"] == "compiled" and parts[f"{strategy}_fresh"]["compile_s"] > 0.0
        assert parts[f"{strategy}_cached"]["kernel_source"] == "disk" and not parts[f"{strategy}_cached"]["numba_imported"]
    assert res["numba_import_s"] > 0.0 and res["numba_cached_call_s"] > 0.0


def test_read_only_and_empty_arrays_are_passed_by_their_address_too():
    """Addresses are read through the buffer protocol, which needs a writable, non-empty
    buffer; read-only inputs and an empty index fall back to ``ndarray.ctypes``."""
    rng = np.random.default_rng(4)
    p = 9
    G, Atb, bb, diag = _gram_problem(rng, 30, p)
    lam, ws = np.full(p, 0.2), np.arange(p)
    frozen = [a.copy() for a in (G, Atb, diag, lam, ws)]
    for a in frozen:
        a.flags.writeable = False
    w1, z1, w2, z2 = np.zeros(p), Atb.copy(), np.zeros(p), Atb.copy()
    r1 = K.cd_epoch(G, Atb, bb, diag, lam, w1, z1, bb, 0.0, True, ws, p, 5, -1.0)
    r2 = K.cd_epoch(frozen[0], frozen[1], bb, frozen[2], frozen[3], w2, z2, bb, 0.0, True, frozen[4], p, 5, -1.0)
    assert r1 == r2 and np.array_equal(w1, w2) and np.array_equal(z1, z2) and np.any(w1 != 0)
    empty = np.empty(0, dtype=np.int64)
    assert K.gram_gap(r1[1], z1, w1, lam, 0.0, True, empty, 0) == K.gram_gap(r1[1], z1, w1, lam, 0.0, True, ws, 0)
