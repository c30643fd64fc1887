r"""Greedy policy improvement :math:`\pi'(s) = \arg\max_a \phi(s, a)^\top w` (thesis eq. 3.28).

Four routes, chosen by ``method``:

``"discrete"``
    Finite action set (:class:`~cvxlspi.bases.ActionBlocks`): argmax over the columns of
    ``basis.q_grid(w, states)`` (= ``q_values``), an ``(n, k) @ (k, n_actions)`` product.
``"grid"``
    Continuous actions maximised over a finite grid of candidate actions (the thesis uses
    201 points in [−3, 3], §6.1.2) through the bases' separable structure
    :math:`\phi(s, a) = \phi^S(s) \odot \phi^A(a)`: ``Q = (Φ^S(S) * w) @ Φ^A(grid).T``, an
    ``(n, p) @ (p, m)`` product, never the ``n × m × p`` feature array.
``"closed-form"``
    The exact quadratic basis (:class:`~cvxlspi.bases.Quadratic`): :math:`a = -Ks` with
    :math:`K = H_{aa}^{-1}H_{as}` from the fitted weights (thesis eq. 6.5 in 1-D,
    :math:`L = w_4 / (2w_3)`). If :math:`H_{aa}` is not negative definite the greedy step is
    undefined and :class:`GreedyStepUndefined` is raised — never a silent fallback to a grid
    (docs/errata.md item 24).
``"naive"``
    Reference implementation that builds every feature vector :math:`\phi(s_i, a_j)` (in
    chunks) and takes the argmax; same answer as ``"grid"``/``"discrete"``, used by the
    benchmark to measure the speed-up of the separable route.

``"auto"`` picks ``"discrete"`` for discrete bases, ``"closed-form"`` for a basis with a
``greedy_gain`` method (Quadratic) and ``"grid"`` otherwise.

Ties are broken deterministically: the **lowest index** in the candidate list wins (the
first maximum of ``numpy.argmax``), i.e. the lowest action index for discrete actions and
the smallest action of the (ascending) default grid.
"""

from __future__ import annotations

import numbers

import numpy as np

from cvxlspi._validation import check_choice, check_int, check_matrix, check_vector
from cvxlspi.bases import GreedyStepUndefined  # defined where it is raised; re-exported here
from cvxlspi.vocabulary import GREEDY_METHODS

__all__ = [
    "GreedyStep",
    "GreedyStepUndefined",
    "action_grid",
    "greedy_actions",
    "METHODS",
    "DEFAULT_GRID",
    "THESIS_GRID",
    "greedy_candidates",
]

METHODS = GREEDY_METHODS
#: the thesis' action grid (§6.1.2): 201 points in [-3, 3]
DEFAULT_GRID = dict(low=-3.0, high=3.0, n=201)
#: ``LSPI(actions="thesis")``: the thesis' grid, :data:`DEFAULT_GRID` per action dimension
THESIS_GRID = "thesis"
#: product grids larger than this are refused (pass an explicit grid instead)
MAX_GRID_POINTS = 1_000_000
# memory budgets (float64 entries) of one chunk
_QGRID_CHUNK = 4_000_000
_NAIVE_CHUNK = 16_000_000


