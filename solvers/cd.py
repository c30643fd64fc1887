r"""Coordinate descent for the LASSO and the (weighted) square-root LASSO (registry name ``"cd"``).

The corrected Algorithm 1 of the thesis (§4.3; docs/errata.md, items 8–15), made exact in
every regime by a short sequence of **stages** (:mod:`solvers._cd_stages`), each with one
interface ``stage(state, budget) -> certified`` and run in the declared order of
:data:`PLAN` until one of them certifies the optimum:

1. ``active-set`` — primal active-set (feature-sign) steps on the Gram from the warm start:
   the exact minimizer on a support and sign pattern in closed form (below), from a
   Cholesky factor updated as columns join and leave, and the sign flips of a warm start
   dropped together along the projected arc. Finite, and blind to the conditioning that makes
   cyclic CD crawl; its steps run compiled (:func:`solvers._cd_jit.active_set_run`, on the
   columns of ``A`` when ``p > 2n`` and the Gram is not cached).
2. ``cd`` — working-set coordinate descent with Anderson extrapolation (the compiled
   kernel, celer/skglm style), stopped on the duality gap, with the support finish after
   each accuracy level (``support``).
3. ``basis-pursuit`` — square-root kinds whose optimum interpolates (``b ∈ range(A)``,
   where plain CD stalls, item 14; tried once, as soon as the active set meets a face
   that fits ``b`` or CD stalls): the weighted basis-pursuit LP on HiGHS, its marginals
   the certifying dual point.
4. ``smoothing`` — the same regime by continuation on :math:`\sqrt{\|r\|^2+\mu^2}`.
5. ``active-set`` again, from the best point so far, then ``cd`` with what is left.

* **Coordinate step.** The closed-form minimizer of
  :math:`x \mapsto \|\tilde b_i - c_i x\|_2 + \lambda_i|x|` with all its edge cases
  (:func:`coordinate_minimizer`, item 11), applied cyclically with the incremental updates
  of η = ‖b − Aw‖² and ζ = Aᵀ(b − Aw) (items 12–13). For the LASSO: soft-thresholding.
* **Support finish.** With support ``S`` and signs ``s``,
  :math:`\min_{w_S} \|b - A_S w_S\| + (\lambda_S\odot s)^\top w_S` has the closed form
  :math:`w_S = x_{LS} - \frac{\beta}{\sqrt{1-\nu^2}}\,G_{SS}^{-1}(\lambda_S\odot s)`,
  :math:`x_{LS} = G_{SS}^{-1}A_S^\top b`, :math:`\nu^2 = c^\top G_{SS}^{-1}c`,
  :math:`\beta = \|b - A_S x_{LS}\|` (LASSO: :math:`G_{SS}^{-1}(A_S^\top b - c/2)`). A step
  that would flip a sign is cut at the first zero crossing.
* **Stopping.** On the duality gap (item 15, as in celer), never on ``max|Δw|``. Every
  candidate is certified on ``A`` itself with the formula of :func:`solvers.certificate`.

Status ``optimal`` means ``certificate(problem, w) ≤ tol · objective(w)`` (a *relative*
duality gap; default ``tol = 1e-10``), the rule :func:`solvers.solve` applies to the
tolerance declared in ``info["tol"]``. When the gap is above that but below the rounding
floor of the certificate itself (``info["certificate_floor"]``; only reachable with tiny
uniform λ on columns scaled over many orders) the status is ``optimal_inaccurate``.
Otherwise it is ``max_iter``, a :class:`~solvers.ConvergenceWarning` is issued and the best
iterate is returned. ``w`` has exact zeros off its support whichever stage finished.

``"cd"`` never calls a general-purpose conic solver; ``"cd+clarabel"``
(:class:`solvers._composite.CDThenClarabel`) adds Clarabel as a last resort.

References
----------
Thesis §4.3, eqs. (4.8)–(4.28), Algorithm 1; docs/errata.md, items 8–15.
Massias, Gramfort, Salmon, "Celer: a fast solver for the Lasso with dual extrapolation", ICML 2018.
Bertrand et al., "Beyond L1: faster and better sparse models with skglm", NeurIPS 2022.
Lee, Battle, Raina, Ng, "Efficient sparse coding algorithms", NIPS 2006.
"""

