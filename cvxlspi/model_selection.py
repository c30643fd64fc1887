r"""Choosing λ from the data: by the learned policy's return in a model of the batch, or by
K-fold cross-validation by episode of one evaluation step.

``lam="auto"`` (the default of :class:`~cvxlspi.LSPI`)
    Policy iteration runs once per λ of a fixed grid (:func:`auto_lams`), and the run kept
    is the one whose returned policy earns the most in a linear model of the batch
    (:class:`BatchModel`: next state and reward regressed on the LSPI features plus an
    affine term, residual bootstrap noise, termination by the nearest next state), chosen by
    :func:`choose_lambda` (of the runs within one paired standard error of the best, the λ
    nearest the default 1e-6 per sample for ridge, the largest for L1). This
    scores what matters — the greedy policy of the whole iteration over many steps — and
    needs no interaction with the environment.

``lam="cv"``
    At each policy-evaluation step of :class:`~cvxlspi.LSPI` with ``lam="cv"`` (or an
    explicit array of λ), the batch is split into ``n_folds`` folds **by episode**
    (transitions of one episode are never on both sides of a split, so the held-out error
    is not flattered by the strong correlation of consecutive transitions). For every fold
    the evaluation problem is solved on the other folds along a λ path and scored on the
    held-out fold; the λ with the lowest mean held-out error is then used on the whole
    batch.

Criteria (``criterion``)
    With :math:`\delta_i(w) = r_i - c_i^\top w` the sampled TD errors of held-out
    transitions (:math:`c_i = \phi(s_i, a_i) - \gamma m_i \phi(s'_i, \pi(s'_i))`) and
    :math:`\Phi_h` their features:

    ``"projected-bellman"`` (default for ``"lstdq"``) — the held-out mean squared
        projected Bellman error :math:`\|\Pi_h\delta_h\|_2^2 / n_h`, with :math:`\Pi_h` the
        orthogonal projection onto the span of the held-out features :math:`\Phi_h`: the
        MSPBE of the held-out fold, whose minimiser is that fold's own LSTD fixed point, so
        it scores the step by the criterion LSTD-Q itself minimises. A projection has
        norm 1, so poorly excited feature directions are not amplified (the MSPBE with the
        *training* Gram inverse, :math:`\|G_t^{-1/2}\Phi_h^\top\delta_h/n_h\|^2`, is: it
        picked the largest λ of the path on Cart-Pole and balanced nothing), and the noise
        of the next state enters only through its projection.
    ``"bellman"`` (default for ``"brm"``, its own loss) — the mean squared held-out TD
        error :math:`\frac1{n_h}\sum_{i\in h}\delta_i^2`. Under stochastic transitions it
        estimates the Bellman error *plus* :math:`\gamma^2\,\mathrm{Var}[Q(s')\mid s, a]`,
        which rewards flat Q-functions: on the LQR it over-regularizes.
    ``"fixed-point"`` — the held-out LSTD residual :math:`\|\Phi_h^\top\delta_h/n_h\|_2^2`,
        the raw square system's loss. Its scale follows the features (directions the
        held-out features hardly excite cost nothing).

Rule (``rule``)
    ``"min"`` (default): the λ of the lowest mean held-out error; ``"1se"``: the largest λ
    within one standard error of it (more shrinkage).

λ scale
    The folds are solved in the per-sample (``scale="mean"``) form, where λ means the
    same for any number of transitions; with ``scale="sum"`` the path and the chosen λ are
    converted to the unnormalised form of the full batch (:func:`lam_factor`).

Why these defaults
    The criteria, rules and grids were compared on the Cart-Pole protocol of
    ``cvxlspi bench control`` and on the 1-D LQR with the exact quadratic basis; the
    figures are in the benchmark's JSON and the documentation's λ-selection page. In
    short: the held-out error of one evaluation step does not track the quality of the
    greedy policy, the model return of the policy does, so :class:`~cvxlspi.LSPI` defaults
    to ``lam="auto"``; ``"projected-bellman"`` is the only criterion that recovers K* on
    the LQR, hence the CV default; λ = 0 is on the ridge grid and ties go to the default
    λ, because standard tasks need both.
"""

from __future__ import annotations

