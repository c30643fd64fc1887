"""Solver benchmark: Gram floor, ``cd``, Clarabel (stated / compressed), OSQP, closed form, skglm.

Run ``cvxlspi bench solvers [--quick] [--out FILE.json]``. Everything is measured side
by side in one run on Laplace-basis designs like the thesis' (docs/errata.md, items 16–17):

* ``lqr-2000x401``: 1-D LQR samples, z = [s, a], 20² Laplace sines + constant (401),
  A = Φ(s, a) − γΦ(s', π(s')), b = −(s² + a²) (BRPI form), γ = 0.99;
* ``cartpole-4100x802``: CartPole-v1 random episodes (gymnasium; a seeded synthetic walk
  if gymnasium is missing), inputs [θ, θ̇], 2 actions × (20² + 1) = 802 features,
  A = Φ − γΦ'(non-terminal), b = rewards, γ = 0.95;
* a scaling series p ≈ 100 … 1600 with n = 5p (CartPole-type design, M = 7 … 28).

Then the tables of the targets (printed next to the figure reached, in the JSON under
``figures`` and ``targets``):

* ``in_loop``: policy-iteration sequences (BRPI, weighted sqrt-LASSO; Cart-Pole and LQR
  Laplace designs, each step warm-started from the previous one as the loop does, and
  cold), per step cd/Gram, with any ``--sequence FILE.npz`` captured from a real run first;
* ``zero_residual``: square and wide systems with ``b ∈ range(A)``, cd vs compressed Clarabel;
* ``paths``: a 20-point Lasso path against one solve, and the p ≫ n path, both against
  skglm when it is installed;
* ``cold_start``: seconds to the first solve in a new interpreter, with an empty and with
  a filled numba cache, split into imports, the kernels (compiled or loaded) and the solve.

Times are wall-clock seconds of the whole :func:`solvers.solve` call on a *fresh* problem
(so the Gram matrix — formed once and cached by the problem — is included in ``cd``'s
time; ``cd_no_gram`` is the same solve with the Gram already cached). The numba kernels
are compiled (JIT warm-up) before anything is timed. No timing is asserted anywhere:
this is a benchmark, not a test.
"""

from __future__ import annotations

import json
import math
import platform
import sys
import time
import warnings
from typing import Any

import numpy as np

from solvers import _problems as P
from solvers import solve

__all__ = ["run", "main", "laplace_features", "cartpole_design", "lqr_design"]


# -- designs ------------------------------------------------------------------------------
def laplace_features(X: np.ndarray, M: int, bounds: np.ndarray, constant: bool = True) -> np.ndarray:
    """:class:`cvxlspi.bases.Laplace` on the raw inputs ``X`` (n, d) with the given half-widths."""
    from cvxlspi.bases import Laplace

    X = np.atleast_2d(X)
    return Laplace(M, bounds=bounds, constant=constant, state_dim=X.shape[1], action_dim=0)(X, None)


def _cartpole_samples(n: int, seed: int):
    try:
        import gymnasium as gym
    except ImportError:  # pragma: no cover - gymnasium is a runtime dependency
        gym = None
    rng = np.random.default_rng(seed)
    S, Act, R, S2, T = [], [], [], [], []
    if gym is not None:
        env = gym.make("CartPole-v1")
        obs, _ = env.reset(seed=seed)
        while len(S) < n:
            a = int(rng.integers(2))
            obs2, r, term, trunc, _ = env.step(a)
            S.append(obs[2:4]), Act.append(a), R.append(r), S2.append(obs2[2:4]), T.append(term)
            obs = obs2
            if term or trunc:
                obs, _ = env.reset(seed=int(rng.integers(2**31)))
        env.close()
        source = "gymnasium CartPole-v1, random actions"
    else:  # pragma: no cover
        th, om = 0.0, 0.0
        while len(S) < n:
            a = int(rng.integers(2))
            om2 = om + 0.02 * (9.8 * np.sin(th) - (2 * a - 1) * 1.5) + 0.01 * rng.standard_normal()
            th2 = th + 0.02 * om2
            term = abs(th2) > 0.20944
            S.append((th, om)), Act.append(a), R.append(1.0), S2.append((th2, om2)), T.append(term)
            th, om = (0.05 * rng.standard_normal(), 0.05 * rng.standard_normal()) if term else (th2, om2)
        source = "synthetic pendulum walk (gymnasium not importable)"
    return (np.array(S), np.array(Act), np.array(R, float), np.array(S2), np.array(T, bool), source)


def cartpole_design(n: int = 4100, M: int = 20, gamma: float = 0.95, seed: int = 0):
    """BRPI regression (A, b) for CartPole with 2 actions × (M² + 1) Laplace features."""
    S, Act, R, S2, T, source = _cartpole_samples(n, seed)
    bounds = 1.1 * np.max(np.abs(np.vstack([S, S2])), axis=0)
    k = M * M + 1

    def phi(states, actions):
        F = laplace_features(states, M, bounds)
        out = np.zeros((states.shape[0], 2 * k))
        for a in (0, 1):
            m = actions == a
            out[m, a * k:(a + 1) * k] = F[m]
        return out

    A2 = phi(S2, (S2[:, 1] > 0).astype(int))  # a fixed policy π(s'): push towards θ̇
    A = phi(S, Act) - gamma * A2 * (~T)[:, None]
    return A, R, source


