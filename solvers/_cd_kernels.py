r"""The compiled coordinate-descent kernels of :mod:`solvers.cd`, loaded without numba.

The kernels are written for numba in :mod:`solvers._cd_jit`: :func:`active_set` (the steps
of the primal active set on the Gram), :func:`cd_epoch` (working-set coordinate descent
with Anderson extrapolation on the Gram statistics), :func:`gram_gap` (the Gram duality
gap) and :func:`cmin_sqrt_array` (the closed-form coordinate minimizer).
Numba compiles them into C entry points once per installation (a few seconds); their machine
code is then kept on disk, and every later process loads it with llvmlite's MCJIT and calls
it through ctypes, in a few tens of milliseconds, *without importing numba*. Numba's own
cache would need ``import numba`` and numba's typing and target contexts before it could load
anything: 0.45 s on top of importing numpy and scipy on a quiet machine, 0.6–0.9 s on a
loaded one (``solvers.bench.cold_start`` measures both routes).

The machine code is specific to this CPU (as numba targets it: ``NUMBA_CPU_NAME``,
``NUMBA_CPU_FEATURES`` and ``NUMBA_ENABLE_AVX`` are applied as numba applies them), Python,
numba and llvmlite, and to the source of the kernels: its file name is a hash of all of them,
so any change compiles it afresh, and the files it replaces (same environment, older sources
or numba) are removed. It is kept where numba keeps its cache: ``$NUMBA_CACHE_DIR`` if set,
else ``__pycache__`` next to this file if writable, else ``$XDG_CACHE_HOME/solvers``
(``~/.cache/solvers``). If it cannot be stored, a ``RuntimeWarning`` says so (every process
would compile the kernels again); if the object cannot be built or loaded (an llvmlite older
than 0.45 lacks the passes below), the code numba just compiled is called (the same entry
points) and the warning names the exception. With ``NUMBA_DISABLE_JIT=1`` (numba's switch for
debugging) the Python source runs instead.

The compiled code is the code numba generates (no ``fastmath``; every function the entry
points call is internalized, and the branches that could only report a numba exception,
which nothing here raises, are folded away so that the object needs no numba runtime). Its
results are bit-identical to running :mod:`solvers._cd_jit`'s Python source (tested).
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import os
import sys
import threading
import time
import warnings

import numpy as np

__all__ = ["cd_epoch", "gram_gap", "cmin_sqrt_array", "active_set", "load", "ANDERSON_K", "C_SIGNATURES"]

#: iterates combined by one Anderson extrapolation (as in skglm)
ANDERSON_K = 5

_P, _I, _D, _DP = ctypes.c_void_p, ctypes.c_int64, ctypes.c_double, ctypes.POINTER(ctypes.c_double)
#: ``{name: (restype, argtypes)}`` of the C entry points of :mod:`solvers._cd_jit` (a
#: ``POINTER(c_double)`` is a scalar result, passed by reference)
C_SIGNATURES = {
    "cd_epoch": (_I, (_P,) * 12 + (_DP,) + (_I,) * 4 + (_D,) * 4),
    "gram_gap": (_D, (_P,) * 4 + (_DP,) + (_I,) * 3 + (_D,) * 2),
    "cmin_sqrt_array": (None, (_P,) * 5 + (_I,)),
    "active_set": (_I, (_P,) * 14 + (_I,) * 4 + (_D,)),
}
# bumped when the way the object is built or stored changes
_FORMAT = b"solvers-cd-kernels/2"
# external symbols the object may use (resolved in the process: libm, libc); anything else
# (numba's runtime or exception helpers) means the folding did not happen: numba's code is
# called instead of a stored object
_EXTERNALS = frozenset({"sqrt", "memset", "memcpy", "memmove"})

_lock = threading.Lock()
_functions: dict | None = None
_keep: list = []  # the execution engine (or numba's CFuncs) owning the code
#: how the kernels were obtained in this process: ``source`` ("disk": the stored object;
#: "compiled": compiled by numba now, ``stored`` or not; "numba": numba's own code, when the
#: object could not be built; "python": ``NUMBA_DISABLE_JIT`` is set, the source runs as
#: is), ``path``, and the seconds spent: ``load_s`` in all, and when compiled
#: ``numba_import_s``, ``compile_s``, ``emit_s`` (object code, stored, loaded)
stats: dict = {}


# -- the kernels, as the driver calls them ---------------------------------------------------
_F8, _I8 = np.dtype(np.float64), np.dtype(np.int64)
_char_at, _addressof = ctypes.c_char.from_buffer, ctypes.addressof


def _ptr(a, slot: str, size: int, dtype=_F8, out: bool = False) -> int:
    """Address of ``a`` after checking what the C code assumes: ``dtype``, C order, ``size``
    entries (and writable for an output). Nothing else stands between the arrays and the C
    code, so these checks are the memory safety of the calls.

    The address is read on every call, never cached: a living array's buffer can move
    (``ndarray.__setstate__`` replaces it in place and frees the old one), so an address
    remembered from an earlier call could point into freed memory. It is read through the
    buffer protocol (0.5 µs; ``a.ctypes.data`` takes 2 µs), falling back to ``a.ctypes``
    for a read-only or empty array.
    """
    if not (isinstance(a, np.ndarray) and a.dtype == dtype and a.size == size and a.flags.c_contiguous):
        raise TypeError(f"{slot} must be a C-contiguous {dtype} array of size {size}, got "
                        f"{type(a).__name__} {getattr(a, 'dtype', '')} {getattr(a, 'shape', '')}")
    if out and not a.flags.writeable:
        raise ValueError(f"{slot} must be writable (the kernel updates it in place)")
    try:
        return _addressof(_char_at(a))  # the export ends with the ctypes object, at once
    except (TypeError, ValueError):  # read-only, or no byte to point at
        return a.ctypes.data


_tls = threading.local()


def _work(n: int) -> int:
    """Address of this thread's work array of at least ``n`` float64 (its content is scratch:
    the kernel does not call back into Python, so a thread never uses it twice at once)."""
    buf = getattr(_tls, "work", None)
    if buf is None or buf.size < n:
        buf = _tls.work = np.empty(max(n, 2 * (0 if buf is None else buf.size)))
        _tls.addr = buf.ctypes.data
    return _tls.addr


def _index(ix, slot: str, m: int) -> int:
    """Address of ``ix`` (int64, C order, at least ``m`` entries; the C code checks their range)."""
    if not (isinstance(ix, np.ndarray) and ix.dtype == _I8 and ix.flags.c_contiguous):
        raise TypeError(f"{slot} must be a C-contiguous int64 array, got {type(ix).__name__} {getattr(ix, 'dtype', '')}")
    if not 0 <= m <= ix.size:
        raise ValueError(f"{slot}[:{m}] needs {m} entries, got {ix.size}")
    return _ptr(ix, slot, ix.size, _I8)


def cd_epoch(G, Atb, bb, diag, lam, w, zeta, eta, mu2, sqrt_loss, ws, m, max_sweeps, target):
    """Up to ``max_sweeps`` cyclic CD sweeps over the working set ``ws[:m]``, in place.

    ``w`` and ``ζ = Aᵀ(b − Aw)`` are updated in place (``ζ`` on the working set only), ``η =
    ‖b − Aw‖²`` is returned; see :func:`solvers._cd_jit.cd_epoch`.

    Returns
    -------
    sweeps, eta : int, float
    """
    fn = (_functions or load())["cd_epoch"]
    p, m, K = w.shape[0], int(m), ANDERSON_K
    if fn is None:  # NUMBA_DISABLE_JIT: the Python source
        work = (np.empty((K + 1, m)), np.empty(p), np.empty(m), np.empty((K, K)), np.empty(K))
        return _python().cd_epoch(G, Atb, bb, diag, lam, w, zeta, eta, mu2, bool(sqrt_loss), ws, m, max_sweeps, target, *work)
    if getattr(G, "shape", None) != (p, p):
        raise ValueError(f"G must be the p × p Gram matrix (p = {p}), got shape {getattr(G, 'shape', None)}")
    a0 = _work((K + 1) * m + p + m + K * K + K)  # history (K+1)·m, x p, ζ buffer m, M K², c K
    a1 = a0 + 8 * (K + 1) * m
    a2 = a1 + 8 * p
    a3 = a2 + 8 * m
    a4 = a3 + 8 * K * K
    eta_out = ctypes.c_double()
    sweeps = fn(_ptr(G, "G", p * p), _ptr(Atb, "Atb", p), _ptr(diag, "diag", p), _ptr(lam, "lam", p),
                _ptr(w, "w", p, out=True), _ptr(zeta, "zeta", p, out=True), _index(ws, "ws", m), a0, a1, a2, a3, a4,
                ctypes.byref(eta_out), p, m, int(max_sweeps), 1 if sqrt_loss else 0, float(bb), float(eta), float(mu2),
                float(target))
    if sweeps < 0:
        raise ValueError(f"ws[:{m}] must index 0..{p - 1}")
    return sweeps, eta_out.value


def gram_gap(eta, zeta, w, lam, mu2, sqrt_loss, idx, m):
    """The Gram duality gap on the coordinates ``idx[:m]``: ``(gap, primal)``; see
    :func:`solvers._cd_stages.gram_gap_loop` (the same source, compiled)."""
    fn = (_functions or load())["gram_gap"]
    p, m = w.shape[0], int(m)
    if fn is None:
        return _python().gram_gap(eta, zeta, w, lam, mu2, bool(sqrt_loss), idx, m)
    primal = ctypes.c_double()
    gap = fn(_ptr(zeta, "zeta", p), _ptr(w, "w", p), _ptr(lam, "lam", p), _index(idx, "idx", m), ctypes.byref(primal),
             p, m, 1 if sqrt_loss else 0, float(eta), float(mu2))
    if gap < 0.0:
        raise ValueError(f"idx[:{m}] must index 0..{p - 1}")
    return gap, primal.value


def cmin_sqrt_array(alpha, beta, g, lam, out):
    """Element-wise closed-form coordinate minimizer into ``out`` (all float64, one size)."""
    fn = (_functions or load())["cmin_sqrt_array"]
    n = out.size
    if fn is None:
        return _python().cmin_sqrt_array(alpha, beta, g, lam, out)
    fn(_ptr(alpha, "alpha", n), _ptr(beta, "beta", n), _ptr(g, "g", n), _ptr(lam, "lam", n),
       _ptr(out, "out", n, out=True), n)


#: violators the active set adds at most at once (the size of its list of the worst)
AS_TOP = 64


def active_set(G, Atb, bb, diag, lam, zero_col, w, S, sgn, L, banned, in_s, state, budget, sqrt_loss, add0,
               zeta_out=None):
    """Up to ``budget`` active-set steps on the Gram, in place; see
    :func:`solvers._cd_jit.active_set_run` for the arguments (``zero_col``, ``S``,
    ``banned``, ``in_s`` and ``state`` are int64; ``L``, the lower factor, is p × p, row-major).

    Returns the outcome code (0 budget spent, 1 KKT conditions met, 2 unbounded face,
    3 interpolating face); ``state[4]`` holds the steps taken. With code 1, ``zeta_out``
    (an array of shape (p,), optional) receives the ``ζ = Aᵀb − Gw`` of that last KKT check.
    """
    fn = (_functions or load())["active_set"]
    p = w.shape[0]
    if fn is None:
        work = [np.empty(p) for _ in range(9)]  # x, y, yu, yv, zeta, gw, cs, sn, zc
        code = _python().active_set_run(G, Atb, bb, diag, lam, zero_col, w, S, sgn, L, banned, in_s, state, int(budget),
                                        bool(sqrt_loss), int(add0), *work,
                                        np.empty(AS_TOP), np.empty(AS_TOP, dtype=np.int64), np.empty(p, dtype=np.int64))
        if code == 1 and zeta_out is not None:
            zeta_out[:] = work[4]
    else:
        topi = getattr(_tls, "topi", None)  # the 64 worst violators, then the arc's p positions
        if topi is None or topi.size < AS_TOP + p:
            topi = _tls.topi = np.empty(AS_TOP + p, dtype=np.int64)
        code = fn(_ptr(G, "G", p * p), _ptr(Atb, "Atb", p), _ptr(diag, "diag", p), _ptr(lam, "lam", p),
                  _ptr(zero_col, "zero_col", p, _I8), _ptr(w, "w", p, out=True), _ptr(S, "S", p, _I8, out=True),
                  _ptr(sgn, "sgn", p, out=True), _ptr(L, "L", p * p, out=True), _ptr(banned, "banned", p, _I8, out=True),
                  _ptr(in_s, "in_s", p, _I8, out=True), _ptr(state, "state", 5, _I8, out=True), _work(9 * p + AS_TOP),
                  _ptr(topi[:AS_TOP + p], "topi", AS_TOP + p, _I8, out=True), p, int(budget), 1 if sqrt_loss else 0, int(add0), float(bb))
        if code == 1 and zeta_out is not None:
            zeta_out[:] = _tls.work[4 * p:5 * p]  # the kernel's ζ: the fifth of its work arrays
    if code < 0:
        raise ValueError(f"state must be [m, at_min, n_new, k_add, steps] with 0 <= m <= {p}, k_add >= 1, add0 >= 1 "
                         f"and S[:m] distinct indices 0..{p - 1}")
    return code


# -- loading ---------------------------------------------------------------------------------
def _python():
    from . import _cd_jit  # with NUMBA_DISABLE_JIT set, numba leaves its functions as Python

    return _cd_jit


def _jit_disabled() -> bool:
    try:
        return int(os.environ.get("NUMBA_DISABLE_JIT", "0") or 0) != 0
    except ValueError:
        return False


def cache_dir() -> str:
    """Where the machine code is kept (numba's rule; see the module docstring)."""
    env = os.environ.get("NUMBA_CACHE_DIR")
    if env:
        return env
    here = os.path.join(os.path.dirname(os.path.abspath(__file__)), "__pycache__")
    if os.access(here if os.path.isdir(here) else os.path.dirname(here), os.W_OK):
        return here
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "solvers")