import numbers
import warnings
from dataclasses import dataclass

import numpy as np

import solvers

from cvxlspi import vocabulary as _vocabulary
from cvxlspi._validation import check_seed
from cvxlspi.batch_model import BatchModel, episode_ids

__all__ = [
    "AUTO_RIDGE_LAMS",
    "BatchModel",
    "CRITERIA",
    "CVResult",
    "LambdaSearch",
    "auto_lams",
    "choose_lambda",
    "paired_std_errors",
    "cross_validate",
    "episode_ids",
    "fold_ids",
    "lam_factor",
    "lambda_path",
]

CRITERIA = ("bellman", "fixed-point", "projected-bellman")
#: the held-out criterion of each evaluation rule (see the module notes for the measurements)
DEFAULT_CRITERION = {"lstdq": "projected-bellman", "brm": "bellman"}
SPLITS = ("episode", "transition")
_CV_KINDS = ("ridge", "lasso", "sqrt-lasso")
_CV_EVALUATIONS = ("lstdq", "brm")
#: default number of λ on the path and ratio λ_min / λ_max
N_LAMS = 20
RIDGE_RATIO = 1e-12
L1_RATIO = 1e-4


@dataclass(frozen=True, eq=False)
class CVResult:
    """The outcome of one cross-validation.

    Attributes
    ----------
    lam : float
        The chosen λ (in the scale of the evaluation data, see :func:`lam_factor`).
    lams : ndarray (L,)
        The path, in decreasing order (same scale as ``lam``).
    errors : ndarray (L,)
        Mean held-out criterion per λ (over folds).
    fold_errors : ndarray (n_folds, L)
    criterion : str
    split : {"episode", "transition"}
        ``"transition"`` only when the batch carries no episode boundaries.
    n_folds : int
    """

    lam: float
    lams: np.ndarray
    errors: np.ndarray
    fold_errors: np.ndarray
    criterion: str
    split: str
    n_folds: int

    @property
    def index(self) -> int:
        """Position of :attr:`lam` on the path."""
        return int(np.argmin(self.errors))


# ----------------------------------------------------------------------------- folds
def check_n_folds(n_folds) -> int:
    if isinstance(n_folds, bool) or not isinstance(n_folds, numbers.Integral):
        raise TypeError(f"cv must be an int >= 2 (the number of folds), got {type(n_folds).__name__} {n_folds!r}")
    if n_folds < 2:
        raise ValueError(f"cv must be an int >= 2 (the number of folds), got {n_folds}")
    return int(n_folds)


def fold_ids(terminated, truncated, n_folds: int = 5, seed: int | None = None):
    """Assign every transition to one of ``n_folds`` folds, by episode.

    Parameters
    ----------
    terminated, truncated : array_like of bool, shape (n,)
        End flags of the batch (:class:`cvxlspi.Transitions`).
    n_folds : int >= 2
    seed : int or None
        None: episode ``j`` goes to fold ``j mod n_folds`` (deterministic, like
        scikit-learn's unshuffled ``KFold``); an int: the episodes are shuffled first with
        ``numpy.random.default_rng(seed)``.

    Returns
    -------
    folds : ndarray of int (n,)
    split : {"episode", "transition"}
        ``"transition"`` when the batch has no episode boundaries (a single trajectory,
        or a batch without flags): the transitions themselves are then the units of the
        split, and the result says so.

    Raises
    ------
    ValueError
        ``n_folds`` larger than the number of episodes (or of transitions).
    """
    n_folds = check_n_folds(n_folds)
    ids = episode_ids(terminated, truncated)
    n = np.asarray(terminated).shape[0]
    if ids is None:
        split, units, n_units = "transition", np.arange(n), n
    else:
        split, units, n_units = "episode", ids, int(ids.max()) + 1
    if n_folds > n_units:
        what = "episodes" if split == "episode" else "transitions (the batch has no episode boundaries)"
        raise ValueError(f"cv={n_folds} folds need at least {n_folds} {what}, got {n_units}; use fewer folds "
                         "or more data")
    order = np.arange(n_units) if seed is None else np.random.default_rng(check_seed(seed)).permutation(n_units)
    fold_of_unit = np.empty(n_units, dtype=np.int64)
    fold_of_unit[order] = np.arange(n_units) % n_folds
    return fold_of_unit[units], split