def action_grid(low=-3.0, high=3.0, n=201, action_dim: int = 1) -> np.ndarray:
    """A regular grid of candidate actions, shape ``(m, action_dim)``.

    Parameters
    ----------
    low, high : float or array_like of shape (action_dim,)
        Box of the grid (per action dimension); default the thesis' [−3, 3].
    n : int or sequence of int, default 201
        Points per action dimension (endpoints included).
    action_dim : int >= 1
        For ``action_dim > 1`` the grid is the Cartesian product of the per-dimension grids
        (C order, last dimension fastest) — ``n ** action_dim`` points, refused above
        :data:`MAX_GRID_POINTS`.

    Returns
    -------
    ndarray (m, action_dim), rows in ascending lexicographic order.
    """
    action_dim = check_int(action_dim, "action_dim", minimum=1)
    lo = check_vector(low, "low", length=action_dim)
    hi = check_vector(high, "high", length=action_dim)
    if np.any(hi < lo):
        j = int(np.flatnonzero(hi < lo)[0])
        raise ValueError(f"high must be >= low, got low[{j}]={lo[j]!r} > high[{j}]={hi[j]!r}")
    if isinstance(n, numbers.Integral) and not isinstance(n, bool):
        counts = [check_int(n, "n", minimum=1)] * action_dim
    else:
        counts = [check_int(k, "n", minimum=1) for k in n]
        if len(counts) != action_dim:
            raise ValueError(f"n must be an int or have length action_dim={action_dim}, got length {len(counts)}")
    total = int(np.prod(counts, dtype=np.float64))
    if total > MAX_GRID_POINTS:
        raise ValueError(
            f"the product action grid would have {total} points ({' x '.join(map(str, counts))}), more than "
            f"{MAX_GRID_POINTS}; pass fewer points per dimension or an explicit array of candidate actions"
        )
    axes = [np.linspace(lo[j], hi[j], counts[j]) for j in range(action_dim)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, action_dim)


def greedy_candidates(actions, basis, data_actions, method: str = "auto"):
    """The candidate actions of ``LSPI(actions=...)`` for a fitted basis and a batch.

    Parameters
    ----------
    actions : None, "thesis" or array_like
        None: for continuous actions a grid of ``DEFAULT_GRID["n"]`` points per dimension
        spanning the batch's action range (the greedy step then never leaves the actions the
        data show); for discrete actions, and for the closed form of a quadratic basis, None.
        ``"thesis"``: the thesis' grid on [−3, 3] (:data:`DEFAULT_GRID`). An array is
        returned as is (:class:`GreedyStep` checks it).
    basis : Basis
        The fitted basis.
    data_actions : ndarray
        The batch's actions, ``(n,)`` or ``(n, action_dim)``.
    method : str, default "auto"
        The greedy method (``"auto"`` takes the closed form for a quadratic basis).

    Returns
    -------
    ndarray or None
        Candidates for :class:`GreedyStep`.
    """
    if isinstance(actions, str):
        if actions != THESIS_GRID:
            raise ValueError(f"actions must be None, {THESIS_GRID!r} or an array of candidate actions, got {actions!r}")
        return action_grid(action_dim=basis.action_dim, **DEFAULT_GRID)
    closed = method == "closed-form" or (method == "auto" and _is_quadratic(basis))
    if actions is not None or getattr(basis, "discrete", False) or closed:
        return actions
    A = np.asarray(data_actions, dtype=np.float64).reshape(len(data_actions), -1)
    return action_grid(A.min(axis=0), A.max(axis=0), DEFAULT_GRID["n"], action_dim=A.shape[1])


def _is_quadratic(basis) -> bool:
    return callable(getattr(basis, "greedy_gain", None))