def _avx_by_default(cpu: str) -> bool:
    """numba's default for ``NUMBA_ENABLE_AVX`` (``numba.core.config``): off on the CPUs where
    LLVM's AVX code was found slower (Sandy and Ivy Bridge) or that virtual machines report
    wrongly, and when the kernel of an x86 Linux does not list ``avx``."""
    import platform

    if cpu in ("corei7-avx", "core-avx-i", "sandybridge", "ivybridge", "nocona"):
        return False
    if not sys.platform.startswith("linux") or platform.machine() not in ("i386", "i586", "i686", "x86_64"):
        return True
    try:
        with open("/proc/cpuinfo") as fh:
            return any(head.strip() == "flags" and "avx" in body.split()
                       for head, _, body in (line.partition(":") for line in fh))
    except OSError:
        return True


def _cpu(llb) -> tuple[str, str]:
    """The CPU name and features numba's JIT compiles for (``numba.core.codegen``): this CPU, or
    ``NUMBA_CPU_NAME`` / ``NUMBA_CPU_FEATURES`` (no features for ``generic``), with every
    ``avx*`` feature off unless ``NUMBA_ENABLE_AVX`` (or numba's default for it) allows them.
    With AVX off no AVX instruction is emitted (numba's own string still lets ``+fma`` turn
    it back on)."""
    name, features = os.environ.get("NUMBA_CPU_NAME"), os.environ.get("NUMBA_CPU_FEATURES")
    if features is None and name is not None and name.lower() == "generic":
        features = ""
    cpu = llb.get_host_cpu_name() if name is None else name
    if features is None:
        try:
            fmap = llb.get_host_cpu_features()
        except RuntimeError:
            return cpu, ""
        try:
            avx = int(os.environ["NUMBA_ENABLE_AVX"]) != 0
        except (KeyError, ValueError):
            avx = None
        if avx is None and any(v for k, v in fmap.items() if k.startswith("avx")):
            avx = _avx_by_default(name or llb.get_host_cpu_name())
        off = [k for k in fmap if k.startswith("avx")] if avx is False else []
        for k in off:
            del fmap[k]
        # numba's features turn the avx* ones off (the same set), but the string is applied in
        # order and a later ``+fma`` or ``+f16c`` implies AVX again: the switches go last, where
        # ``-avx`` also clears every feature that implies it
        features = ",".join(filter(None, [fmap.flatten(), *(f"-{k}" for k in sorted(off))]))
    return cpu, features