def lqr_design(n: int = 2000, M: int = 20, gamma: float = 0.99, seed: int = 0):
    """BRPI regression (A, b) for the 1-D LQR s' = 0.9 s + a + w, z = [s, a], M² + 1 features."""
    rng = np.random.default_rng(seed)
    L = 0.5
    s = rng.uniform(-2, 2, n)
    a = -L * s + 0.5 * rng.standard_normal(n)
    s2 = 0.9 * s + a + 0.1 * rng.standard_normal(n)
    a2 = -L * s2
    Z, Z2 = np.column_stack([s, a]), np.column_stack([s2, a2])
    bounds = 1.1 * np.max(np.abs(np.vstack([Z, Z2])), axis=0)
    A = laplace_features(Z, M, bounds) - gamma * laplace_features(Z2, M, bounds)
    b = -(s**2 + a**2)
    return A, b, "1-D LQR, uniform states, noisy linear policy"


# -- timing helpers -----------------------------------------------------------------------
def _timed(fn, repeat: int = 1):
    """Best wall time of ``repeat`` calls (a single call once a call takes more than 1 s)."""
    best, out = math.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
        if best > 1.0:
            break
    return best, out


def _warm_jit():
    rng = np.random.default_rng(1)
    A, b = rng.standard_normal((30, 8)), rng.standard_normal(30)
    solve(P.WeightedSqrtLasso(A, b), solver="cd")
    solve(P.Lasso(A, b, lam=0.1), solver="cd")
    _quiet(solve, P.WeightedSqrtLasso(A, b), solver="cd", strategy="plain")  # the compiled kernel
    _quiet(solve, P.Lasso(A, b, lam=0.1), solver="cd", strategy="plain")


# -- targets (issue: the solver core) ------------------------------------------------------
TARGETS = {
    "in_loop_median_cd_over_gram": 1.5,
    "in_loop_max_cd_over_gram": 3.0,
    "cold_first_solve_s": 10.0,
    "warm_process_first_solve_s": 1.0,
    "path20_over_one_solve": 3.0,
    "pgg_n_cd_over_skglm": 2.0,
    "clarabel_compressed_over_cd_min": 10.0,
}


# -- the policy-iteration sequence ------------------------------------------------------------
def cartpole_pi_sequence(n: int = 4400, M: int = 20, gamma: float = 0.95, steps: int = 8, seed: int = 0):
    """BRPI policy iteration on CartPole samples with the weighted sqrt-LASSO, as in the loop.

    Random-action CartPole-v1 samples (inputs [θ, θ̇], reward −θ² as the thesis' balancing
    task), 2 action blocks × (M² + 1) Laplace features. Step ``k`` solves
    ``A_k = Φ − γΦ'(π_k)``, ``b = r`` warm-started from ``w_{k−1}``, and the next policy is
    greedy in ``w_k``: ``π_{k+1}(s') = argmax_a φ(s', a)ᵀw_k``. Returns a list of
    ``(A_k, b, w_{k−1} or None)``.
    """
    S, Act, _, S2, T, _ = _cartpole_samples(n, seed)
    R = -S[:, 0] ** 2
    bounds = 1.1 * np.max(np.abs(np.vstack([S, S2])), axis=0)
    k = M * M + 1
    F, F2 = laplace_features(S, M, bounds), laplace_features(S2, M, bounds)

    def blocks(Fx, actions):
        out = np.zeros((Fx.shape[0], 2 * k))
        for a in (0, 1):
            m = actions == a
            out[m, a * k:(a + 1) * k] = Fx[m]
        return out

    Phi = blocks(F, Act)
    policy = (S2[:, 1] > 0).astype(int)  # first policy: push towards θ̇
    seq, w_prev = [], None
    for _ in range(steps):
        A = Phi - gamma * blocks(F2, policy) * (~T)[:, None]
        sol = _quiet(solve, P.WeightedSqrtLasso(A, R), solver="cd", warm_start=w_prev)
        seq.append((A, R, w_prev))
        w_prev = sol.w
        q = np.stack([F2 @ sol.w[a * k:(a + 1) * k] for a in (0, 1)], axis=1)
        policy = np.argmax(q, axis=1)
    return seq


def lqr_pi_sequence(n: int = 2000, M: int = 20, gamma: float = 0.99, steps: int = 6, kind: str = "wsqrt-lasso",
                    lam: float = 0.01, seed: int = 0, n_actions: int = 41):
    """BRPI policy iteration on 1-D LQR samples with Laplace features on z = [s, a].

    Samples as :func:`lqr_design` (random actions), greedy improvement over ``n_actions``
    actions in [−3, 3]; ``kind`` is ``"wsqrt-lasso"`` or ``"sqrt-lasso"`` (with ``lam``).
    Returns a list of ``(A_k, b, w_{k−1} or None)``.
    """
    rng = np.random.default_rng(seed)
    s = rng.uniform(-2, 2, n)
    a = rng.standard_normal(n)
    s2 = 0.9 * s + a + 0.1 * rng.standard_normal(n)
    grid = np.linspace(-3, 3, n_actions)
    bounds = 1.1 * np.max(np.abs(np.vstack([np.column_stack([s, a]), np.column_stack([s2, np.full(n, 3.0)])])), axis=0)
    Phi = laplace_features(np.column_stack([s, a]), M, bounds)
    b = -(s**2 + a**2)
    a2 = -0.5 * s2  # first policy: a = −0.5 s
    seq, w_prev = [], None
    for _ in range(steps):
        A = Phi - gamma * laplace_features(np.column_stack([s2, a2]), M, bounds)
        pr = P.WeightedSqrtLasso(A, b) if kind == "wsqrt-lasso" else P.SqrtLasso(A, b, lam=lam)
        sol = _quiet(solve, pr, solver="cd", warm_start=w_prev)
        seq.append((A, b, w_prev))
        w_prev = sol.w
        Z = np.column_stack([np.repeat(s2, n_actions), np.tile(grid, n)])
        q = (laplace_features(Z, M, bounds) @ sol.w).reshape(n, n_actions)
        a2 = grid[np.argmax(q, axis=1)]
    return seq


