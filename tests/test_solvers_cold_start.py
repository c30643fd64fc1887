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
import os
import subprocess
import sys
import types

import numpy as np
import pytest

from solvers import _cd_kernels as K


def _python_kernels():
    """The kernels' Python source, run by the interpreter (numba's ``py_func``s re-bound so
    that they call each other in Python, not the compiled dispatchers)."""
    from solvers import _cd_jit as J

    ns = dict(vars(J))
    for name in ("_cmin_sqrt", "_sweep", "_anderson", "cd_epoch", "gram_gap", "cmin_sqrt_array"):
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

    sigs = dict(cd_epoch=J.CD_EPOCH_SIG, gram_gap=J.GRAM_GAP_SIG, cmin_sqrt_array=J.CMIN_SQRT_ARRAY_SIG)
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
    "rng = np.random.default_rng(3); A = rng.standard_normal((90, 30)); b = rng.standard_normal(90)\n"
    "with warnings.catch_warnings():\n"
    "    warnings.simplefilter('ignore')\n"
    "    s = solvers.solve(solvers.WeightedSqrtLasso(A, b), 'cd', strategy='plain')\n"
    "print(json.dumps(dict(source=K.stats['source'], stored=K.stats.get('stored'), numba='numba' in sys.modules,\n"
    "                      w=s.w.tobytes().hex(), objective=s.objective)))\n"
)


def _child(env):
    res = subprocess.run([sys.executable, "-c", _CHILD], env=env, capture_output=True, text=True, check=True)
    return json.loads(res.stdout.splitlines()[-1])


def test_a_later_process_loads_the_stored_kernels_without_numba(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    first, later = _child(env), _child(env)
    assert first["source"] == "compiled" and first["stored"] and first["numba"]
    assert later["source"] == "disk" and not later["numba"]
    assert later["w"] == first["w"] and later["objective"] == first["objective"]
    assert len(list(tmp_path.glob("cd_kernels-*.bin"))) == 1
    # numba's debugging switch runs the kernels' Python source: the same solution, bit for bit
    python = _child({**env, "NUMBA_DISABLE_JIT": "1"})
    assert python["source"] == "python" and python["w"] == first["w"]


def test_an_unwritable_store_warns_and_still_solves(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    env = {**os.environ, "NUMBA_CACHE_DIR": str(blocker / "cache")}
    res = subprocess.run([sys.executable, "-W", "always::RuntimeWarning", "-c", _CHILD.replace("'ignore'", "'default'")],
                         env=env, capture_output=True, text=True, check=True)
    out = json.loads(res.stdout.splitlines()[-1])
    assert out["source"] == "compiled" and out["stored"] is False
    assert "the compiled cd kernels are not stored" in res.stderr and "NUMBA_CACHE_DIR" in res.stderr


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
    assert parts["auto_fresh"]["kernel_source"] is None and not parts["auto_fresh"]["numba_imported"]
    assert parts["plain_fresh"]["kernel_source"] == "compiled" and parts["plain_fresh"]["compile_s"] > 0.0
    assert parts["plain_cached"]["kernel_source"] == "disk" and not parts["plain_cached"]["numba_imported"]
    assert res["numba_import_s"] > 0.0 and res["numba_cached_call_s"] > 0.0