def _target_machine(llb, cpu: tuple[str, str] | None = None):
    """The target machine numba's JIT uses for ``cpu = (name, features)`` (:func:`_cpu`), opt 3."""
    arch = llb.Target.from_default_triple().name
    reloc = "static" if arch.startswith("x86") else "pic" if arch.startswith("ppc") else "default"
    cpu, features = _cpu(llb) if cpu is None else cpu
    return llb.Target.from_default_triple().create_target_machine(
        cpu=cpu, features=features, opt=3, reloc=reloc, codemodel="jitdefault", jit=True)


def _names(llb, tm, cpu: tuple[str, str]) -> tuple[str, str]:
    """``(tag, key)`` of the stored file ``cd_kernels-{tag}-{key}.bin``: ``tag`` hashes where
    the code runs (this copy of the sources, the environment, Python, the target machine),
    ``key`` what it is built from (the kernels' sources by content, numba by its file stamps
    as numba's own cache does, llvmlite's version). A file with this tag and another key is
    stale (the sources or numba changed); one with another tag belongs to another
    environment or CPU sharing the directory, and is left alone."""
    import importlib.util
    import llvmlite

    here = os.path.dirname(os.path.abspath(__file__))
    spec = importlib.util.find_spec("numba")
    origin = spec.origin if spec is not None and spec.origin else ""
    st = os.stat(origin) if origin else None
    where = [here, sys.prefix, origin, sys.version, llb.get_process_triple(), str(tm.target_data), *cpu,
             os.environ.get("NUMBA_OPT", "")]
    h = hashlib.sha256(_FORMAT)
    for name in ("_cd_jit.py", "_cd_stages.py", "_cd_kernels.py"):
        with open(os.path.join(here, name), "rb") as fh:
            h.update(fh.read())
    h.update(repr([st and st.st_mtime_ns, st and st.st_size, llvmlite.__version__]).encode())
    return hashlib.sha256(repr(where).encode()).hexdigest()[:12], h.hexdigest()[:24]