from __future__ import annotations

import time
import warnings
from typing import Any

import numpy as np

from . import _cd_stages as stages
from ._base import BaseSolver
from ._certificate import certificate_scale, evaluate
from ._exceptions import ConvergenceWarning
from ._polish import least_squares
from ._validation import check_options, check_real
from ._problems import Problem
from ._solution import Solution, Status

__all__ = ["CoordinateDescent", "coordinate_minimizer", "PLAN"]

_STRATEGIES = ("auto", "plain")


def _kernels():
    """The compiled kernels, imported on first use (numba's cache loads them, or compiles them once)."""
    from . import _cd_jit

    return _cd_jit


_BLAS = None


def _one_blas_thread():
    """Single-threaded BLAS/LAPACK for the stages (a context manager).

    The stages factor and solve many small support systems, where a threaded LAPACK
    spends more on synchronisation than on arithmetic (far more on a loaded machine). The
    Gram itself is formed before, with the caller's threads.
    """
    global _BLAS
    if _BLAS is None:
        from threadpoolctl import ThreadpoolController

        _BLAS = ThreadpoolController()
    return _BLAS.limit(limits=1, user_api="blas")


def _as_budget(n: int, p: int) -> int:
    """Active-set steps per entry: a few per coordinate of the largest possible support.

    The stage is finite and exact, and one step costs about one CD sweep; on nearly
    interpolating problems with large supports it needs several steps per final nonzero
    from a cold start, where CD makes no progress at all.
    """
    return 8 * min(n, p) + 20


#: the stages of strategy ``"auto"``: (name, stage, budget(n, p) or None for "what is left")
PLAN = (
    ("active-set", stages.active_set, _as_budget),
    ("basis-pursuit", stages.basis_pursuit, lambda n, p: 1),  # if the active set met r = 0
    ("cd", stages.kernel_cd, lambda n, p: 4000),
    ("basis-pursuit", stages.basis_pursuit, lambda n, p: 1),  # if CD stalled (once per solve)
    ("smoothing", stages.smoothing, lambda n, p: 2000),
    ("active-set", stages.active_set, _as_budget),
    ("cd", stages.kernel_cd, None),  # what is left of max_iter
)