def load_sequence(path) -> list:
    """A captured sequence from an ``.npz`` with ``A{k}``, ``b{k}``, ``w{k}``, ``has_w{k}``, ``n``
    (numeric arrays only: read without pickle)."""
    with np.load(path, allow_pickle=False) as d:
        return [(d[f"A{k}"], d[f"b{k}"], d[f"w{k}"] if bool(d[f"has_w{k}"]) else None) for k in range(int(d["n"]))]


def in_loop(seq, name: str, make=None, repeat: int = 2) -> dict:
    """Per step: Gram time, ``cd`` warm-started (as in the loop) and cold, the ratios to the
    Gram (median over interleaved rounds), the status and the finishing stage.

    As in the loop (``cvxlspi.policy_iteration``, whose ``time_solve`` is the
    :func:`solvers.solve` call alone), the problem is built first and the solve is timed on
    it, the Gram included (a fresh problem forms it inside the solve); the SPICE weights are
    given, as the loop's evaluator gives them from its running column statistics. As the
    loop does, the problem is built with ``copy=False`` on a freshly written ``A`` (the
    evaluator's output; written outside the timing); the construction (the validation of
    ``A``) is timed too, and ``warm_with_problem`` adds it to the warm solve. ``make(A, b,
    copy)`` builds another kind.
    """
    rows = []
    for k, (A, b, w0) in enumerate(seq):
        if make is None:
            wts = P.spice_weights(A)

            def build(A, b, copy, wts=wts):
                return P.WeightedSqrtLasso(A, b, weights=wts, copy=copy)
        else:
            build = make

        def fresh(A=A, b=b):
            return A.copy(), b.copy()
        # Gram and solves interleaved, ratio per round, median over the rounds: on a shared
        # machine a best-of over separate batches compares different loads
        rw, rwp, rc, tg, tw, tc, tm = [], [], [], [], [], [], []
        for _ in range(max(repeat, 3)):
            t_gram, _ = _timed(lambda: A.T @ A, repeat=2)
            Af, bf = fresh()
            t_m, pw = _timed(lambda: build(Af, bf, False), 1)
            t_w, s_w = _timed(lambda: _quiet(solve, pw, solver="cd", warm_start=w0), 1)
            pc = build(*fresh(), False)
            t_c, s_c = _timed(lambda: _quiet(solve, pc, solver="cd"), 1)
            pw = pc = None  # both problems freed before the next round
            rw.append(t_w / t_gram), rwp.append((t_m + t_w) / t_gram), rc.append(t_c / t_gram)
            tg.append(t_gram), tw.append(t_w), tc.append(t_c), tm.append(t_m)
        t_gram, t_w, t_c, t_m = (float(np.median(t)) for t in (tg, tw, tc, tm))
        rows.append(dict(step=k, n=A.shape[0], p=A.shape[1], gram_s=t_gram, problem_s=t_m, warm_s=t_w, cold_s=t_c,
                         warm_over_gram=float(np.median(rw)), warm_with_problem_over_gram=float(np.median(rwp)),
                         cold_over_gram=float(np.median(rc)), warm_status=str(s_w.status),
                         cold_status=str(s_c.status), warm_stage=s_w.info.get("stage"), cold_stage=s_c.info.get("stage"),
                         warm_steps=s_w.iterations, nnz=int(np.count_nonzero(s_w.w)), warm_started=w0 is not None))
    started = [r for r in rows if r["warm_started"]] or rows
    warm = [r["warm_over_gram"] for r in started]
    return dict(sequence=name, steps=rows, median_warm_over_gram=float(np.median(warm)),
                max_warm_over_gram=float(np.max(warm)),
                median_warm_with_problem_over_gram=float(np.median([r["warm_with_problem_over_gram"] for r in started])),
                median_cold_over_gram=float(np.median([r["cold_over_gram"] for r in rows])),
                all_optimal=all(r["warm_status"] == "optimal" and r["cold_status"] == "optimal" for r in rows))


def _print_in_loop(res):
    print(f"\nin-loop: {res['sequence']}")
    print(f"{'step':>4s} {'n x p':>10s} {'gram':>7s} {'build':>7s} {'warm':>7s} {'w/G':>5s} {'(b+w)/G':>7s} {'cold':>7s} "
          f"{'c/G':>5s} {'stage':>12s} {'nnz':>4s} status")
    for r in res["steps"]:
        print(f"{r['step']:4d} {r['n']:5d}x{r['p']:<4d} {r['gram_s']:7.4f} {r['problem_s']:7.4f} {r['warm_s']:7.4f} "
              f"{r['warm_over_gram']:5.2f} {r['warm_with_problem_over_gram']:7.2f} {r['cold_s']:7.4f} "
              f"{r['cold_over_gram']:5.2f} {str(r['warm_stage']):>12s} {r['nnz']:4d} {r['warm_status']}/{r['cold_status']}")
    print(f"median warm cd/Gram {res['median_warm_over_gram']:.2f} (target <= {TARGETS['in_loop_median_cd_over_gram']}), "
          f"max {res['max_warm_over_gram']:.2f} (target <= {TARGETS['in_loop_max_cd_over_gram']}), "
          f"with building the problem {res['median_warm_with_problem_over_gram']:.2f}, "
          f"every step optimal: {res['all_optimal']}", flush=True)