def _emit(llb, tm, cfuncs: dict) -> bytes:
    """The stored form: a JSON header line (entry symbols, checksum) and the object code."""
    mod = None
    for cf in cfuncs.values():
        m = llb.parse_assembly(cf.inspect_llvm())
        if mod is None:
            mod = m
        else:
            mod.link_in(m)
    entries = {cf.native_name for cf in cfuncs.values()}
    for f in mod.functions:
        if not f.is_declaration and f.name not in entries:
            f.linkage = "internal"
    # interprocedural constant propagation finds that the callees always succeed and only
    # see arrays without a numba owner: the error-reporting branches and the reference
    # counting fold away, and with them every reference to numba's runtime
    pb = llb.create_pass_builder(tm, llb.create_pipeline_tuning_options(0))
    mpm = llb.create_new_module_pass_manager()
    mpm.add_ipsccp_pass()
    mpm.add_global_dead_code_eliminate_pass()
    mpm.run(mod, pb)
    fpm = llb.create_new_function_pass_manager()
    fpm.add_sccp_pass()
    fpm.add_simplify_cfg_pass()
    fpm.add_aggressive_dce_pass()
    fpm.add_simplify_cfg_pass()
    for f in mod.functions:
        if not f.is_declaration:
            fpm.run(f, pb)
    mpm = llb.create_new_module_pass_manager()
    mpm.add_ipsccp_pass()
    mpm.add_global_dead_code_eliminate_pass()
    mpm.add_strip_dead_prototype_pass()
    mpm.run(mod, pb)
    mod.verify()
    ext = sorted({f.name for f in mod.functions if f.is_declaration and not f.name.startswith("llvm.")} - _EXTERNALS)
    if ext:
        raise RuntimeError(f"the compiled kernels still need {ext}")
    obj = tm.emit_object(mod)
    header = dict(symbols={n: cf.native_name for n, cf in cfuncs.items()}, sha256=hashlib.sha256(obj).hexdigest())
    return json.dumps(header).encode() + b"\n" + obj