class GreedyStep:
    """Greedy improvement for a fixed basis and candidate-action set (reusable across iterations).

    Parameters
    ----------
    basis : Basis
        A *fitted* basis (dimensions known).
    actions : array_like, optional
        Candidate actions. Continuous: ``(m, action_dim)`` (or ``(m,)`` for 1-D actions);
        default :func:`action_grid` with :data:`DEFAULT_GRID` per action dimension (product
        grid for ``action_dim > 1``). Discrete: integer subset of ``range(n_actions)``;
        default all actions. Ignored (must be None) for ``"closed-form"``.
    method : {"auto", "discrete", "grid", "closed-form", "naive"}, default "auto"

    Attributes
    ----------
    method : str
        The resolved method.
    candidates : ndarray or None
        ``(m,)`` ints (discrete) or ``(m, action_dim)`` floats; None for closed form.
    given_actions : ndarray or None
        The candidates as given (validated); None when ``actions`` was None.

    Notes
    -----
    The action factor :math:`\\Phi^A` of the candidates is computed once here; the LSPI loop
    additionally caches the state factor of the batch's next states and passes it as
    ``state_factor=`` (it never changes between iterations).
    """

    def __init__(self, basis, actions=None, method: str = "auto"):
        check_choice(method, "method", METHODS)
        self.basis = basis
        discrete = bool(getattr(basis, "discrete", False))
        if method == "auto":
            method = "discrete" if discrete else ("closed-form" if _is_quadratic(basis) and actions is None else "grid")
        if method == "discrete" and not discrete:
            raise ValueError(f"method='discrete' needs a discrete-action basis (ActionBlocks), got {basis!r}")
        if method == "grid" and discrete:
            method = "discrete"
        if method == "closed-form":
            if not _is_quadratic(basis):
                raise ValueError(
                    f"method='closed-form' needs a basis with a greedy_gain(w) method (Quadratic), got {basis!r}"
                )
            if actions is not None:
                raise ValueError(
                    "actions must be None with method='closed-form' (the quadratic greedy step is "
                    "unconstrained); use method='grid' to maximise over candidate actions"
                )
        self.method = method
        self.discrete = discrete
        self.candidates = None
        self.given_actions = None
        self._af = None
        if method == "closed-form":
            return
        if discrete:
            n_actions = basis.n_actions
            if actions is None:
                cand = np.arange(n_actions, dtype=np.int64)
            else:
                cand = np.asarray(actions)
                if cand.ndim != 1 or cand.size == 0 or not np.issubdtype(cand.dtype, np.integer):
                    raise ValueError(f"actions must be a non-empty 1-D integer array of action indices, got {actions!r}")
                if cand.min() < 0 or cand.max() >= n_actions:
                    raise ValueError(f"actions must be in [0, {n_actions}), got {cand.tolist()}")
                cand = cand.astype(np.int64)
        else:
            da = basis.action_dim
            if da is None or da == 0:
                raise ValueError(f"greedy improvement needs a basis with an action part, got {basis!r}")
            if actions is None:
                cand = action_grid(action_dim=da, **DEFAULT_GRID)
            else:
                cand = check_matrix(actions, "actions", n_cols=da, cols_label="action_dim", allow_empty=False)
        self.candidates = cand
        self.given_actions = None if actions is None else cand
        # a basis with its own (cheaper, e.g. low-rank Laplace) q_grid uses it even when the LSPI
        # loop offers a cached state factor; others use (state_factor * w) @ action_factor.T
        from cvxlspi.bases import Basis

        self._own_q_grid = type(basis).q_grid is not Basis.q_grid and not discrete
        if method != "naive":
            self._af = None if discrete else np.ascontiguousarray(basis.action_factor(cand).T)

    # ------------------------------------------------------------------
    def gain(self, w) -> np.ndarray:
        """K of the closed-form greedy policy :math:`a = -Ks` (``"closed-form"`` only).

        Raises
        ------
        GreedyStepUndefined
            :math:`H_{aa}` is not negative definite (from ``basis.greedy_gain``).
        """
        if self.method != "closed-form":
            raise ValueError(f"gain is only defined for method='closed-form', this step uses {self.method!r}")
        return np.asarray(self.basis.greedy_gain(w), dtype=np.float64)

    @property
    def reads_state_factor(self) -> bool:
        """Whether :meth:`indices` with ``state_factor=`` is this step's own route: discrete actions, or a
        grid on a basis without a ``q_grid`` of its own (:meth:`candidate_factor` then gives the rest)."""
        return self.method in ("discrete", "grid") and not self._own_q_grid

    def candidate_factor(self, idx) -> np.ndarray:
        """Action factor of ``candidates[idx]``, shape ``(len(idx), n_features)``: rows of the factor cached
        in ``__init__`` for a grid, else the basis' own (the one-hot blocks of discrete actions)."""
        return self.basis.action_factor(self.candidates[idx]) if self._af is None else self._af.T[idx]

    def q_table(self, w, states, state_factor=None) -> np.ndarray:
        """Q-values of all candidate actions, shape ``(n, m)`` (not for closed form)."""
        if self.method == "closed-form":
            raise ValueError("q_table is not defined for method='closed-form' (no candidate actions)")
        w = np.asarray(w, dtype=np.float64)
        if self.method == "naive":
            return self._naive_table(w, states)
        if self.discrete:
            if state_factor is not None:
                k = self.basis.n_state_features
                Q = state_factor[:, :k] @ w.reshape(self.basis.n_actions, k).T
            else:
                Q = self.basis.q_values(w, states)
            return Q if self.candidates.size == self.basis.n_actions else Q[:, self.candidates]
        if self._own_q_grid and states is not None:
            return self.basis.q_grid(w, states, self.candidates)
        if state_factor is None:  # the candidates' action factor is built once, in __init__
            state_factor = self.basis.state_factor(states)
        return (state_factor * w) @ self._af

    def _naive_table(self, w, states) -> np.ndarray:
        S = check_matrix(states, "states", n_cols=self.basis.state_dim, cols_label="state_dim")
        n, m = S.shape[0], len(self.candidates)
        p = self.basis.n_features
        step = max(1, _NAIVE_CHUNK // max(1, m * p))
        out = np.empty((n, m))
        for i in range(0, n, step):
            Sc = S[i : i + step]
            nc = Sc.shape[0]
            Srep = np.repeat(Sc, m, axis=0)
            Arep = np.tile(self.candidates, nc) if self.discrete else np.tile(self.candidates, (nc, 1))
            out[i : i + nc] = (self.basis(Srep, Arep) @ w).reshape(nc, m)
        return out

    def indices(self, w, states, state_factor=None) -> np.ndarray:
        """Index (into :attr:`candidates`) of the greedy action of each state, shape (n,)."""
        n = state_factor.shape[0] if state_factor is not None else None
        if n is None:
            S = check_matrix(states, "states", n_cols=self.basis.state_dim, cols_label="state_dim")
            n = S.shape[0]
        else:
            S = states
        m = len(self.candidates)
        step = max(1, _QGRID_CHUNK // max(1, m))
        if n <= step:
            return np.argmax(self.q_table(w, S, state_factor), axis=1)
        out = np.empty(n, dtype=np.int64)
        for i in range(0, n, step):
            sf = None if state_factor is None else state_factor[i : i + step]
            out[i : i + step] = np.argmax(self.q_table(w, None if S is None else S[i : i + step], sf), axis=1)
        return out

    def __call__(self, w, states, state_factor=None) -> np.ndarray:
        """Greedy actions: ``(n,)`` ints (discrete) or ``(n, action_dim)`` floats.

        Raises
        ------
        GreedyStepUndefined
            Closed form with :math:`H_{aa}` not negative definite.
        """
        if self.method == "closed-form":
            K = self.gain(w)
            S = check_matrix(states, "states", n_cols=K.shape[1], cols_label="state_dim")
            return -S @ K.T
        idx = self.indices(w, states, state_factor)
        return self.candidates[idx]

    def __repr__(self) -> str:
        m = "" if self.candidates is None else f", n_candidates={len(self.candidates)}"
        return f"GreedyStep(method={self.method!r}{m})"


def greedy_actions(basis, w, states, actions=None, method: str = "auto") -> np.ndarray:
    r"""Greedy actions :math:`\arg\max_a \phi(s_i, a)^\top w` for each state.

    Parameters
    ----------
    basis : Basis
        A fitted basis.
    w : array_like (n_features,)
    states : array_like (n, state_dim)
    actions : array_like, optional
        Candidate actions (see :class:`GreedyStep`); default the thesis' 201-point grid on
        [−3, 3] per action dimension, or all discrete actions.
    method : {"auto", "discrete", "grid", "closed-form", "naive"}

    Returns
    -------
    ndarray
        ``(n,)`` int64 for discrete actions, ``(n, action_dim)`` float64 otherwise.

    Raises
    ------
    GreedyStepUndefined
        Quadratic basis whose action block is not negative definite (docs/errata.md item 24).
    ValueError
        Unknown ``method`` or candidates that do not fit the basis.

    Examples
    --------
    >>> import numpy as np
    >>> from cvxlspi.bases import Quadratic
    >>> b = Quadratic(1, 1)
    >>> greedy_actions(b, [0.0, -1.0, -2.0, -2.0], np.array([[1.0]]))   # a = -(w4 / 2 w3) s
    array([[-0.5]])
    """
    return GreedyStep(basis, actions=actions, method=method)(w, states)
