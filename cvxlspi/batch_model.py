r"""A linear model of a batch's dynamics and reward, to score policies without the environment.

:class:`BatchModel` is the criterion of ``LSPI(lam="auto")`` and of
``LSPI(select="model-return")`` (:mod:`cvxlspi.lam_selection`); :func:`episode_ids` recovers
a batch's episodes from its end flags (also the folds of :mod:`cvxlspi.model_selection`).
Both are re-exported by :mod:`cvxlspi.model_selection`.
"""

from __future__ import annotations

import warnings

import numpy as np

__all__ = ["BatchModel", "episode_ids"]


def episode_ids(terminated, truncated) -> np.ndarray | None:
    """Episode index of every transition from the end flags; None when no episode ends.

    A transition with ``terminated`` or ``truncated`` set ends its episode; the next one
    starts a new episode (the order of :func:`cvxlspi.collect`). An unfinished last
    episode counts as one.

    Parameters
    ----------
    terminated, truncated : array_like of bool, shape (n,)
        End flags of the batch (:class:`cvxlspi.Transitions`).

    Returns
    -------
    ndarray of int64, shape (n,) or None
        Episode ``0, 1, ...`` of every transition; None when at most the last transition
        ends an episode (a single episode, or no boundaries known).
    """
    ends = np.asarray(terminated, dtype=bool) | np.asarray(truncated, dtype=bool)
    if ends.size == 0 or not ends[:-1].any():
        # zero or one boundary at the very end: a single episode (or unknown boundaries)
        return None
    return np.concatenate([[0], np.cumsum(ends[:-1])]).astype(np.int64)