def _link(llb, tm, blob: bytes) -> dict:
    """Load a stored object into a new MCJIT engine: ``{name: address}``."""
    header, _, obj = blob.partition(b"\n")
    header = json.loads(header)
    symbols = header["symbols"]
    if set(symbols) != set(C_SIGNATURES) or hashlib.sha256(obj).hexdigest() != header["sha256"]:
        raise ValueError("not a complete stored kernel object")  # (never handed to LLVM)
    engine = llb.create_mcjit_compiler(llb.parse_assembly(""), tm)
    engine.add_object_file(llb.ObjectFileRef.from_data(obj))
    engine.finalize_object()
    addr = {n: engine.get_function_address(s) for n, s in symbols.items()}
    if not all(addr.values()):
        raise ValueError("a kernel symbol is missing from the stored object")
    _keep.append(engine)
    return addr


def _write(path: str, blob: bytes) -> str | None:
    """Store ``blob`` at ``path`` atomically; ``None``, or why it could not be stored."""
    tmp = f"{path}.{os.getpid()}.tmp"
    try:
        os.makedirs(os.path.dirname(path), exist_ok=True)
        with open(tmp, "wb") as fh:
            fh.write(blob)
        os.replace(tmp, path)  # atomic: concurrent processes see the whole file or none
        return None
    except OSError as exc:
        try:
            os.remove(tmp)
        except OSError:
            pass
        return f"cannot write {path}: {exc.strerror or exc}"