def zero_residual(quick: bool, seed: int = 0) -> list:
    """Square and wide systems with ``b ∈ range(A)`` (LSTD-Q's and n < p): cd vs compressed Clarabel."""
    rng = np.random.default_rng(seed)
    cases = [("square-100 wsqrt", 100, 100, "wsqrt"), ("wide-200x500 sqrt 0.01", 200, 500, "sqrt")]
    if not quick:
        cases += [("square-400 wsqrt", 400, 400, "wsqrt"), ("wide-100x1000 wsqrt", 100, 1000, "wsqrt")]
    rows = []
    for name, n, p, kind in cases:
        A = rng.standard_normal((n, p))
        b = A @ (rng.standard_normal(p) * (rng.random(p) < 0.1)) if n < p else rng.standard_normal(n)

        def make(A=A, b=b, kind=kind):
            if kind == "wsqrt":
                return P.WeightedSqrtLasso(A, b)
            return P.SqrtLasso(A, b, lam=0.01 * float(np.max(np.abs(A.T @ b))) / float(np.linalg.norm(b)))

        t_cd, s_cd = _timed(lambda: _quiet(solve, make(), solver="cd"), 2)
        t_cl, s_cl = _timed(lambda: _quiet(solve, make(), solver="clarabel", formulation="compressed"))
        rows.append(dict(case=name, n=n, p=p, cd_s=t_cd, cd_status=str(s_cd.status), cd_stage=s_cd.info.get("stage"),
                         clarabel_compressed_s=t_cl, clarabel_status=str(s_cl.status),
                         ratio_clarabel_over_cd=t_cl / t_cd,
                         rel_obj_cd_vs_clarabel=(s_cd.objective - s_cl.objective) / abs(s_cl.objective)))
    print(f"\nzero residual: {'case':26s} {'cd':>8s} {'clarabel':>9s} {'cl/cd':>7s} {'dObj':>9s} stage / status")
    for r in rows:
        print(f"{'':15s}{r['case']:26s} {r['cd_s']:8.4f} {r['clarabel_compressed_s']:9.4f} {r['ratio_clarabel_over_cd']:7.1f} "
              f"{r['rel_obj_cd_vs_clarabel']:+9.1e} {r['cd_stage']} / {r['cd_status']} (clarabel {r['clarabel_status']})")
    return rows


_COLD_CHILD = """\
import time; t0 = time.perf_counter()
import numpy, scipy.linalg; t1 = time.perf_counter()
import json, os, resource, sys, warnings, solvers; t2 = time.perf_counter()
import numba; t3 = time.perf_counter()  # (the first solve imports it; timed apart)
from numba.core import event


class Compile(event.Listener):  # seconds numba spends compiling (a load from its cache is not a compile)
    depth, seconds = 0, 0.0

    def on_start(self, e):
        self.depth += 1
        if self.depth == 1:
            self.t = time.perf_counter()

    def on_end(self, e):
        self.depth -= 1
        if self.depth == 0:
            self.seconds += time.perf_counter() - self.t


k = Compile(); event.register('numba:compile', k)
rng = numpy.random.default_rng(0); A = rng.standard_normal((200, 40)); b = rng.standard_normal(200)
with warnings.catch_warnings():
    warnings.simplefilter('ignore')
    solvers.solve(solvers.WeightedSqrtLasso(A, b), 'cd', strategy=STRATEGY)
t4 = time.perf_counter()
J = sys.modules.get('solvers._cd_jit')
used = [f for n, f in vars(J).items() if n in J.__all__ and getattr(f, 'signatures', None)] if J else []
ru = resource.getrusage(resource.RUSAGE_SELF)
print(json.dumps(dict(total_s=t4 - t0, numpy_scipy_import_s=t1 - t0, solvers_import_s=t2 - t1, numba_import_s=t3 - t2,
                      first_solve_s=t4 - t3, compile_s=k.seconds, cpu_s=ru.ru_utime + ru.ru_stime,
                      kernels=sorted(f.__name__ for f in used), load=os.getloadavg()[0],
                      cache_hits=sum(sum(f.stats.cache_hits.values()) for f in used),
                      cache_misses=sum(sum(f.stats.cache_misses.values()) for f in used))))
"""