def coordinate_minimizer(alpha, beta, g, lam):
    r"""Closed-form minimizer of one coordinate of the square-root LASSO (docs/errata.md, item 11).

    .. math::
        \hat x = \arg\min_x \sqrt{\alpha - 2 g x + \beta x^2} + \lambda |x|,
        \qquad \alpha = \|\tilde b\|^2,\ \beta = \|c\|^2,\ g = c^\top \tilde b,

    i.e. :math:`\arg\min_x \|\tilde b - c x\|_2 + \lambda|x|` (thesis eqs. 4.13–4.20).

    Parameters
    ----------
    alpha, beta, g, lam : float or array_like
        ``α ≥ 0``, ``β ≥ 0``, ``g`` real, ``λ ≥ 0`` (arrays are broadcast together).
        By Cauchy–Schwarz ``g² ≤ αβ``; a slightly negative ``αβ − g²`` (round-off) is
        clipped at 0.

    Returns
    -------
    float or ndarray
        :math:`\hat x = \mathrm{sign}(g)\,\max\!\big(0,\ |g|/\beta - (\lambda/\beta)\sqrt{(\alpha\beta-g^2)/(\beta-\lambda^2)}\big)`,
        and 0 when :math:`\alpha\lambda^2 \ge g^2` (item 10; this includes
        :math:`\beta \le \lambda^2`) or :math:`\beta = 0` (zero column).

    Raises
    ------
    TypeError
        A non-numeric argument.
    ValueError
        Non-finite values, or ``alpha``, ``beta`` or ``lam`` negative.

    Examples
    --------
    >>> round(coordinate_minimizer(5, 2, 3, 0.5), 10)
    1.3110177635
    >>> coordinate_minimizer(9, 1, 3, 0.5)   # exact fit: g/β
    3.0
    """
    names = ("alpha", "beta", "g", "lam")
    vals = (alpha, beta, g, lam)
    if all(np.ndim(v) == 0 for v in vals):
        a, b_, gg, l_ = (check_real(v, n, low=None if n == "g" else 0) for v, n in zip(vals, names))
        out = np.empty(1)
        _kernels().cmin_sqrt_array(np.array([a]), np.array([b_]), np.array([gg]), np.array([l_]), out)
        return float(out[0])
    arrs = []
    for v, n in zip(vals, names):
        try:
            arr = np.asarray(v, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise TypeError(f"{n} must be a real number or array, got {type(v).__name__}") from exc
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{n} must contain only finite values, got NaN/inf")
        if n != "g" and np.any(arr < 0):
            raise ValueError(f"{n} must be >= 0, got minimum {arr.min():g}")
        arrs.append(arr)
    try:
        bc = np.broadcast_arrays(*arrs)
    except ValueError as exc:
        raise ValueError(f"alpha, beta, g, lam must broadcast together, got shapes {[a.shape for a in arrs]}") from exc
    shape = bc[0].shape
    flat = [np.array(x, dtype=np.float64).ravel() for x in bc]  # fresh writable copies: one kernel type
    out = np.empty(flat[0].size)
    _kernels().cmin_sqrt_array(*flat, out)
    return out.reshape(shape)


class CoordinateDescent(BaseSolver):
    r"""Coordinate descent (``"cd"``) for ``lasso``, ``sqrt-lasso``, ``wsqrt-lasso``, in stages.

    Parameters
    ----------
    tol : float, default 1e-10
        Relative duality-gap tolerance: ``optimal`` means
        ``certificate(problem, w) ≤ tol · objective(w)`` (hence
        ``objective(w) − objective(w*) ≤ tol/(1 − tol) · objective(w*)``).
    max_iter : int, default 10000
        Budget of work units shared by the stages: a coordinate sweep (one pass over the
        current working set), an active-set step, an LP solve.
    strategy : {"auto", "plain"}, default "auto"
        ``"auto"``: the stages of :data:`PLAN` (exact in every regime). ``"plain"``: the
        corrected Algorithm 1 only — full cyclic sweeps stopped on the duality gap, kept to
        demonstrate item 14 of docs/errata.md: at a zero residual it stalls above the
        optimum and honestly reports ``max_iter``.
    verbose : bool, default False
        Print one line per stage.

    Every option can also be given per call: ``solvers.solve(p, "cd", tol=1e-8)``.

    Notes
    -----
    Square-root kinds: :math:`\min_w \|b - Aw\|_2 + \sum_i \lambda_i |w_i|`; LASSO:
    :math:`\min_w \|b - Aw\|_2^2 + \sum_i \lambda_i|w_i|`. The stages work on the cached
    Gram statistics of :attr:`Problem.gram` (when ``p > 2n`` and the Gram is not cached, the
    active set reads the columns of ``A`` instead, and cyclic CD forms the Gram only if it
    runs); ``A`` itself is used a few times per solve
    (matrix-vector products) for the support finish and the certificates, where the Gram's
    cancellation ``bb − 2wᵀAtb + wᵀGw`` would limit the accuracy to about √eps·‖b‖.

    ``solution.info`` holds ``stage`` (the stage that certified the optimum, or whose point
    is returned), ``steps`` (work units per stage), ``mu`` (last smoothing level, 0 if
    none), ``support_size``, ``dual`` (the certifying dual point, if not the
    residual-based one), ``tol`` and ``history``.
    """

    name = "cd"
    kinds = frozenset({"lasso", "sqrt-lasso", "wsqrt-lasso"})

    def __init__(self, *, tol: float = 1e-10, max_iter: int = 10000, strategy: str = "auto", verbose: bool = False):
        self.options = self._validate(dict(tol=tol, max_iter=max_iter, strategy=strategy, verbose=verbose))

    @property
    def tol(self) -> float:
        """The declared tolerance (see :class:`solvers.Solver`)."""
        return self.options["tol"]

    #: the options' kinds and bounds, checked as OSQP's and Clarabel's are (:func:`check_options`)
    SPEC: dict[str, tuple] = {
        "tol": ("float", (">", 0.0), ("<", 1.0)),
        "max_iter": ("int", (">=", 1), None),
        "verbose": ("bool", None, None),
    }

    @classmethod
    def _validate(cls, opts: dict[str, Any]) -> dict[str, Any]:
        check_options(cls.name, opts, cls.SPEC)
        if opts["strategy"] not in _STRATEGIES:
            raise ValueError(f"[{cls.name}] option strategy must be one of {_STRATEGIES}, got {opts['strategy']!r}")
        return dict(tol=float(opts["tol"]), max_iter=int(opts["max_iter"]), strategy=opts["strategy"],
                    verbose=bool(opts["verbose"]))

    def __repr__(self) -> str:
        o = self.options
        return f"CoordinateDescent(tol={o['tol']:g}, max_iter={o['max_iter']}, strategy={o['strategy']!r})"

    def solve(self, problem: Problem, *, warm_start=None, **options: Any) -> Solution:
        """Solve ``problem``; see the class docstring for the options and the statuses."""
        unknown = set(options) - set(self.options)
        if unknown:
            raise TypeError(f"unknown option(s) {sorted(unknown)} for solver 'cd'; expected some of {sorted(self.options)}")
        if not isinstance(problem, Problem):
            raise TypeError(f"problem must be a solvers.Problem, got {type(problem).__name__}")
        if not self.supports(problem):
            raise ValueError(f"solver 'cd' supports {sorted(self.kinds)} problems, got {problem.kind!r}")
        opts = self._validate({**self.options, **options})
        t0 = time.perf_counter()
        if warm_start is not None:
            warm_start = problem._check_w(warm_start, "warm_start")
        st = stages.State(problem, warm_start, opts["tol"], opts["max_iter"], opts["verbose"])
        spent: dict[str, int] = {}
        with _one_blas_thread():
            finished = _drive(st, opts["strategy"], spent)
            if finished:
                _exact_zeros(st)
        status, raw, floor = _status(st, finished, opts)
        F, w, dual, gap, stage = st.best
        info = dict(
            stage=stage, steps=spent, mu=getattr(st, "mu_last", 0.0), support_size=int(np.count_nonzero(w)),
            history=st.history, strategy=opts["strategy"], certificate_floor=floor, tol=opts["tol"],
        )
        if dual is not None:
            info["dual"] = dual
        return Solution(
            w=w, objective=F, status=status, solver=self.name, iterations=st.steps, gap=gap,
            solve_time=time.perf_counter() - t0, raw_status=raw, info=info,
        )


def _drive(st: stages.State, strategy: str, spent: dict) -> bool:
    """Run the stages of :data:`PLAN` (or plain CD) until one certifies; True if one did."""
    if st.bb == 0.0:  # b = 0: w = 0 is optimal with objective 0
        st.w = np.zeros(st.p)
        return st.consider(st.w, None, "trivial")
    if not np.any(st.lam > 0):  # nothing penalized (λ = 0): a least-squares problem, solved by SVD
        w = least_squares(st.problem)
        if w is not None:
            st.w = w
            if st.consider(w, None, "least-squares"):
                return True
    plan = (("cd", lambda s, budget: stages.plain_cd(s, budget), None),) if strategy == "plain" else PLAN
    # the start point (w = 0 at λ ≥ λ_max, or a warm start at the optimum): screened by its
    # Gram gap, certified on A only when that is small. The active set screens it itself
    # (its first step reaches the face's minimum, its second checks the KKT conditions), so
    # it is screened here only when another stage comes first.
    if plan[0][1] is not stages.active_set:
        zeta, eta = st.zeta_eta(st.w)
        gap, F = stages.gram_gap(eta, zeta, st.w, st.lam, 0.0, st.sqrt)
        if gap <= 0.5 * st.tol * F and st.consider(st.w, None, "start"):
            return True
    n, p = st.problem.shape
    last = "start"
    for name, stage, budget in plan:
        left = st.left()
        if left <= 0:
            break
        before = st.steps
        ok = stage(st, left if budget is None else min(left, budget(n, p)))
        spent[name] = spent.get(name, 0) + st.steps - before
        if ok:
            return True
        last = name if st.steps > before else last
        if st.best is not None and st.best[3] <= _certificate_floor(st, st.best[1], st.best[0]):
            # the best point is certified down to the rounding floor of the certificate itself:
            # the later stages cannot resolve more (optimal_inaccurate), only spend the budget
            st.history.append(dict(stage=name, stopped="at the certificate floor"))
            st.log(f"{name}: the best point's certificate is at its rounding floor; stopping")
            break
    st.consider(st.w, None, last)  # the current iterate competes with the best certified point
    return False


def _exact_zeros(st: stages.State) -> None:
    """Round the certified point's negligible entries (``|wᵢ|‖aᵢ‖ ≤ 1e-12·max``, e.g. left by
    the smoothing continuation) to exact zeros, if the rounded point is still certified."""
    F, w, dual, gap, stage = st.best
    mag = np.abs(w) * np.sqrt(np.maximum(st.diag, 0.0))
    tiny = (w != 0) & (mag <= 1e-12 * float(mag.max(initial=0.0)))
    if np.any(tiny):
        w2 = np.where(tiny, 0.0, w)
        F2, gap2 = evaluate(st.problem, w2, dual)
        if gap2 <= st.tol * certificate_scale(st.problem, F2):
            st.best = (F2, w2, dual, gap2, stage)


def _certificate_floor(st: stages.State, w, F) -> float:
    """Rounding floor of the certificate itself (≈ what it cannot resolve below).

    The dual point is scaled by ``ratio = maxᵢ |aᵢᵀr|/λᵢ``. In floating point ``r = b − Aw``
    carries an error of about ``eps·(‖b‖ + Σⱼ|wⱼ|‖aⱼ‖)``, so ``aᵢᵀr`` is off by
    ``δᵢ ≈ eps·‖aᵢ‖(‖b‖ + Σⱼ|wⱼ|‖aⱼ‖)`` and the ratio by ``maxᵢ δᵢ/λᵢ`` — relative to its
    optimal value ``‖r‖`` (square-root kinds) or ``1/2`` (LASSO). The gap moves by the dual
    value times that relative error: negligible for SPICE weights, not for a tiny uniform
    λ on columns over many orders, or for a LASSO whose optimum nearly interpolates.
    """
    lam = st.lam
    pos = lam > 0
    if not np.any(pos):
        return 0.0
    eps = np.finfo(float).eps
    norms = np.sqrt(np.maximum(st.diag, 0.0))
    nr = float(np.linalg.norm(st.problem.residual(w)))
    q = float(np.max(norms[pos] / lam[pos])) * (np.sqrt(st.bb) + float(norms @ np.abs(w)))
    if st.sqrt and not nr > 1e-6 * np.sqrt(st.bb):
        return 16.0 * eps * F * max(1.0, float(np.max(norms[pos] / lam[pos])))
    scale = nr if st.sqrt else 0.5
    return 4.0 * F * max(eps * q / scale, 4.0 * eps)


def _status(st: stages.State, certified: bool, opts) -> tuple[Status, str, float]:
    F, w, dual, gap, stage = st.best
    if certified or gap <= st.tol * certificate_scale(st.problem, F):
        return Status.OPTIMAL, "converged", 0.0
    floor = _certificate_floor(st, w, F)
    if gap <= floor:
        return Status.OPTIMAL_INACCURATE, "certificate_floor", floor
    why = "max_iter" if st.left() <= 0 else "not_certified"
    hint = (
        "the residual is (nearly) zero — plain cyclic CD stalls there (docs/errata.md, item 14); use strategy='auto'"
        if opts["strategy"] == "plain"
        else "increase max_iter, loosen tol, or use solver='cd+clarabel'"
    )
    warnings.warn(
        f"CoordinateDescent did not certify optimality: relative duality gap {gap / max(F, 1e-300):.2e} > "
        f"tol={st.tol:g} after {st.steps} work units (max_iter={opts['max_iter']}); returning the best iterate ({hint})",
        ConvergenceWarning,
        stacklevel=4,
    )
    return Status.MAX_ITER, why, floor