class BatchModel:
    r"""A linear model of the batch's dynamics and reward, to score policies without the environment.

    Fitted once from the batch: the state change and the reward are regressed (minimum-norm
    least squares) on :math:`\psi(s, a) = [\phi(s, a), 1, s, a]`, the LSPI features plus
    an affine term,

    .. math::

        s' - s \approx \psi(s, a)^\top B_s, \qquad r \approx \psi(s, a)^\top B_r,

    (for chunked statistics, from the R factor of :math:`[\psi\ Y]` built chunk by chunk: the
    same fit without an N × p matrix), and the residual rows
    :math:`e_i = (s'_i - s_i - \psi_i^\top B_s,\ r_i - \psi_i^\top B_r)` are kept as the model's
    noise. :meth:`score` rolls a policy out in the model from the batch's episode start states
    (at most ``max_starts``; random batch states when the batch has no episode boundaries),
    drawing residual rows with replacement (a residual bootstrap), and returns the mean
    discounted return over ``horizon`` steps (default: the first :math:`H` with
    :math:`\gamma^H \le 10^{-3}`). Every policy is scored with the same random numbers (common
    random numbers), so differences between policies are not noise of the draws.

    Termination is learned from the batch by its nearest neighbour: with
    ``terminal="zero"``, a simulated next state ends the episode when the batch's next state
    nearest to it (in coordinates standardized by the next states' mean and deviation) is
    terminal (its reward counted, no value after, as LSTD-Q assumes). A state leaving the
    range of the batch's states by more than that range's width in any coordinate counts as
    a diverging rollout: the rest of its return is the batch's worst reward at every step,
    or nothing when that reward is positive (as after a termination).

    It is the selection criterion of ``LSPI(lam="auto")``: unlike the held-out error of one
    evaluation step (:func:`cross_validate`), it scores what the learned *policy* does over
    many steps, which is what the λ should be chosen for.

    Parameters
    ----------
    data : cvxlspi.evaluation.EvaluationData
        The batch, its fitted basis φ, γ (the discount of the score) and the terminal rule
        (only ``terminal="zero"`` reads termination from the batch).
    seed : int or None
        Seed of the starts and residual draws (0 when None: the score is deterministic).
    max_starts : int
        Largest number of start states.
    horizon : int or None
        Steps per rollout (None: from γ as above, at most 1000).
    """

    def __init__(self, data, *, seed=None, max_starts=200, horizon=None):
        import scipy.linalg

        b = data.batch
        self.basis, self.gamma = data.basis, float(data.gamma)
        S, S2, R = b.states, b.next_states, np.asarray(b.rewards, dtype=np.float64)
        Y = np.column_stack([S2 - S, R])
        if data.Phi is not None:  # in memory: minimum-norm least squares on ψ itself
            Psi = self._design(S, b.actions, data.Phi)
            self.B, *_ = scipy.linalg.lstsq(Psi, Y, cond=1e-12, lapack_driver="gelsd")
            self.noise = Y - Psi @ self.B
        else:  # chunked: the same fit from the R factor of [ψ Y], one chunk of rows at a time (TSQR)
            R = None
            for c in data.chunks():
                block = np.hstack([self._design(S[c], b.actions[c]), Y[c]])
                R = np.linalg.qr(block if R is None else np.vstack([R, block]), mode="r")
            q = R.shape[1] - Y.shape[1]  # ψ = QR[:, :q], so R has ψ's singular values and Qᵀ[ψ Y] = R
            self.B, *_ = scipy.linalg.lstsq(R[:, :q], R[:, q:], cond=1e-12, lapack_driver="gelsd")
            self.noise = np.empty_like(Y)
            for c in data.chunks():
                self.noise[c] = Y[c] - self._design(S[c], b.actions[c]) @ self.B
        term = np.asarray(b.terminated, dtype=bool)
        inside = np.vstack([S, S2])
        self.lo, self.hi = inside.min(axis=0), inside.max(axis=0)
        # termination: the label of the nearest next state of the batch (standardized coordinates)
        self._tree = None
        if data.terminal == "zero" and term.any():
            from scipy.spatial import cKDTree

            self._mu, self._sd = S2.mean(axis=0), np.where(S2.std(axis=0) > 0, S2.std(axis=0), 1.0)
            self._tree, self._term = cKDTree((S2 - self._mu) / self._sd), term
        # the value of a diverging rollout for ever after: the worst reward, or nothing (as after a termination)
        self.tail = min(float(R.min()), 0.0) / (1.0 - self.gamma) if self.gamma < 1 else 0.0
        rng = np.random.default_rng(0 if seed is None else seed)
        ids = episode_ids(b.terminated, b.truncated)
        if ids is None:
            starts = S[rng.choice(S.shape[0], size=min(max_starts, S.shape[0]), replace=False)]
        else:
            first = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])
            if first.size > max_starts:
                first = np.sort(rng.choice(first, size=max_starts, replace=False))
            starts = S[first]
        self.starts = starts
        if horizon is None:
            horizon = 1 if self.gamma == 0 else int(min(1000, np.ceil(np.log(1e-3) / np.log(self.gamma))))
        self.horizon = int(horizon)
        self._draws = rng.integers(0, self.noise.shape[0], size=(self.horizon, starts.shape[0]))

    def _design(self, S, A, Phi=None):
        A2 = np.asarray(A, dtype=np.float64).reshape(S.shape[0], -1)
        return np.hstack([self.basis(S, A) if Phi is None else Phi, np.ones((S.shape[0], 1)), S, A2])

    def score(self, policy) -> float:
        """Mean discounted return of ``policy`` (states ``(m, d)`` -> actions) in the model."""
        return float(np.mean(self.returns(policy)))

    def returns(self, policy) -> np.ndarray:
        """Discounted return of ``policy`` (states ``(m, d)`` -> actions) from every start state, shape ``(len(starts),)``."""
        return self.returns_many([policy])[0]

    def returns_many(self, policies) -> np.ndarray:
        """:meth:`returns` of several policies, shape ``(len(policies), len(starts))``.

        The rollouts run side by side, one simulated step of every policy at a time (each
        policy called on its own states), with the same random numbers as :meth:`returns`.
        """
        policies = list(policies)

        def act(groups, X):
            parts = [np.asarray(pol(X[g])) for pol, g in zip(policies, groups) if g.size]
            return (parts[0] if len(parts) == 1 else np.concatenate(parts)), None
        return self._rollouts(len(policies), act)

    def greedy_returns(self, step, weights) -> np.ndarray:
        """:meth:`returns_many` of the greedy policies ``step(w, ·)`` of every ``w`` in ``weights``.

        A discrete or grid step on a basis without a ``q_grid`` of its own evaluates the state
        factor of all simulated states once per step and takes every policy's actions, and the
        model's features, from it (the LSPI loop's route); other steps call ``step`` per policy.
        """
        weights = [np.asarray(w, dtype=np.float64) for w in weights]
        if not step.reads_state_factor:
            return self.returns_many([lambda S, w=w: step(w, S) for w in weights])

        def act(groups, X):
            sf = step.basis.state_factor(X)
            idx = np.empty(X.shape[0], dtype=np.int64)
            for w, g in zip(weights, groups):
                if g.size:
                    idx[g] = step.indices(w, None, sf[g])
            return step.candidates[idx], sf * step.candidate_factor(idx)
        return self._rollouts(len(weights), act)

    def _rollouts(self, K: int, act) -> np.ndarray:
        """K rollouts side by side; ``act(groups, X)`` gives the actions at the live states ``X`` (rows
        ``groups[k]`` of policy k) and their features (or None: the basis computes them)."""
        m, d = self.starts.shape
        s = np.tile(self.starts, (K, 1))  # rows k*m ... k*m + m - 1: policy k
        ret = np.zeros(K * m)
        alive = np.ones(K * m, dtype=bool)
        width = self.hi - self.lo
        with warnings.catch_warnings():
            # a rollout may pass beyond the basis' bounds (e.g. Laplace) before it counts as diverging
            warnings.simplefilter("ignore", UserWarning)
            for t in range(self.horizon):
                idx = np.flatnonzero(alive)
                if idx.size == 0:
                    break
                x = s[idx]
                a, Phi = act(np.split(np.arange(idx.size), np.searchsorted(idx, np.arange(1, K) * m)), x)
                y = self._design(x, a, Phi) @ self.B + self.noise[self._draws[t, idx % m]]
                ret[idx] += self.gamma**t * y[:, d]
                x = x + y[:, :d]
                s[idx] = x
                ended = np.zeros(idx.size, dtype=bool) if self._tree is None else \
                    self._term[self._tree.query((x - self._mu) / self._sd)[1]]
                diverged = ~ended & np.any((x < self.lo - width) | (x > self.hi + width), axis=1)
                ret[idx[diverged]] += self.gamma ** (t + 1) * self.tail
                alive[idx[ended | diverged]] = False
        return ret.reshape(K, m)