def cold_start(repeat: int = 3, strategies: tuple = ("auto", "plain")) -> dict:
    """Seconds to the first ``cd`` solve in a new interpreter, as a new user meets it.

    For each strategy (``"auto"``: the active set; ``"plain"``: cyclic CD), one process with
    an empty numba cache (its own ``NUMBA_CACHE_DIR`` in a temporary directory: a fresh
    install, where numba compiles the kernels the solve needs) and ``repeat`` later
    processes on that cache (they load the kernels; the median run is kept). Each run is
    split into importing numpy + scipy.linalg, importing solvers, importing numba and the
    first solve (of which ``compile_s``: numba compiling the kernels); the parts
    add up to the total. ``cpu_s`` is the process' CPU time (less disturbed by the machine's
    load than the wall time, whose 1-minute load average is kept as ``load``),
    ``compiled``/``loaded`` whether the kernels were compiled or loaded from the cache.
    For comparison, the same interpreter importing numpy and scipy.linalg only.

    Returns the totals as ``{strategy}_{fresh,cached}_s`` and
    ``baseline_numpy_scipy_import_s``, the split under ``parts``, the ratios to the baseline
    under ``over_baseline``.
    """
    import os
    import subprocess
    import tempfile

    def child(code, env=None):
        res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
        return res.stdout.strip().splitlines()[-1]

    out, parts = {}, {}
    base = "import time; t0 = time.perf_counter()\nimport numpy, scipy.linalg\nprint(time.perf_counter() - t0)\n"
    out["baseline_numpy_scipy_import_s"] = float(np.median([float(child(base)) for _ in range(repeat)]))
    for strategy in strategies:
        with tempfile.TemporaryDirectory() as cache:  # a fresh install for each: an empty numba cache
            env = {**os.environ, "NUMBA_CACHE_DIR": cache}
            env.pop("NUMBA_DISABLE_JIT", None)
            for when in ("fresh", "cached"):
                runs = [json.loads(child(_COLD_CHILD.replace("STRATEGY", repr(strategy)), env))
                        for _ in range(1 if when == "fresh" else repeat)]
                r = sorted(runs, key=lambda r: r["total_s"])[len(runs) // 2]
                q = {c: r[c] for c in ("numpy_scipy_import_s", "solvers_import_s", "numba_import_s", "compile_s",
                                       "cpu_s", "load", "kernels")}
                q.update(solve_s=r["first_solve_s"], compiled=r["cache_misses"] > 0, loaded=r["cache_hits"] > 0,
                         above_numpy_scipy_s=r["total_s"] - r["numpy_scipy_import_s"])
                parts[f"{strategy}_{when}"] = q
                out[f"{strategy}_{when}_s"] = r["total_s"]
    out["parts"] = parts
    b = out["baseline_numpy_scipy_import_s"]
    out["over_baseline"] = {k: out[f"{k}_s"] / b for k in parts}

    print(f"\ncold start: seconds to the first cd solve in a new process (import numpy + scipy.linalg alone: {b:.2f} s)")
    cols = dict(numpy_scipy_import_s="numpy+scipy", solvers_import_s="solvers", numba_import_s="numba",
                solve_s="first solve", compile_s="(compile)", cpu_s="cpu")
    print(f"  {'':13s} {'total':>6s} {'×base':>6s} " + " ".join(f"{c:>11s}" for c in cols.values()) + "   load")
    for key, q in parts.items():
        strategy, when = key.split("_")
        target = TARGETS["cold_first_solve_s"] if when == "fresh" else TARGETS["warm_process_first_solve_s"]
        cells = " ".join(f"{q[c]:11.3f}" for c in cols)
        how = "compiled" if q["compiled"] else "loaded" if q["loaded"] else "not needed"
        print(f"  {strategy + ' ' + when:13s} {out[key + '_s']:6.2f} {out['over_baseline'][key]:6.2f} {cells} "
              f"{q['load']:6.2f}  (target <= {target} s; kernels {how}: {', '.join(q['kernels']) or '-'})")
    return out


def path_row(A, b, name: str, n_lams: int = 20) -> dict:
    """A ``n_lams``-point path (shared Gram, warm starts) against one solve at the smallest λ."""
    from solvers.path import lam_grid, solve_path

    base = P.Lasso(A, b, lam=1.0)
    lams = lam_grid(base, n_lams=n_lams, ratio=1e-2)
    t_one, s_one = _timed(lambda: _quiet(solve, P.Lasso(A, b, lam=float(lams[-1])), solver="cd"), 2)
    t_path, path = _timed(lambda: _quiet(solve_path, P.Lasso(A, b, lam=1.0), lams, solver="cd"), 2)
    row = dict(case=name, n=A.shape[0], p=A.shape[1], n_lams=n_lams, one_solve_s=t_one, path_s=t_path,
               path_over_one=t_path / t_one, all_optimal=all(s == "optimal" for s in path.statuses))
    row.update(_skglm_path(A, b, lams))
    print(f"\npath ({name}, {n_lams} λ from λmax to 0.01·λmax, lasso): path {t_path:.3f} s, one solve {t_one:.3f} s, "
          f"ratio {row['path_over_one']:.2f} (target <= {TARGETS['path20_over_one_solve']}); all optimal: {row['all_optimal']}"
          + (f"; skglm path {row['skglm_path_s']:.3f} s (cd/skglm {t_path / row['skglm_path_s']:.2f}, target <= "
             f"{TARGETS['pgg_n_cd_over_skglm']})" if "skglm_path_s" in row else ""), flush=True)
    return row


def _skglm_path(A, b, lams) -> dict:
    """skglm's Lasso along the same path (warm starts), if installed: its objective is
    ``‖b − Aw‖²/(2n) + α‖w‖₁``, i.e. ours with ``α = λ/(2n)``."""
    try:
        from skglm import Lasso as SkLasso
    except ImportError:
        return {}
    n = A.shape[0]
    est = SkLasso(alpha=float(lams[0]) / (2 * n), fit_intercept=False, tol=1e-10, warm_start=True, max_iter=1000)

    def run_path():
        objs = []
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for lam in lams:
                est.set_params(alpha=float(lam) / (2 * n))
                est.fit(A, b)
                objs.append(P.Lasso(A, b, lam=float(lam)).objective(est.coef_))
        return objs

    t, objs = _timed(run_path, 1)
    return dict(skglm_path_s=t, skglm_objectives=objs)


#: largest n·p on which the single-instance table runs skglm's weighted sqrt-LASSO
_SKGLM_WSQRT_MAX = 2_000_000


def _skglm_wsqrt(problem):
    try:
        from skglm.experimental.sqrt_lasso import SqrtLasso
    except ImportError:
        return None
    lam = problem.weights
    Xs = problem.A / lam  # column scaling turns the weighted penalty into ‖v‖₁, v = λ ⊙ w
    est = SqrtLasso(alpha=1.0, tol=1e-10, max_iter=1000, fit_intercept=False)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        est.fit(Xs, problem.b)
    t = time.perf_counter() - t0
    w = est.coef_ / lam
    return t, problem.objective(w)


def _case(name, A, b, source, *, stated: bool, skglm: bool, repeat: int, lam_frac: float):
    n, p = A.shape
    # LASSO / ridge λ relative to λ_max = ‖2Aᵀb‖∞ (the smallest λ with w* = 0)
    lam_lasso = lam_frac * float(np.max(np.abs(2.0 * (A.T @ b))))
    row: dict[str, Any] = dict(case=name, n=n, p=p, design=source, lasso_lam=lam_lasso, lasso_lam_frac=lam_frac)
    t_gram, _ = _timed(lambda: A.T @ A, repeat=max(repeat, 3))
    row["gram_s"] = t_gram

    def rec(key, t, sol_or_obj, ref=None):
        obj = sol_or_obj if isinstance(sol_or_obj, float) else sol_or_obj.objective
        row[f"{key}_s"] = t
        row[f"{key}_objective"] = obj
        if not isinstance(sol_or_obj, float):
            row[f"{key}_status"] = str(sol_or_obj.status)
            if "_cd" in key:
                row[f"{key}_sweeps"] = sol_or_obj.iterations
                row[f"{key}_phase"] = sol_or_obj.info.get("phase")
                row[f"{key}_fallback"] = sol_or_obj.info.get("fallback")
                row[f"{key}_gap"] = sol_or_obj.gap

    # weighted sqrt-LASSO (SPICE weights): the thesis' WL1 problem
    W = P.WeightedSqrtLasso
    t, s = _timed(lambda: _quiet(solve, W(A, b), solver="cd"), repeat)
    rec("wsqrt_cd", t, s)
    pc = W(A, b)
    _ = pc.gram
    t, s = _timed(lambda: _quiet(solve, pc, solver="cd"), repeat)
    rec("wsqrt_cd_no_gram", t, s)
    t, s = _timed(lambda: _quiet(solve, W(A, b), solver="clarabel", formulation="compressed"))
    rec("wsqrt_clarabel_compressed", t, s)
    if stated:
        t, s = _timed(lambda: _quiet(solve, W(A, b), solver="clarabel", formulation="stated"))
        rec("wsqrt_clarabel_stated", t, s)
    if skglm and n * p > _SKGLM_WSQRT_MAX:
        row["wsqrt_skglm_skipped"] = (f"n·p = {n * p} > {_SKGLM_WSQRT_MAX:.0e}: skglm's SqrtLasso (ProxNewton, tol 1e-10) "
                                      "ran for more than 10 minutes on cartpole-4100x802")
    elif skglm:
        out = _skglm_wsqrt(W(A, b))
        if out is not None:
            rec("wsqrt_skglm", out[0], float(out[1]))
    # LASSO
    t, s = _timed(lambda: _quiet(solve, P.Lasso(A, b, lam=lam_lasso), solver="cd"), repeat)
    rec("lasso_cd", t, s)
    t, s = _timed(lambda: _quiet(solve, P.Lasso(A, b, lam=lam_lasso), solver="clarabel"))
    rec("lasso_clarabel_compressed", t, s)
    try:
        t, s = _timed(lambda: _quiet(solve, P.Lasso(A, b, lam=lam_lasso), solver="osqp"))
        rec("lasso_osqp", t, s)
    except Exception as exc:  # noqa: BLE001 - optional comparison
        row["lasso_osqp_error"] = repr(exc)
    # ridge: closed form (the Gram solve) as a second floor
    try:
        t, s = _timed(lambda: _quiet(solve, P.Ridge(A, b, lam=lam_lasso), solver="closed-form"), repeat)
        rec("ridge_closed_form", t, s)
    except Exception as exc:  # noqa: BLE001
        row["ridge_closed_form_error"] = repr(exc)
    # ratios and agreement
    ref = row["wsqrt_clarabel_compressed_objective"]
    row["wsqrt_rel_obj_cd_vs_clarabel"] = (row["wsqrt_cd_objective"] - ref) / abs(ref)
    row["ratio_clarabel_compressed_over_cd"] = row["wsqrt_clarabel_compressed_s"] / row["wsqrt_cd_s"]
    if stated:
        row["ratio_clarabel_stated_over_cd"] = row["wsqrt_clarabel_stated_s"] / row["wsqrt_cd_s"]
    if "wsqrt_skglm_s" in row:
        row["ratio_skglm_over_cd"] = row["wsqrt_skglm_s"] / row["wsqrt_cd_s"]
        row["wsqrt_rel_obj_skglm_vs_clarabel"] = (row["wsqrt_skglm_objective"] - ref) / abs(ref)
    row["ratio_cd_over_gram"] = row["wsqrt_cd_s"] / row["gram_s"]
    lref = row["lasso_clarabel_compressed_objective"]
    row["lasso_rel_obj_cd_vs_clarabel"] = (row["lasso_cd_objective"] - lref) / abs(lref)
    row["lasso_ratio_clarabel_over_cd"] = row["lasso_clarabel_compressed_s"] / row["lasso_cd_s"]
    return row


def _quiet(fn, *args, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*args, **kw)


def _cpu_model() -> str | None:
    """The CPU's model name (``/proc/cpuinfo`` on Linux), else ``None``."""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                head, _, value = line.partition(":")
                if head.strip() == "model name":
                    return value.strip()
    except OSError:
        pass
    return None


def _machine() -> dict[str, Any]:
    import importlib

    info: dict[str, Any] = dict(
        python=sys.version.split()[0], platform=platform.platform(), processor=platform.processor(),
        machine=platform.machine(),
    )
    try:
        import os

        info["cpu_count"] = os.cpu_count()
        info["load_average_1_5_15"] = os.getloadavg()  # timings on a shared machine are noisy
    except Exception:  # noqa: BLE001
        pass
    # the ratios to the Gram depend on the CPU (its BLAS speed against the Python around it)
    cpu = _cpu_model()
    if cpu:
        info["cpu_model"] = cpu
    for mod in ("numpy", "scipy", "numba", "cvxpy", "clarabel", "osqp", "skglm", "gymnasium"):
        try:
            info[mod] = importlib.import_module(mod).__version__
        except Exception:  # noqa: BLE001
            info[mod] = None
    try:
        cfg = np.show_config(mode="dicts")
        info["blas"] = cfg.get("Build Dependencies", {}).get("blas", {}).get("name")
    except Exception:  # noqa: BLE001
        pass
    return info


def run(quick: bool = False, seed: int = 0, stated: bool | None = None, skglm: bool = True, repeat: int | None = None,
        sequences=None) -> dict:
    """Run the benchmark and return a JSON-serializable dict (see the module docstring).

    Parameters
    ----------
    quick : bool, default False
        Small designs only (seconds instead of minutes).
    seed : int, default 0
    stated : bool, optional
        Also time Clarabel on the problem as stated (slow: ~45 s at 4100 × 802). Default:
        on for the two main cases unless ``quick``.
    skglm : bool, default True
        Compare with skglm's ``SqrtLasso`` if it is importable (the ``bench`` extra).
    repeat : int, optional
        Best-of repeats for the fast solvers (default 5, quick: 3).
    sequences : list of str, optional
        ``.npz`` files of captured policy-evaluation sequences (:func:`load_sequence`), timed
        in the in-loop table before the generated ones.
    """
    repeat = repeat or (3 if quick else 5)
    t_start = time.perf_counter()
    _warm_jit()
    cases = []
    if quick:
        main = [("lqr-400x101", *lqr_design(400, M=10, seed=seed)),
                ("cartpole-1000x202", *cartpole_design(1000, M=10, seed=seed))]
        series_M = [5, 7]
    else:
        main = [("lqr-2000x401", *lqr_design(2000, M=20, seed=seed)),
                ("cartpole-4100x802", *cartpole_design(4100, M=20, seed=seed))]
        series_M = [7, 10, 14, 20, 28]
    st = (not quick) if stated is None else stated
    for name, A, b, src in main:
        cases.append(_case(name, A, b, src, stated=st or quick, skglm=skglm, repeat=repeat, lam_frac=0.01))
        _print_row(cases[-1])
    series = []
    for M in series_M:
        p = 2 * (M * M + 1)
        A, b, src = cartpole_design(5 * p, M=M, seed=seed)
        row = _case(f"series-{5 * p}x{p}", A, b, src, stated=quick, skglm=False, repeat=repeat, lam_frac=0.01)
        series.append(row)
        _print_row(row)
    # the in-loop sequences (policy iteration, warm starts), captured ones first
    loops = []
    for path in sequences or ():
        loops.append(in_loop(load_sequence(path), f"captured {path}"))
        _print_in_loop(loops[-1])
    if quick:
        gen = [("cartpole BRPI wsqrt 1100x202", lambda: cartpole_pi_sequence(1100, M=10, steps=4, seed=seed), None),
               ("lqr BRPI wsqrt 1000x101", lambda: lqr_pi_sequence(1000, M=10, steps=4, seed=seed), None)]
    else:
        gen = [("cartpole BRPI wsqrt 4400x802", lambda: cartpole_pi_sequence(4400, M=20, steps=8, seed=seed), None),
               ("lqr BRPI wsqrt 2000x401", lambda: lqr_pi_sequence(2000, M=20, steps=6, seed=seed), None),
               ("lqr BRPI sqrt-lasso(0.01) 2000x401",
                lambda: lqr_pi_sequence(2000, M=20, steps=6, kind="sqrt-lasso", seed=seed),
                lambda A, b, copy: P.SqrtLasso(A, b, lam=0.01, copy=copy))]
    for name, build, make in gen:
        loops.append(in_loop(build(), name, make))
        _print_in_loop(loops[-1])
    zr = zero_residual(quick, seed)
    # a path, and p >> n, against skglm when it is installed
    A, b, _ = cartpole_design(1000 if quick else 4100, M=10 if quick else 20, seed=seed)
    paths = [path_row(A, b, f"cartpole-{A.shape[0]}x{A.shape[1]}")]
    rng = np.random.default_rng(seed)
    n, p = (100, 1000) if quick else (100, 5000)
    Aw = rng.standard_normal((n, p))
    bw = Aw[:, :10] @ rng.standard_normal(10) + 0.1 * rng.standard_normal(n)
    paths.append(path_row(Aw, bw, f"p>>n-{n}x{p}"))
    cold = cold_start()
    figures = dict(
        in_loop_median_cd_over_gram=max(r["median_warm_over_gram"] for r in loops),
        in_loop_max_cd_over_gram=max(r["max_warm_over_gram"] for r in loops),
        in_loop_all_optimal=all(r["all_optimal"] for r in loops),
        cold_first_solve_s=max(cold["plain_fresh_s"], cold["auto_fresh_s"]),
        warm_process_first_solve_s=max(cold["plain_cached_s"], cold["auto_cached_s"]),
        path20_over_one_solve=paths[0]["path_over_one"],
        pgg_n_cd_over_skglm=(paths[1]["path_s"] / paths[1]["skglm_path_s"]) if "skglm_path_s" in paths[1] else None,
        clarabel_compressed_over_cd_min=min(c["ratio_clarabel_compressed_over_cd"] for c in cases + series),
    )
    print("\ntargets: " + "; ".join(
        f"{k} = {v if not isinstance(v, float) else round(v, 3)} (target {TARGETS.get(k, '-')})" for k, v in figures.items()))
    return dict(
        benchmark="solvers", quick=quick, seed=seed, machine=_machine(), cases=cases, series=series,
        in_loop=loops, zero_residual=zr, paths=paths, cold_start=cold, targets=TARGETS, figures=figures,
        total_s=time.perf_counter() - t_start,
        notes="times: best-of-repeat wall seconds of solvers.solve on a fresh problem (Gram included), "
        "JIT warmed; ratios use wsqrt (SPICE-weighted sqrt-LASSO) unless prefixed lasso_; in-loop: warm-started "
        "from the previous policy-evaluation step as policy iteration does",
    )


_printed_header = False


def _print_row(r):
    global _printed_header
    if not _printed_header:
        print(f"{'case':22s} {'gram':>7s} {'cd':>7s} {'cd-G':>7s} {'cl.cmp':>7s} {'cl.stat':>8s} {'skglm':>7s} "
              f"{'cl/cd':>7s} {'st/cd':>7s} {'cd/G':>5s} {'dObj cd':>9s} {'lasso cd':>8s} {'osqp':>7s} {'dObj L':>9s}")
        _printed_header = True

    def f(k, fmt="7.3f"):
        v = r.get(k)
        return format(v, fmt) if isinstance(v, (int, float)) and v is not None else "-".rjust(int(fmt.split(".")[0]))
    print(f"{r['case']:22s} {f('gram_s')} {f('wsqrt_cd_s')} {f('wsqrt_cd_no_gram_s')} "
          f"{f('wsqrt_clarabel_compressed_s')} {f('wsqrt_clarabel_stated_s', '8.2f')} {f('wsqrt_skglm_s')} "
          f"{f('ratio_clarabel_compressed_over_cd', '7.1f')} {f('ratio_clarabel_stated_over_cd', '7.0f')} "
          f"{f('ratio_cd_over_gram', '5.2f')} {f('wsqrt_rel_obj_cd_vs_clarabel', '+9.1e')} {f('lasso_cd_s', '8.3f')} "
          f"{f('lasso_osqp_s')} {f('lasso_rel_obj_cd_vs_clarabel', '+9.1e')}", flush=True)


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point: ``cvxlspi bench solvers [--quick] [--out FILE.json]``."""
    from cvxlspi.cli import bench_parser, seed_type
    from cvxlspi.fitting import atomic_path, check_output_path

    ap = bench_parser("solvers", __doc__)
    ap.add_argument("--quick", action="store_true", help="small designs only")
    ap.add_argument("--out", default=None, help="write the results as JSON to this file")
    ap.add_argument("--seed", type=seed_type, default=0, help="seed of the designs, >= 0 (default: 0)")
    ap.add_argument("--no-stated", action="store_true", help="skip Clarabel on the problem as stated (slow)")
    ap.add_argument("--no-skglm", action="store_true", help="skip the optional skglm comparison")
    ap.add_argument("--sequence", action="append", default=[], metavar="FILE.npz",
                    help="a captured sequence of policy-evaluation problems (A{k}, b{k}, w{k}, has_w{k}, n) to time in loop")
    args = ap.parse_args(argv)
    if args.out:  # every input and output before the work
        try:
            check_output_path(args.out, "--out")
        except ValueError as exc:
            ap.error(str(exc))
    for path in args.sequence:
        try:
            load_sequence(path)
        except FileNotFoundError:
            ap.error(f"--sequence must be an existing .npz file, got {path!r} (no such file)")
        except (OSError, KeyError, ValueError, EOFError) as exc:
            ap.error(f"--sequence {path!r} is not a captured sequence (.npz with A0, b0, w0, has_w0, ..., n): "
                     f"{type(exc).__name__}: {exc}")
    res = run(quick=args.quick, seed=args.seed, stated=False if args.no_stated else None, skglm=not args.no_skglm,
              sequences=args.sequence)
    if args.out:
        with atomic_path(args.out) as tmp, open(tmp, "w") as fh:
            json.dump(res, fh, indent=2, default=str)
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