#: seconds after which a ``.tmp`` file is a crashed writer's (a live one renames it at once)
_TMP_AGE_S = 600.0


def _remove_stale(path: str, tag: str) -> list:
    """After ``path`` was stored: remove the files of this tag with other keys, those of the
    first format (``cd_kernels-{key}.bin``) and old ``.tmp`` files; the names removed."""
    folder, keep = os.path.split(path)
    removed, now = [], time.time()
    try:
        names = os.listdir(folder)
    except OSError:
        return removed
    for name in names:
        if not name.startswith("cd_kernels-") or name == keep:
            continue
        stem = name[len("cd_kernels-"):]
        full = os.path.join(folder, name)
        try:
            if name.endswith(".tmp"):
                stale = now - os.stat(full).st_mtime > _TMP_AGE_S
            else:
                first = len(stem) == 28 and all(c in "0123456789abcdef" for c in stem[:24])
                stale = name.endswith(".bin") and (stem.startswith(tag + "-") or first)
            if stale:
                os.remove(full)
                removed.append(name)
        except OSError:
            pass  # another process removed or replaced it
    return removed


def _stacklevel() -> int:
    """``stacklevel`` for a warning from :func:`load` that points at the first caller outside
    this package (the user's code), however deep in the package the kernels were needed."""
    here = os.path.dirname(os.path.abspath(__file__)) + os.sep
    frame, level = sys._getframe(1), 1
    while frame is not None and os.path.abspath(frame.f_code.co_filename).startswith(here):
        frame, level = frame.f_back, level + 1
    return level


