r"""Fitted Q-iteration with extremely randomized trees (Ernst, Geurts & Wehenkel 2005), an anchor.

The batch-mode RL of D. Ernst, P. Geurts and L. Wehenkel, "Tree-based batch mode reinforcement
learning", JMLR 6 (2005) 503–556, with scikit-learn's ``ExtraTreesRegressor`` (the ``fqi``
extra: ``pip install cvxlspi[fqi]``). From :math:`\hat Q_0 = 0`, iteration :math:`N` fits one
regressor on the inputs :math:`(s_i, a_i)` to the targets

.. math::

    y_i = r_i + \gamma \, (1 - \text{terminated}_i) \max_{a \in \mathcal A} \hat Q_{N-1}(s'_i, a)

(truncated rows bootstrap, terminated ones do not), and the greedy policy of
:math:`\hat Q_N` is returned. Settings (:class:`FQI`; the paper's Extra-Trees settings):
``n_estimators = 50`` trees (M), ``max_features = 1.0`` (K = the number of inputs),
``min_samples_split = 2`` (n_min = 2, fully grown trees), no bootstrap, and a fixed number of
iterations ``n_iter = 50``, a cap (γ^N = 0.077 at γ = 0.95; the paper takes N large enough
for its bound γ^N B_r / (1 − γ)² on the suboptimality to be small). Discrete actions are one input
column (their index), as in the paper; continuous actions are inputs too and the max is taken
over a candidate grid.

Deterministic under ``seed``: iteration n's forest gets ``random_state`` drawn from
``numpy.random.default_rng(seed)``, and ``n_jobs=1``.
"""

from __future__ import annotations

import time

import numpy as np

__all__ = ["FQI", "sklearn_missing"]


def sklearn_missing() -> str | None:
    """None when scikit-learn is importable, else the reason (the row is then skipped)."""
    try:
        import sklearn.ensemble  # noqa: F401
    except ImportError as exc:
        return f"scikit-learn is not installed ({exc}); pip install 'cvxlspi[fqi]'"
    return None


def _check_int(value, name, minimum):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an int >= {minimum}, got {type(value).__name__} {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be an int >= {minimum}, got {value!r}")
    return int(value)


class FQI:
    """Tree-based fitted Q-iteration (Ernst et al. 2005) with ``ExtraTreesRegressor``.

    Parameters
    ----------
    gamma : float in [0, 1)
    n_iter : int >= 1, default 50
        N, the number of Q-iterations (fixed, as in the paper).
    n_estimators : int >= 1, default 50
        M, trees per forest.
    min_samples_split : int >= 2, default 2
        n_min.
    max_features : float or int, default 1.0
        K: all inputs.
    actions : array_like, optional
        Candidate actions of the max and of the greedy policy: ``(m,)`` integers for discrete
        actions (default: ``0 .. max(batch.actions)``), ``(m, da)`` for continuous ones (required).
    seed : int or None
        Seeds the forests (see the module docstring).

    Attributes
    ----------
    regressor_ : ExtraTreesRegressor
        :math:`\\hat Q_N`.
    actions_ : ndarray
    fit_time_ : float
        Seconds of :meth:`fit`.
    """

    def __init__(self, gamma: float, *, n_iter: int = 50, n_estimators: int = 50, min_samples_split: int = 2,
                 max_features=1.0, actions=None, seed: int | None = 0):
        self.gamma = gamma
        self.n_iter = n_iter
        self.n_estimators = n_estimators
        self.min_samples_split = min_samples_split
        self.max_features = max_features
        self.actions = actions
        self.seed = seed

    def _validate(self):
        if isinstance(self.gamma, bool) or not isinstance(self.gamma, (int, float, np.floating)) or not 0 <= self.gamma < 1:
            raise ValueError(f"gamma must be a float in [0, 1), got {self.gamma!r}")
        _check_int(self.n_iter, "n_iter", 1)
        _check_int(self.n_estimators, "n_estimators", 1)
        _check_int(self.min_samples_split, "min_samples_split", 2)
        if self.seed is not None:
            _check_int(self.seed, "seed", 0)

    def _inputs(self, states, actions):
        a = np.asarray(actions, dtype=np.float64)
        return np.hstack([np.asarray(states, dtype=np.float64), a.reshape(len(a), -1)])

    def q_values(self, states, regressor=None) -> np.ndarray:
        """Q(s_i, a_j) for every candidate action: shape ``(n, m)``."""
        reg = self.regressor_ if regressor is None else regressor
        S = np.asarray(states, dtype=np.float64)
        S = S.reshape(1, -1) if S.ndim == 1 else S
        A = self.actions_.reshape(len(self.actions_), -1)
        X = np.hstack([np.repeat(S, len(A), axis=0), np.tile(A, (len(S), 1))])
        return reg.predict(X).reshape(len(S), len(A))

    def fit(self, transitions) -> FQI:
        """N Q-iterations on the batch; returns ``self``."""
        from sklearn.ensemble import ExtraTreesRegressor

        self._validate()
        t0 = time.perf_counter()
        discrete = np.issubdtype(np.asarray(transitions.actions).dtype, np.integer)
        if self.actions is None:
            if not discrete:
                raise ValueError("actions must be given for continuous actions (a candidate grid), got None")
            self.actions_ = np.arange(int(np.max(transitions.actions)) + 1)
        else:
            self.actions_ = np.asarray(self.actions)
        self.discrete_ = discrete
        X = self._inputs(transitions.states, transitions.actions)
        r = np.asarray(transitions.rewards, dtype=np.float64)
        cont = 1.0 - np.asarray(transitions.terminated, dtype=np.float64)
        rng = np.random.default_rng(self.seed)
        y, reg = r, None
        for _ in range(self.n_iter):
            if reg is not None:
                y = r + self.gamma * cont * self.q_values(transitions.next_states, reg).max(axis=1)
            reg = ExtraTreesRegressor(n_estimators=self.n_estimators, min_samples_split=self.min_samples_split,
                                      max_features=self.max_features, bootstrap=False, n_jobs=1,
                                      random_state=int(rng.integers(2**31 - 1)))
            reg.fit(X, y)
        self.regressor_ = reg
        self.fit_time_ = time.perf_counter() - t0
        return self

    def predict(self, states) -> np.ndarray:
        """The greedy action of :math:`\\hat Q_N` in each state (first maximum on ties)."""
        return self.actions_[np.argmax(self.q_values(states), axis=1)]
