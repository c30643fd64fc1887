"""Problem types: *what* is minimized, independent of *how*.

Every problem is a regression on a pair ``(A, b)`` with ``A`` of shape (n, p) (n rows =
samples or equations, p columns = features) and ``b`` of length n. The problems are
immutable; their arrays are read-only float64 copies (with ``copy=False``, a C-contiguous
float64 input is used as it is and made read-only instead).
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from ._validation import as_real_array, check_real
from ._model import Kind, L1Penalty, Loss, NoPenalty, NormLoss, Penalty, RidgePenalty, SquaredLoss

__all__ = [
    "Problem",
    "LeastSquares",
    "Ridge",
    "Lasso",
    "SqrtLasso",
    "WeightedSqrtLasso",
    "Gram",
    "Precomputed",
    "precompute",
    "spice_weights",
]


def _column_squares(arr: np.ndarray) -> np.ndarray:
    """``Σᵢ aᵢⱼ²`` per column (:func:`spice_weights` squares and sums the same way)."""
    return np.einsum("ij,ij->j", arr, arr)


def column_squares(problem: Problem) -> np.ndarray:
    """The column sums of squares of ``problem.A`` (read-only), from its :class:`Precomputed`."""
    return problem.precomputed.column_squares


def _as_matrix(A, name: str = "A", copy: bool = True) -> tuple[np.ndarray, float]:
    """``A`` as a read-only float64 copy (``copy=False``: ``A`` itself when it is a
    C-contiguous float64 array, made read-only), and ``‖A‖_F²``.

    One pass over ``A`` (a BLAS dot product of the copy with itself) checks finiteness: a
    NaN or an infinity makes the sum of squares NaN or inf. A non-finite sum can also be an
    overflow of finite entries (``|aᵢⱼ| > 1e154``): only then is ``A`` itself checked,
    entry by entry.
    """
    arr = _own(A) if not copy else None
    if arr is None:
        arr = as_real_array(A, name, "a 2-D array")
    if arr.ndim != 2:
        raise ValueError(f"{name} must be 2-D of shape (n, p), got an array with shape {arr.shape}")
    if arr.shape[0] == 0 or arr.shape[1] == 0:
        raise ValueError(f"{name} must have at least one row and one column, got shape {arr.shape}")
    flat = arr.reshape(-1)  # the copy is C-contiguous: a view
    with np.errstate(over="ignore", invalid="ignore"):  # an overflow is checked below
        sumsq = float(flat @ flat)
    if not math.isfinite(sumsq):
        bad = int(np.size(arr) - np.count_nonzero(np.isfinite(arr)))
        if bad:
            raise ValueError(f"{name} must contain only finite values, got {bad} NaN/inf entries")
    arr.flags.writeable = False
    return arr, sumsq


def _own(x) -> np.ndarray | None:
    """``x`` itself if it can be used without a copy (a C-contiguous float64 ndarray), else None."""
    if type(x) is np.ndarray and x.dtype == np.float64 and x.flags.c_contiguous:
        return x
    return None


def _as_vector(b, length: int, name: str, what: str, copy: bool = True) -> np.ndarray:
    arr = _own(b) if not copy else None
    if arr is None:
        arr = as_real_array(b, name, "a 1-D array")
    if arr.ndim != 1:
        raise ValueError(f"{name} must be 1-D of length {length} ({what}), got an array with shape {arr.shape}")
    if arr.shape[0] != length:
        raise ValueError(f"{name} must have length {length} ({what}), got length {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must contain only finite values, got NaN/inf")
    arr.flags.writeable = False
    return arr


def _as_lam(lam, name: str = "lam") -> float:
    return check_real(lam, name, low=0)


def _ro(arr: np.ndarray) -> np.ndarray:
    arr.flags.writeable = False
    return arr


def spice_weights(A) -> np.ndarray:
    """SPICE weights ``λᵢ = ‖aᵢ‖₂ / √n`` of the weighted square-root LASSO.

    Parameters
    ----------
    A : array_like of shape (n, p)

    Returns
    -------
    ndarray of shape (p,)

    Notes
    -----
    n is the number of **rows** (docs/errata.md item 8, Algorithm 1 line 2). The weighted
    problem is then invariant to column scaling: ``A → A·diag(s)`` gives ``w → w/s``.
    """
    A = np.asarray(A, dtype=np.float64)
    return _spice_from(_column_squares(A), A.shape[0], A)


def _spice_from(colsq: np.ndarray, n: int, A: np.ndarray) -> np.ndarray:
    norms = np.sqrt(colsq)
    # a sum of squares that overflowed (|aᵢⱼ| > 1e154) or lost its digits below the normal
    # range: those columns' norms by scaling them to a largest entry of 1 first
    bad = ~np.isfinite(norms) | (norms < 1e-150)
    if bad.any():
        sub = A[:, bad]
        s = np.max(np.abs(sub), axis=0)
        s = np.where(s > 0, s, 1.0)
        norms = norms.copy()
        norms[bad] = s * np.sqrt(_column_squares(sub / s))
    return norms / np.sqrt(n)


@dataclass(frozen=True, eq=False)
class Gram:
    """Sufficient statistics of ``‖b − Aw‖²`` for Gram-based solvers.

    ``G = AᵀA`` (p × p), ``Atb = Aᵀb`` (p,), ``bb = bᵀb``, ``n`` rows.
    """

    G: np.ndarray
    Atb: np.ndarray
    bb: float
    n: int


class Precomputed:
    """The statistics of one pair ``(A, b)``, shared by every problem built on it.

    Create it with :func:`precompute` and hand it to the problems that share ``A`` and
    ``b`` (``solvers.Lasso(A, b, lam=λ, precomputed=pre)`` for every λ of a grid); a
    problem built without one makes its own. Each statistic is computed on first use and
    then kept here, nowhere else: the problems stay immutable, and what has been computed
    is visible (:meth:`computed`) and freed with this object. :func:`solvers.solve_path`
    shares the first problem's object along the path. Besides the Gram and the column norms,
    the solvers keep their own statistics here through :meth:`get` (the QR of
    :mod:`solvers._compress`, the column statistics of ``cd``).

    Attributes
    ----------
    A : ndarray of shape (n, p)
        Read-only float64 (validated once, here).
    b : ndarray of shape (n,)
        Read-only float64.
    sumsq : float
        ``‖A‖_F²``, from the validation pass.
    """

    def __init__(self, A, b, *, copy: bool = True):
        if not isinstance(copy, (bool, np.bool_)):
            raise TypeError(f"copy must be a bool, got {type(copy).__name__} {copy!r}")
        # a problem built on the caller's own arrays (not only on .A and .b) shares this object;
        # weak references, so that a copied input is not kept alive beside its copy
        self._given = (_weak(A), _weak(b))
        self.A, self.sumsq = _as_matrix(A, "A", bool(copy))
        self.b = _as_vector(b, self.A.shape[0], "b", "the number of rows of A", bool(copy))
        self._store: dict = {}

    def _is_for(self, A, b) -> bool:
        given_A, given_b = (None if r is None else r() for r in self._given)
        return (A is self.A or (given_A is not None and A is given_A)) and \
            (b is self.b or (given_b is not None and b is given_b))

    def computed(self) -> tuple[str, ...]:
        """Names of the statistics computed so far (e.g. ``("gram",)``; private memos left out)."""
        return tuple(k for k in self._store if not k.startswith("_"))

    def get(self, name: str, factory):
        """The statistic ``name``, computed by ``factory()`` on first use (for the solvers' own statistics)."""
        try:
            return self._store[name]
        except KeyError:
            value = self._store[name] = factory()
            return value

    @property
    def gram(self) -> Gram:
        """:class:`Gram` statistics ``AᵀA``, ``Aᵀb``, ``bᵀb``."""
        return self.get("gram", self._gram)

    @property
    def column_squares(self) -> np.ndarray:
        """``Σᵢ aᵢⱼ²`` per column, read-only."""
        return self.get("column_squares", lambda: _ro(_column_squares(self.A)))

    def _gram(self) -> Gram:
        A, b = self.A, self.b
        G = A.T @ A
        # numpy computes AᵀA by BLAS syrk and copies one triangle into the other, so G is
        # exactly symmetric; a product by gemm instead (another numpy) would differ from its
        # transpose in rounding almost everywhere, which three rows and columns reveal at
        # O(p) cost instead of the O(p²) of comparing G with Gᵀ
        p = G.shape[0]
        if not all(np.array_equal(G[i], G[:, i]) for i in {0, p // 2, p - 1}):
            G = 0.5 * (G + G.T)
        G.flags.writeable = False
        Atb = A.T @ b
        Atb.flags.writeable = False
        return Gram(G=G, Atb=Atb, bb=float(b @ b), n=A.shape[0])

    def __repr__(self) -> str:
        n, p = self.A.shape
        return f"Precomputed(n={n}, p={p}, computed={list(self.computed())})"


def _weak(x):
    try:
        return weakref.ref(x)
    except TypeError:  # lists and scalars: no identity to share by
        return None


def precompute(A, b, *, copy: bool = True) -> Precomputed:
    """The shared statistics object of ``(A, b)``: validate once, compute on first use.

    Parameters
    ----------
    A : array_like of shape (n, p)
    b : array_like of shape (n,)
    copy : bool, default True
        As for the problems: with False, C-contiguous float64 arrays are used as they are
        (and made read-only).

    Returns
    -------
    Precomputed
        Pass it as ``precomputed=`` to every problem on ``(A, b)``.

    Examples
    --------
    >>> import numpy as np, solvers
    >>> rng = np.random.default_rng(0)
    >>> A, b = rng.standard_normal((50, 5)), rng.standard_normal(50)
    >>> pre = solvers.precompute(A, b)
    >>> sols = [solvers.solve(solvers.Lasso(A, b, lam=lam, precomputed=pre), "cd") for lam in (1.0, 0.1)]
    >>> "gram" in pre.computed()
    True
    """
    return Precomputed(A, b, copy=copy)


@dataclass(frozen=True, eq=False)
class Problem:
    """Base class of all regression problems on ``(A, b)``.

    Subclasses define :attr:`kind`, :meth:`objective` and :meth:`to_cvxpy`. Every problem
    takes the keyword ``copy`` (default True): with ``copy=False``, ``A`` and ``b`` are used
    as they are when they are C-contiguous float64 arrays, and are made read-only (the
    caller must not write to them afterwards: a loop that builds ``A`` for each problem
    saves the copy, which on a 4400 × 802 Cart-Pole system costs about two thirds of the
    Gram); any other input is copied, as with ``copy=True``.
    """

    A: np.ndarray
    b: np.ndarray
    #: False if the problem was built with ``copy=False``: ``A`` and ``b`` were then used as
    #: they were when they were C-contiguous float64 arrays (and made read-only: the caller
    #: must not write to them afterwards); other inputs are copied either way
    copy: bool = field(default=True, kw_only=True, repr=False)
    #: The statistics of ``(A, b)`` (:class:`Precomputed`): given (shared with other
    #: problems on the same arrays, see :func:`precompute`) or made here
    precomputed: Precomputed | None = field(default=None, kw_only=True, repr=False)

    kind = "abstract"
    #: The loss of the model (:mod:`solvers._model`); set by each subclass.
    _loss: ClassVar[Loss] = SquaredLoss()
    #: The penalty, built once by the validation (:meth:`_make_penalty`)
    _penalty: Penalty = field(init=False, repr=False, compare=False)

    @property
    def loss(self) -> Loss:
        """The loss ``L`` of ``L(b − Aw) + R(w)`` (:class:`~solvers.SquaredLoss` or :class:`~solvers.NormLoss`)."""
        return self._loss

    @property
    def penalty(self) -> Penalty:
        """The penalty ``R`` (callable: ``problem.penalty(w)`` is its value at ``w``)."""
        return self._penalty

    def _make_penalty(self) -> Penalty:
        return NoPenalty(self.p)

    @property
    def sqrt_loss(self) -> bool:
        """True when the loss is the (unsquared) norm ‖b − Aw‖."""
        return isinstance(self.loss, NormLoss)

    @property
    def l1(self) -> bool:
        """True for problems with an L1 penalty Σ weights_i |w_i|."""
        return isinstance(self.penalty, L1Penalty)

    def __post_init__(self):
        self._validate()
        object.__setattr__(self, "_penalty", self._make_penalty())

    def _validate(self):
        """Check and store the fields (each subclass extends it); the penalty is built after."""
        copy = self.copy
        if not isinstance(copy, (bool, np.bool_)):
            raise TypeError(f"copy must be a bool, got {type(copy).__name__} {copy!r}")
        object.__setattr__(self, "copy", bool(copy))
        pre = self.precomputed
        if pre is None:
            pre = Precomputed(self.A, self.b, copy=bool(copy))
        elif not isinstance(pre, Precomputed):
            raise TypeError(f"precomputed must be a solvers.Precomputed (solvers.precompute(A, b)) or None, "
                            f"got {type(pre).__name__}")
        elif not pre._is_for(self.A, self.b):
            raise ValueError("precomputed must be solvers.precompute(A, b) of this problem's own A and b (the same "
                             "array objects, or its .A and .b); got statistics of other arrays")
        object.__setattr__(self, "precomputed", pre)
        object.__setattr__(self, "A", pre.A)
        object.__setattr__(self, "b", pre.b)

    # -- shape -----------------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of rows of ``A`` (samples / equations)."""
        return self.A.shape[0]

    @property
    def p(self) -> int:
        """Number of columns of ``A`` (features)."""
        return self.A.shape[1]

    @property
    def shape(self) -> tuple[int, int]:
        return self.A.shape

    # -- penalty ---------------------------------------------------------------------
    @property
    def weights(self) -> np.ndarray:
        """Per-coordinate L1 weights (zeros for problems without an L1 penalty); read-only."""
        return self.penalty.l1

    @property
    def ridge(self) -> float:
        """Coefficient of ``‖w‖²`` (0 unless the problem is a ridge)."""
        rho = self.penalty.ridge
        return float(rho[0]) if rho.size and np.all(rho == rho[0]) else float("nan")

    @property
    def gram(self) -> Gram:
        """:class:`Gram` statistics, from :attr:`precomputed` (computed once per ``(A, b)``)."""
        return self.precomputed.gram

    # -- evaluation ------------------------------------------------------------------
    def residual(self, w) -> np.ndarray:
        """``b − A w``."""
        return self.b - self.A @ self._check_w(w)

    def _check_w(self, w, name: str = "w") -> np.ndarray:
        if not (isinstance(w, np.ndarray) and w.dtype == np.float64):
            w = as_real_array(w, name, f"a 1-D array of length {self.p}")
        if w.shape != (self.p,):
            raise ValueError(f"{name} must have shape ({self.p},) (the number of columns of A), got shape {w.shape}")
        if not np.all(np.isfinite(w)):
            raise ValueError(f"{name} must contain only finite values, got NaN/inf")
        return w

    def objective(self, w) -> float:
        """Value of the objective ``L(b − Aw) + R(w)`` at ``w``."""
        w = self._check_w(w)
        return self.loss.value(self.b - self.A @ w) + self.penalty.value(w)

    def to_cvxpy(self, *, epigraph: bool = False):
        """The same objective as a cvxpy problem.

        Parameters
        ----------
        epigraph : bool, default False
            For the norm loss, state ``‖b − Aw‖`` as ``t`` with the constraint
            ``cvxpy.SOC(t, b − Aw)`` (``problem.constraints[0]``): the same optimum, and the
            constraint's dual gives the dual point ``u = −dual_value[1]`` of the loss,
            which certifies optima with a zero residual. The objective's value then
            needs ``t`` as well as ``w``.

        Returns
        -------
        problem : cvxpy.Problem
        w : cvxpy.Variable of shape (p,)
        """
        import cvxpy as cp

        w = cp.Variable(self.p, name="w")
        loss, constraints = self.loss.cvxpy(self.b - self.A @ w, epigraph=epigraph)
        pen = self.penalty.cvxpy(w)
        return cp.Problem(cp.Minimize(loss if pen is None else loss + pen), constraints), w

    def __repr__(self) -> str:
        extra = self._repr_extra()
        return f"{type(self).__name__}(n={self.n}, p={self.p}{extra})"

    def _repr_extra(self) -> str:
        return ""


@dataclass(frozen=True, eq=False, repr=False)
class LeastSquares(Problem):
    r"""Ordinary least squares.

    .. math:: \min_w \; \|b - A w\|_2^2
    """

    kind = Kind.LEAST_SQUARES.value


@dataclass(frozen=True, eq=False, repr=False)
class _ScalarPenalty(Problem):
    """A problem with one scalar penalty weight ``lam >= 0`` (required, no default)."""

    lam: float

    def _validate(self):
        super()._validate()
        object.__setattr__(self, "lam", _as_lam(self.lam))

    def _repr_extra(self) -> str:
        return f", lam={self.lam:g}"


@dataclass(frozen=True, eq=False, repr=False)
class _UniformL1(_ScalarPenalty):
    """An L1 penalty with the same weight ``lam`` on every coordinate."""

    def _make_penalty(self) -> Penalty:
        return L1Penalty(self.p, self.lam)


@dataclass(frozen=True, eq=False, repr=False)
class Ridge(_ScalarPenalty):
    r"""Ridge regression (thesis eq. 4.4–4.5, with the sign of docs/errata.md item 6).

    .. math:: \min_w \; \|b - A w\|_2^2 + \lambda \|w\|_2^2,
              \qquad \hat w = (A^\top A + \lambda I)^{-1} A^\top b
    """

    kind = Kind.RIDGE.value

    def _make_penalty(self) -> Penalty:
        return RidgePenalty(self.p, self.lam) if self.lam > 0 else NoPenalty(self.p)


@dataclass(frozen=True, eq=False, repr=False)
class Lasso(_UniformL1):
    r"""LASSO with a squared loss (thesis eq. 4.6).

    .. math:: \min_w \; \|b - A w\|_2^2 + \lambda \|w\|_1
    """

    kind = Kind.LASSO.value


@dataclass(frozen=True, eq=False, repr=False)
class SqrtLasso(_UniformL1):
    r"""Square-root LASSO (thesis eq. 4.7, docs/errata.md item 7).

    .. math:: \min_w \; \|b - A w\|_2 + \lambda \|w\|_1
    """

    kind = Kind.SQRT_LASSO.value
    _loss = NormLoss()


@dataclass(frozen=True, eq=False, repr=False)
class WeightedSqrtLasso(Problem):
    r"""Weighted square-root LASSO with SPICE weights (thesis eq. 4.8, docs/errata.md item 8).

    .. math:: \min_w \; \|b - A w\|_2 + \sum_i \lambda_i |w_i|,
              \qquad \lambda_i = \|a_i\|_2 / \sqrt{n}

    Parameters
    ----------
    A : array_like of shape (n, p)
    b : array_like of shape (n,)
    weights : array_like of shape (p,), optional
        Per-coordinate weights ``λᵢ ≥ 0``. Default: the hyper-parameter-free SPICE
        weights of :func:`spice_weights` (n = number of rows).
    """

    _weights: np.ndarray | None = field(default=None, repr=False)
    kind = Kind.WSQRT_LASSO.value
    _loss = NormLoss()

    def __init__(self, A, b, weights=None, *, copy: bool = True, precomputed: Precomputed | None = None):
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "b", b)
        object.__setattr__(self, "_weights", weights)
        object.__setattr__(self, "copy", copy)
        object.__setattr__(self, "precomputed", precomputed)
        self.__post_init__()

    def _validate(self):
        super()._validate()
        if self._weights is None:
            wts = _spice_from(column_squares(self), self.n, self.A)  # = spice_weights(self.A)
        else:
            wts = _as_vector(self._weights, self.p, "weights", "the number of columns of A")
            if np.any(wts < 0):
                raise ValueError(f"weights must be >= 0, got minimum {wts.min():g}")
            wts = wts.copy()
        wts.flags.writeable = False
        object.__setattr__(self, "_weights", wts)

    def _make_penalty(self) -> Penalty:
        return L1Penalty(self.p, self._weights)

    @property
    def spice(self) -> bool:
        """True when the weights are the default SPICE weights."""
        return bool(np.array_equal(self._weights, spice_weights(self.A)))

    def _repr_extra(self) -> str:
        return ", weights=spice" if self.spice else f", weights=[{self._weights.min():.3g} .. {self._weights.max():.3g}]"


class _ModelProblem(Problem):
    """A problem given directly by its loss and penalty (used for exact internal transforms).

    Not one of the public kinds (``kind = "model"``): the built-in solvers do not list it,
    but the certificate, the polish and the Clarabel formulations accept it.
    """

    kind = "model"
    _loss_obj: Loss

    def __init__(self, A, b, loss: Loss, penalty: Penalty):
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "b", b)
        object.__setattr__(self, "precomputed", None)
        self.__post_init__()
        if not isinstance(loss, Loss) or not isinstance(penalty, Penalty) or penalty.p != self.p:
            raise TypeError("loss must be a solvers Loss and penalty a Penalty with p = A.shape[1]")
        object.__setattr__(self, "_loss_obj", loss)
        object.__setattr__(self, "_penalty", penalty)

    @property
    def loss(self) -> Loss:
        return self._loss_obj