def load() -> dict:
    """The kernels as ctypes functions, ``{name: function}``: from the stored object, else
    compiled by numba now (and stored). Thread-safe; done once per process.

    Whatever fails in building, storing or loading the object (an llvmlite whose API
    changed, an unwritable directory) falls back to numba's compiled code, with a
    ``RuntimeWarning`` naming the cause; only numba's own failure to compile is an error.
    """
    global _functions
    with _lock:
        if _functions is not None:
            return _functions
        t0 = time.perf_counter()
        if _jit_disabled():  # numba's switch for debugging and coverage: run the Python source
            _functions = dict.fromkeys(C_SIGNATURES)
            stats.update(source="python", path=None, load_s=time.perf_counter() - t0)
            return _functions
        addr, source, path, tag, llb, tm, broken = None, "disk", None, None, None, None, None
        try:
            import llvmlite.binding as llb

            llb.initialize_native_target()
            llb.initialize_native_asmprinter()
            cpu = _cpu(llb)
            tm = _target_machine(llb, cpu)
            try:
                tag, key = _names(llb, tm, cpu)
                path = os.path.join(cache_dir(), f"cd_kernels-{tag}-{key}.bin")
            except OSError:
                pass  # the sources are not files (a zip): nothing can be stored
        except Exception as exc:  # an llvmlite this code does not know: numba's code below
            broken = exc
        if broken is None and path is not None:
            try:
                with open(path, "rb") as fh:
                    blob = fh.read()
            except OSError:
                blob = None  # absent or unreadable: compile afresh
            if blob is not None:
                try:
                    addr = _link(llb, tm, blob)
                except Exception:
                    pass  # damaged, or not loadable by this llvmlite: compile afresh
        if addr is None:
            t1 = time.perf_counter()
            from . import _cd_jit

            t2 = time.perf_counter()
            cfuncs = _cd_jit.compile_entry_points()
            t3 = time.perf_counter()
            stats.update(numba_import_s=t2 - t1, compile_s=t3 - t2)
            why = None
            if broken is None:
                try:
                    blob = _emit(llb, tm, cfuncs)
                    addr = _link(llb, tm, blob)  # this process runs the very code later ones load
                    source = "compiled"
                except Exception as exc:  # any failure to build or load the object
                    broken = exc
            if broken is not None:  # numba's code: the same kernels, compiled again by every process
                addr, source = {n: cf.address for n, cf in cfuncs.items()}, "numba"
                _keep.append(cfuncs)
                stats["stored"] = False
                import llvmlite
                import numba

                why = (f"the cd kernels cannot be kept as machine code with llvmlite {llvmlite.__version__} "
                       f"and numba {numba.__version__} ({type(broken).__name__}: {broken}): numba's compiled code "
                       "runs instead, and every process will compile it again (a few seconds)")
            else:
                failed = _write(path, blob) if path is not None else None
                stats["stored"] = path is not None and failed is None
                if stats["stored"]:
                    stats["removed"] = _remove_stale(path, tag)
                elif path is None:
                    why = ("the compiled cd kernels are not stored (the sources of solvers are not files): every "
                           "process will compile them again (a few seconds)")
                else:
                    why = (f"the compiled cd kernels are not stored ({failed}): every process will compile them "
                           "again (a few seconds); set NUMBA_CACHE_DIR to a writable directory")
            if why:
                warnings.warn(why, RuntimeWarning, stacklevel=_stacklevel())
            stats["emit_s"] = time.perf_counter() - t3
        _functions = {n: ctypes.CFUNCTYPE(res, *args)(addr[n]) for n, (res, args) in C_SIGNATURES.items()}
        stats.update(source=source, path=path, load_s=time.perf_counter() - t0)
        return _functions
