"""Solver benchmark: Gram floor, ``cd``, Clarabel (stated / compressed), OSQP, closed form, skglm.

Run ``python -m solvers.bench [--quick] [--out FILE.json]``. Everything is measured side
by side in one run on Laplace-basis designs like the thesis' (ERRATA items 16–17):

* ``lqr-2000x401``: 1-D LQR samples, z = [s, a], 20² Laplace sines + constant (401),
  A = Φ(s, a) − γΦ(s', π(s')), b = −(s² + a²) (BRPI form), γ = 0.99;
* ``cartpole-4100x802``: CartPole-v1 random episodes (gymnasium; a seeded synthetic walk
  if gymnasium is missing), inputs [θ, θ̇], 2 actions × (20² + 1) = 802 features,
  A = Φ − γΦ'(non-terminal), b = rewards, γ = 0.95;
* a scaling series p ≈ 100 … 1600 with n = 5p (CartPole-type design, M = 7 … 28).

Times are wall-clock seconds of the whole :func:`solvers.solve` call on a *fresh* problem
(so the Gram matrix — formed once and cached by the problem — is included in ``cd``'s
time; ``cd_no_gram`` is the same solve with the Gram already cached). The numba kernels
are compiled (JIT warm-up) before anything is timed. No timing is asserted anywhere:
this is a benchmark, not a test.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
import warnings
from typing import Any

import numpy as np

from . import _problems as P
from ._registry import solve

__all__ = ["run", "main", "laplace_features", "cartpole_design", "lqr_design"]


# -- designs ------------------------------------------------------------------------------
def laplace_features(X: np.ndarray, M: int, bounds: np.ndarray, constant: bool = True) -> np.ndarray:
    """Laplace eigenfunctions on a box (Solin & Särkkä; ERRATA item 16), product over all dims.

    φ_k(x) = Π_j L_j^(−1/2) sin(π k_j (x_j + L_j)/(2 L_j)), k_j = 1..M, plus a constant.
    """
    X = np.atleast_2d(X)
    n, d = X.shape
    per_dim = []
    for j in range(d):
        k = np.arange(1, M + 1)
        L = bounds[j]
        per_dim.append(np.sin(np.pi * np.outer(X[:, j] + L, k) / (2 * L)) / np.sqrt(L))
    F = per_dim[0]
    for j in range(1, d):
        F = (F[:, :, None] * per_dim[j][:, None, :]).reshape(n, -1)
    return np.hstack([np.ones((n, 1)), F]) if constant else F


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
    if skglm:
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


def run(quick: bool = False, seed: int = 0, stated: bool | None = None, skglm: bool = True, repeat: int | None = None) -> dict:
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
    return dict(
        benchmark="solvers", quick=quick, seed=seed, machine=_machine(), cases=cases, series=series,
        total_s=time.perf_counter() - t_start,
        notes="times: best-of-repeat wall seconds of solvers.solve on a fresh problem (Gram included), "
        "JIT warmed; ratios use wsqrt (SPICE-weighted sqrt-LASSO) unless prefixed lasso_",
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
    """Command-line entry point: ``python -m solvers.bench [--quick] [--out FILE.json]``."""
    ap = argparse.ArgumentParser(prog="python -m solvers.bench", description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="small designs only")
    ap.add_argument("--out", default=None, help="write the results as JSON to this file")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-stated", action="store_true", help="skip Clarabel on the problem as stated (slow)")
    ap.add_argument("--no-skglm", action="store_true", help="skip the optional skglm comparison")
    args = ap.parse_args(argv)
    res = run(quick=args.quick, seed=args.seed, stated=False if args.no_stated else None, skglm=not args.no_skglm)
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(res, fh, indent=2, default=str)
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