# ----------------------------------------------------------------------------- λ path
def lam_factor(evaluation: str, regularizer: str, scale: str, n: int) -> float:
    r"""The factor from λ in the per-sample (``"mean"``) form to λ in the data's ``scale``.

    ``"lstdq"`` multiplies (A, b) by N under ``scale="sum"``, ``"brm"`` by √N; a squared
    loss (ridge, lasso) scales by the square of that, a square-root loss by it.

    Parameters
    ----------
    evaluation : {"lstdq", "brm"}
        The evaluation rule.
    regularizer : {"ridge", "lasso", "sqrt-lasso"}
        The regularizer.
    scale : {"mean", "sum"}
        The scale of the evaluation data.
    n : int
        N, the number of transitions.

    Returns
    -------
    float
        1 for ``"mean"``; for ``"sum"``, ``f`` for the square-root loss and ``f²`` for ridge
        and lasso, with ``f = N`` (``"lstdq"``) or ``√N`` (``"brm"``).
    """
    if scale == "mean":
        return 1.0
    f = float(n) if evaluation == "lstdq" else float(np.sqrt(n))
    return f if regularizer == "sqrt-lasso" else f * f


def lambda_path(A, b, regularizer: str, n_lams: int = N_LAMS, ratio: float | None = None) -> np.ndarray:
    r"""A decreasing geometric λ path for a regression on ``(A, b)``.

    ``"lasso"``: from :math:`\lambda_{max} = 2\|A^\top b\|_\infty` (w = 0 optimal above it);
    ``"sqrt-lasso"``: from :math:`\|A^\top b\|_\infty / \|b\|_2`; both down to ``ratio`` =
    1e-4 of it. ``"ridge"`` has no λ_max: from :math:`\sigma_{max}(A)^2`, where shrinkage
    starts to bite, down to 1e-12 of it (LSTD-Q systems are nearly singular, and the useful
    ridge is tiny).

    Parameters
    ----------
    A : array_like, shape (rows, p)
        The regression matrix.
    b : array_like, shape (rows,)
        The target.
    regularizer : {"ridge", "lasso", "sqrt-lasso"}
        The regularizer.
    n_lams : int, default 20
        Number of λ values.
    ratio : float, optional
        Smallest λ over the largest (default: 1e-12 for ridge, 1e-4 for the L1 kinds).

    Returns
    -------
    ndarray, shape (n_lams,)
        The decreasing path (from 1 down to ``ratio`` when ``A`` or ``b`` is zero).

    Raises
    ------
    ValueError
        An unknown ``regularizer``.
    """
    A = np.asarray(A, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if regularizer == "ridge":
        top = float(np.linalg.norm(A, 2)) ** 2
        ratio = RIDGE_RATIO if ratio is None else ratio
    elif regularizer == "lasso":
        top = 2.0 * float(np.max(np.abs(A.T @ b)))
        ratio = L1_RATIO if ratio is None else ratio
    elif regularizer == "sqrt-lasso":
        nb = float(np.linalg.norm(b))
        top = float(np.max(np.abs(A.T @ b))) / nb if nb > 0 else 0.0
        ratio = L1_RATIO if ratio is None else ratio
    else:
        raise ValueError(f"lambda_path: regularizer must be one of {list(_CV_KINDS)}, got {regularizer!r}")
    if not top > 0:
        top = 1.0  # b = 0 or A = 0: any path gives w = 0
    return top * np.logspace(0.0, np.log10(ratio), n_lams)


def check_lams(lam) -> np.ndarray | None:
    """``"cv"`` → None (default path); an array of >= 2 λ >= 0 → sorted decreasing; else named errors."""
    if isinstance(lam, str):
        if lam != "cv":
            raise ValueError(f"lam must be a number >= 0, 'cv', 'auto' or an array of λ to cross-validate, got {lam!r}")
        return None
    try:
        arr = np.asarray(lam, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(f"lam must be a number >= 0, 'cv' or an array of λ, got {type(lam).__name__}") from None
    if arr.ndim != 1 or arr.size < 2:
        raise ValueError(f"an explicit λ path (lam=array) must be 1-D with at least 2 values, got shape {arr.shape}")
    bad = ~np.isfinite(arr) | (arr < 0)
    if bad.any():
        j = int(np.flatnonzero(bad)[0])
        raise ValueError(f"the λ path (lam) must hold finite values >= 0, got lam[{j}] = {float(arr[j])!r}")
    return np.sort(arr)[::-1].copy()


# ----------------------------------------------------------------------------- one CV
def _ridge_path(A, b, lams):
    """Ridge solutions for every λ from one thin SVD of A (λ = 0: minimum-norm least squares)."""
    U, s, Vt = np.linalg.svd(A, full_matrices=False)
    Ub = U.T @ b
    tiny = s[0] * max(A.shape) * np.finfo(float).eps if s.size else 0.0
    s2 = s * s
    out = np.empty((len(lams), A.shape[1]))
    for k, lam in enumerate(lams):
        if lam > 0:
            out[k] = Vt.T @ (s / (s2 + lam) * Ub)
        else:
            inv = np.where(s > tiny, 1.0 / np.where(s > tiny, s, 1.0), 0.0)
            out[k] = Vt.T @ (inv * Ub)
    return out


def _l1_path(A, b, regularizer, lams, solver, options):
    """Warm-started L1 solutions along a decreasing path (``solvers.solve_path`` when available)."""
    cls = solvers.Lasso if regularizer == "lasso" else solvers.SqrtLasso
    path = getattr(solvers, "solve_path", None)
    if path is not None:
        res = path(cls(A, b, lam=float(lams[0])), lams, solver=solver, **options)  # shares the Gram
        return np.array([np.asarray(s.w, dtype=np.float64) for s in res.solutions])
    out = np.empty((len(lams), A.shape[1]))
    w = None
    for k, lam in enumerate(lams):
        w = np.asarray(solvers.solve(cls(A, b, lam=float(lam)), solver=solver, warm_start=w, **options).w)
        out[k] = w
    return out


def _fold_system(Phi, C, r, idx, evaluation):
    n = int(idx.sum())
    if evaluation == "lstdq":
        P = Phi[idx]
        return P.T @ C[idx] / n, P.T @ r[idx] / n
    return C[idx] / np.sqrt(n), r[idx] / np.sqrt(n)


def _held_out_basis(P):
    """Orthonormal basis of the span of the held-out features ``P`` (numerically nonzero singular values)."""
    U, sv, _ = np.linalg.svd(P, full_matrices=False)
    return U[:, sv > sv[0] * max(P.shape) * np.finfo(float).eps] if sv.size else U


def _held_out(W, Phi, C, r, te, criterion, basis=None):
    n_te = int(te.sum())
    if criterion == "bellman":
        R = r[te][None, :] - W @ C[te].T
        return np.mean(R * R, axis=1)
    P = Phi[te]
    R = r[te][None, :] - W @ C[te].T  # (L, n_h) held-out TD errors per λ
    if criterion == "fixed-point":
        D = R @ P / n_te  # Φ_hᵀδ_h / n_h
        return np.sum(D * D, axis=1)
    # projected: onto the span of the held-out features (an orthogonal projection, norm 1)
    U = _held_out_basis(P) if basis is None else basis
    D = R @ U
    return np.sum(D * D, axis=1) / n_te


def cross_validate(Phi, C, rewards, folds, *, evaluation: str = "lstdq", regularizer: str = "ridge",
                   lams=None, criterion: str = "bellman", scale: str = "mean", split: str = "episode",
                   solver="cd", solver_options=None, rule: str = "min", cache: dict | None = None) -> CVResult:
    r"""K-fold cross-validation of λ for one evaluation step.

    Parameters
    ----------
    Phi : ndarray (N, p)
        Features :math:`\phi(s_i, a_i)` of the batch.
    C : ndarray (N, p)
        :math:`\Phi - \gamma\Phi'` for the evaluated policy (masked :math:`\Phi'`).
    rewards : ndarray (N,)
    folds : ndarray of int (N,)
        Fold of every transition (:func:`fold_ids`).
    evaluation : {"lstdq", "brm"}
    regularizer : {"ridge", "lasso", "sqrt-lasso"}
    lams : array_like, optional
        The path, in the data's ``scale`` (default: :func:`lambda_path` of the full
        batch's per-sample system).
    criterion : {"bellman", "fixed-point", "projected-bellman"}, default "bellman"
    scale : {"mean", "sum"}
        Scale of λ (the evaluation data's), see :func:`lam_factor`.
    split : str
        Recorded in the result (:func:`fold_ids` returns it).
    solver, solver_options
        For the L1 kinds (ridge uses one SVD per fold for the whole path).
    rule : {"min", "1se"}, default "min"
        The λ of the smallest mean held-out error, or the largest λ within one standard
        error of it (Hastie et al.).
    cache : dict, optional
        Kept between calls with the same ``Phi`` and ``folds`` (every evaluation step of one
        fit): the held-out projection of each fold, which depends on the features only, is
        computed once.

    Returns
    -------
    CVResult
    """
    if regularizer not in _CV_KINDS:
        raise ValueError(f"lam='cv' needs a regularizer with a λ, one of {list(_CV_KINDS)}, got {regularizer!r}")
    if evaluation not in _CV_EVALUATIONS:
        raise ValueError(f"lam='cv' supports evaluation in {list(_CV_EVALUATIONS)}, got {evaluation!r} "
                         "(the double-sampled system has no per-transition rows to split)")
    if criterion not in CRITERIA:
        raise ValueError(f"criterion must be one of {list(CRITERIA)}, got {criterion!r}")
    folds = np.asarray(folds)
    N = Phi.shape[0]
    factor = lam_factor(evaluation, regularizer, scale, N)
    if lams is None:
        A, b = _fold_system(Phi, C, rewards, np.ones(N, dtype=bool), evaluation)
        lams_mean = lambda_path(A, b, regularizer)
    else:
        lams_mean = np.asarray(lams, dtype=np.float64) / factor
    opts = dict(solver_options or {})
    K = int(folds.max()) + 1
    fold_err = np.empty((K, len(lams_mean)))
    with warnings.catch_warnings():
        # fold solves along the path are a means to an end: convergence is reported for the final solve
        warnings.simplefilter("ignore", solvers.ConvergenceWarning)
        if evaluation == "lstdq":  # the training folds' system is the whole batch's minus the held-out fold's
            G_all, h_all = Phi.T @ C, Phi.T @ rewards
        for f in range(K):
            te = folds == f
            tr = ~te
            if evaluation == "lstdq":
                n_tr = int(tr.sum())
                A, b = (G_all - Phi[te].T @ C[te]) / n_tr, (h_all - Phi[te].T @ rewards[te]) / n_tr
            else:
                A, b = _fold_system(Phi, C, rewards, tr, evaluation)
            W = _ridge_path(A, b, lams_mean) if regularizer == "ridge" else \
                _l1_path(A, b, regularizer, lams_mean, solver, opts)
            basis = None
            if criterion == "projected-bellman" and cache is not None:
                if f not in cache:
                    cache[f] = _held_out_basis(Phi[te])
                basis = cache[f]
            fold_err[f] = _held_out(W, Phi, C, rewards, te, criterion, basis)
    err = fold_err.mean(axis=0)
    err = np.where(np.isfinite(err), err, np.inf)
    k = int(np.argmin(err))  # ties: the first, i.e. the largest λ (the simpler model)
    if rule == "1se":  # the largest λ within one standard error of the minimum (Hastie et al.)
        se = fold_err[:, k].std(ddof=1) / np.sqrt(K) if K > 1 else 0.0
        k = int(np.flatnonzero(err <= err[k] + se)[0])
    elif rule != "min":
        raise ValueError(f"rule must be 'min' or '1se', got {rule!r}")
    lams_out = lams_mean * factor
    return CVResult(lam=float(lams_out[k]), lams=lams_out, errors=err, fold_errors=fold_err,
                    criterion=criterion, split=split, n_folds=K)


# ----------------------------------------------------------------------------- LSPI glue
#: λ of ``LSPI(regularizer="ridge")`` when none is given, per sample (``scale="mean"``): the best
#: fixed λ of the Cart-Pole protocol of ``cvxlspi bench control``, and exact on the LQR.
DEFAULT_RIDGE_LAM = 1e-6


def wants_cv(regularizer: str, lam) -> bool:
    """True when λ is to be cross-validated: ``lam="cv"``, an explicit path, or None for lasso/sqrt-lasso."""
    if lam is None:
        return regularizer in ("lasso", "sqrt-lasso")
    if isinstance(lam, str):
        return lam != "auto"
    return (not isinstance(lam, (numbers.Real, np.floating, np.integer))
                                    and np.ndim(lam) == 1)


def check_cv(regularizer: str, lam, evaluation: str, n_folds, chunk_size=None) -> np.ndarray | None:
    """Validate a cross-validated λ for :class:`~cvxlspi.LSPI`; return the explicit path or None."""
    lams = None if lam is None else check_lams(lam)
    if regularizer not in _CV_KINDS:
        why = "it has no hyper-parameter" if regularizer == "wsqrt-lasso" else "it is unregularized"
        raise ValueError(f"lam={lam!r} needs a regularizer with a λ, one of {list(_CV_KINDS)}; got "
                         f"regularizer={regularizer!r} ({why})")
    shown = "None (cross-validated)" if lam is None else repr(lam)
    if evaluation not in _CV_EVALUATIONS:
        raise ValueError(f"lam={shown} supports evaluation in {list(_CV_EVALUATIONS)}, got {evaluation!r}; "
                         "give lam a number")
    if chunk_size is not None:
        raise ValueError(f"lam={shown} needs the in-memory features, got chunk_size={chunk_size}; give lam a number")
    check_n_folds(n_folds)
    return lams


def wants_auto(regularizer: str, lam) -> bool:
    """True when ``lam="auto"`` asks for a search: the regularizer has a λ (ridge, lasso, sqrt-lasso).

    For ``"none"`` and ``"wsqrt-lasso"`` there is no λ to choose and ``"auto"`` means nothing
    to do, so ``LSPI(basis, regularizer="none")`` works with the default ``lam="auto"``.
    """
    return isinstance(lam, str) and lam == "auto" and regularizer in _CV_KINDS


class LambdaCV:
    """Cross-validation of λ at every evaluation step of one :meth:`LSPI.fit`.

    The folds are drawn once per fit (by episode, :func:`fold_ids`), so every step uses the
    same split and the result is deterministic under ``seed``.
    """

    def __init__(self, data, *, evaluation, regularizer, lams, n_folds, seed, solver, solver_options,
                 criterion=None):
        batch = data.batch
        self.data = data
        self.folds, self.split = fold_ids(batch.terminated, batch.truncated, n_folds, seed)
        self.evaluation, self.regularizer, self.lams = evaluation, regularizer, lams
        self.solver, self.solver_options = solver, solver_options
        self.criterion = DEFAULT_CRITERION[evaluation] if criterion is None else criterion
        self.results: list[CVResult] = []
        self._cache: dict = {}  # held-out projections: the features, hence they, do not change between steps
        if self.split == "transition":
            warnings.warn(f"lam='cv': the batch has no episode boundaries; the {n_folds} folds split transitions, "
                          "not episodes (the held-out error is optimistic for correlated transitions)",
                          UserWarning, stacklevel=3)

    def __call__(self, next_actions) -> CVResult:
        """Cross-validate λ for the policy whose actions at the next states are ``next_actions``."""
        data = self.data
        C = data.Phi - data.gamma * data.next_features(next_actions)
        res = cross_validate(data.Phi, C, data.rewards, self.folds, evaluation=self.evaluation,
                             regularizer=self.regularizer, lams=self.lams, criterion=self.criterion,
                             scale=data.scale, split=self.split, solver=self.solver,
                             solver_options=self.solver_options, cache=self._cache)
        self.results.append(res)
        return res


# ----------------------------------------------------------------------------- iterate selection
SELECT = _vocabulary.SELECT


class BellmanOptimalityResidual:
    r"""In-sample projected Bellman *optimality* residual of an iterate, in reward units.

    .. math::

        \rho(w) = \sqrt{(\Phi^\top d / N)^\top G^{+} (\Phi^\top d / N)}, \qquad
        d = r - (\Phi - \gamma \Phi'_{g(w)})\, w, \qquad G = \Phi^\top \Phi / N,

    where :math:`\Phi'_{g(w)}` holds the features of the *greedy* actions of ``w`` itself at
    the next states. For the iterate :math:`w_k` (the Q of :math:`\pi_{k-1}`) ρ is not zero:
    it measures how far :math:`w_k` is from a projected fixed point of the Bellman
    optimality operator, i.e. how much :math:`w_k` would change if it evaluated its own
    greedy policy. It needs no interaction with the environment, is invariant to an
    invertible re-parametrisation of the features (a common scale for all iterates), and
    does not reward large, badly determined weights the way the raw LSTD residual does.
    """

    def __init__(self, data):
        self.data = data
        G = data.Phi.T @ data.Phi / data.n_samples
        self.Gi = np.linalg.pinv(G, rcond=1e-12, hermitian=True)

    def __call__(self, w, greedy_next_actions) -> float:
        data = self.data
        d = data.rewards - (data.Phi - data.gamma * data.next_features(greedy_next_actions)) @ w
        g = data.Phi.T @ d / data.n_samples
        return float(np.sqrt(max(float(g @ self.Gi @ g), 0.0)))


def select_iterate(rule: str, weights: list, residuals: list, stop_reason: str, cycle: int | None,
                   returns: list | None = None):
    """The iterate LSPI returns under ``select=rule``: ``(weights, iteration or None, note)``.

    Only when policy iteration did not converge (``stop_reason`` ``"cycle"`` or
    ``"max_iter"``) does a rule other than ``"last"`` apply; a converged run returns its
    last iterate under every rule.

    ``"last"``
        The last iterate.
    ``"average"``
        The mean of the weights of the iterates of the detected cycle (its ``cycle``
        last iterates), or of the last half of the iterates when ``max_iter`` stopped the
        run without a cycle: under chattering the last iterate is whichever side of the
        cycle the budget ends on; the mean Q is the same whatever the budget.
    ``"best-residual"``
        The iterate with the lowest :class:`BellmanOptimalityResidual` (ties: the latest).
    ``"model-return"``
        The iterate whose greedy policy earns most in the :class:`BatchModel` of the batch
        (``returns``: per-start returns of each iterate); iterates within one paired
        standard error of the best are tied and the latest of them is kept
        (:func:`choose_lambda` with the last position as reference).
    """
    n = len(weights)
    if rule == "last" or stop_reason not in ("cycle", "max_iter") or n == 1:
        return np.asarray(weights[-1]), n, "last"
    if rule == "average":
        m = int(cycle) if cycle else max(n // 2, 1)
        m = min(m, n)
        return np.mean(np.asarray(weights[-m:]), axis=0), None, f"average of iterations {n - m + 1}..{n}"
    if rule == "best-residual":
        res = np.asarray(residuals, dtype=float)  # one per improved iterate (a failed last solve has none)
        if res.size == 0 or not np.isfinite(res).any():
            return np.asarray(weights[-1]), n, "last"
        best = int(np.flatnonzero(res == np.nanmin(res))[-1])
        return np.asarray(weights[best]), best + 1, f"lowest Bellman optimality residual (iteration {best + 1})"
    if rule == "model-return":
        if not returns or all(r is None for r in returns):
            return np.asarray(weights[-1]), n, "last"
        best = choose_lambda(list(returns), reference=len(returns) - 1)
        return np.asarray(weights[best]), best + 1, f"highest model return (iteration {best + 1})"
    raise ValueError(f"select must be one of {list(SELECT)}, got {rule!r}")


# ----------------------------------------------------------------------------- λ by the policy's return
#: per-sample ridge λ tried by ``lam="auto"``: 0, then one decade apart around the default
AUTO_RIDGE_LAMS = (0.0, 1e-9, 1e-8, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3)
#: number of λ and λ_min / λ_max of the ``lam="auto"`` grid of the L1 kinds
AUTO_L1_LAMS, AUTO_L1_RATIO = 7, 1e-3


def auto_lams(regularizer: str, evaluation: str, scale: str, n: int, A=None, b=None) -> np.ndarray:
    """The λ grid of ``lam="auto"``, decreasing, in the scale of the evaluation data.

    Parameters
    ----------
    regularizer : {"ridge", "lasso", "sqrt-lasso"}
        The regularizer.
    evaluation : {"lstdq", "brm", "brm-double"}
        The evaluation rule (for the scale conversion of ridge).
    scale : {"mean", "sum"}
        The scale of the evaluation data.
    n : int
        N, the number of transitions.
    A, b : ndarray, optional
        The first evaluation system; needed for lasso and sqrt-lasso.

    Returns
    -------
    ndarray
        Ridge: :data:`AUTO_RIDGE_LAMS` (per sample; 0 is unregularized LSTD-Q) converted by
        :func:`lam_factor` (which treats "brm-double" as "brm"). Lasso / sqrt-lasso:
        ``AUTO_L1_LAMS`` values log-spaced from λ_max of ``(A, b)`` (the smallest λ with
        w = 0) down to ``AUTO_L1_RATIO`` · λ_max.
    """
    if regularizer == "ridge":
        return np.array(AUTO_RIDGE_LAMS[::-1]) * lam_factor(evaluation, regularizer, scale, n)
    return lambda_path(A, b, regularizer, n_lams=AUTO_L1_LAMS, ratio=AUTO_L1_RATIO)


def choose_lambda(returns: list, reference: int = 0) -> int:
    """Index of the chosen λ from each run's per-start model returns (None: a failed run).

    ``returns[j]`` belongs to the j-th λ of the grid. The candidates are the runs whose mean
    return is within one standard error of the best one — the error of the *paired*
    difference over the start states (every policy is rolled out from the same starts with
    the same draws) — and of those the one nearest to position ``reference`` on the grid is
    chosen (ties: the earlier position). Returns that differ by less than the model's own
    noise do not decide: the run nearest the reference is kept, e.g. the default
    λ = 1e-6 of ridge, or λ_max's side (the sparsest) of an L1 grid.

    Parameters
    ----------
    returns : list of (ndarray or None)
        Per-start returns of each run.
    reference : int
        The preferred grid position among statistically tied runs.

    Returns
    -------
    int
    """
    means = np.array([-np.inf if r is None else float(np.mean(r)) for r in returns])
    se = paired_std_errors(returns)
    tied = [j for j in range(len(returns)) if returns[j] is not None and means.max() - means[j] <= se[j]]
    return min(tied, key=lambda j: (abs(j - reference), j))


def paired_std_errors(returns: list) -> np.ndarray:
    """Standard error of the mean paired difference between the best run's returns and each run's.

    Parameters
    ----------
    returns : list of (ndarray or None)
        Per-start returns of each run (None: a failed run, error inf).

    Returns
    -------
    ndarray (len(returns),)
        0 for the best run itself.
    """
    means = np.array([-np.inf if r is None else float(np.mean(r)) for r in returns])
    best = returns[int(np.flatnonzero(means == means.max())[0])]
    out = np.full(len(returns), np.inf)
    for j, r in enumerate(returns):
        if r is not None:
            d = np.asarray(best) - np.asarray(r)
            out[j] = float(np.std(d, ddof=1) / np.sqrt(d.size)) if d.size > 1 else 0.0
    return out


@dataclass(frozen=True, eq=False)
class LambdaSearch:
    """The outcome of ``LSPI(lam="auto")``: one policy-iteration run per λ, scored by :class:`BatchModel`.

    Attributes
    ----------
    lam : float
        The chosen λ (highest score; ties: the larger λ).
    lams : ndarray (L,)
        The grid, decreasing, in the scale of the evaluation data.
    scores : ndarray (L,)
        Model return of each run's returned policy (−inf when the run failed, e.g. an
        undefined greedy step).
    std_errors : ndarray (L,)
        Standard error of the paired difference of each run's returns to the best run's
        (:func:`paired_std_errors`); runs with ``max(scores) − scores ≤ std_errors`` are
        tied and the one nearest the reference is kept (:func:`choose_lambda`).
    n_iter : ndarray of int (L,)
        Iterations of each run.
    """

    lam: float
    lams: np.ndarray
    scores: np.ndarray
    std_errors: np.ndarray
    n_iter: np.ndarray

    @property
    def index(self) -> int:
        """Position of :attr:`lam` on the grid."""
        return int(np.flatnonzero(self.lams == self.lam)[0])
