"""Gymnasium environment for the discounted LQR model (``cvxlspi/LQR-v0``)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from cvxlspi._validation import check_max_steps
from cvxlspi.lqr import LQR, as_cov, as_matrix

__all__ = ["LQREnv"]

_THESIS_GAMMA = 0.99
_THESIS_NOISE_VAR = 0.01


def _leading_dim(x, name: str) -> int:
    """Number of rows of a matrix argument (1 for scalars and 1-D inputs of length 1)."""
    arr = as_matrix(x, name) if np.ndim(x) != 1 else as_matrix(x, name, (np.shape(x)[0], 1))
    return arr.shape[0]


def _model_from_args(A, B, Q, R, gamma, noise_cov) -> LQR:
    """Build the LQR, defaulting every argument that is None on its own (thesis values).

    The state dimension n is taken from the first of A, B, Q, noise_cov that is given;
    m from B (n if B is None).  Defaults: A = 0.9 I_n, B = I_n, Q = I_n, R = I_m,
    noise_cov = 0.01 I_n, gamma = 0.99 -- in 1-D exactly :meth:`LQR.thesis_1d`.
    """
    n = 1
    for value, name in ((A, "A"), (B, "B"), (Q, "Q"), (noise_cov, "noise_cov")):
        if value is not None:
            n = _leading_dim(value, name)
            break
    if B is None:
        m = n
    else:
        m = 1 if np.ndim(B) < 2 else np.shape(B)[1]
    return LQR(
        0.9 * np.eye(n) if A is None else A,
        np.eye(n) if B is None else B,
        np.eye(n) if Q is None else Q,
        np.eye(m) if R is None else R,
        gamma=_THESIS_GAMMA if gamma is None else gamma,
        noise_cov=_THESIS_NOISE_VAR * np.eye(n) if noise_cov is None else noise_cov,
    )


class LQREnv(gym.Env):
    """Linear dynamics with quadratic reward: :math:`s' = As + Ba + w`.

    The reward of a step is :math:`r = -(s^\\top Q s + a^\\top R a)` for the state
    ``s`` *before* the step and the action taken (thesis eq. 5.2); episodes never
    terminate, they are truncated only by the optional time limit.

    Parameters
    ----------
    model : LQR, optional
        The model.  If omitted it is built from ``A, B, Q, R, gamma, noise_cov``
        (defaults: the thesis' 1-D example, :meth:`cvxlspi.lqr.LQR.thesis_1d`:
        :math:`s' = 0.9 s + a + w`, Var w = 0.01, :math:`\\gamma = 0.99`, Q = R = 1).
    A, B, Q, R, gamma, noise_cov
        Passed to :class:`~cvxlspi.lqr.LQR` when ``model`` is None.  Giving both
        ``model`` and any of these is an error.  Each one left out (None) takes
        its thesis value on its own: ``A = 0.9 I``, ``B = I``, ``Q = I``,
        ``R = I``, ``noise_cov = 0.01 I``, ``gamma = 0.99``, with the state
        dimension n taken from the first of A, B, Q, noise_cov that is given
        (1 if none) and the action dimension from B (n if B is None).  So
        ``LQREnv(noise_cov=0.1)`` is the thesis example with more noise and
        ``gym.make("cvxlspi/LQR-v0", gamma=0.95)`` the thesis example with
        another discount.  The noise default is 0.01 I also when A and B are
        given; pass ``noise_cov=0`` (``np.zeros((n, n))``) for deterministic
        dynamics.
    init_cov : array_like, shape (n, n), optional
        Covariance of the initial state, :math:`s_0 \\sim \\mathcal N(0, S_0)`.
        Default: the identity.  ``reset(options={"state": s})`` starts at ``s``
        instead.
    max_episode_steps : int or None, default None
        Time limit (``truncated=True`` after this many steps); None = never.  The
        thesis' data set is a single 2000-step trajectory, i.e. no time limit.
    render_mode : None
        No rendering is implemented.

    Attributes
    ----------
    model : LQR
    gamma : float
        The model's discount (informational; the env itself does not discount).

    Notes
    -----
    Spaces are unbounded float64 ``Box`` es of shapes (n,) and (m,); the noise
    is drawn from ``self.np_random`` so ``reset(seed=...)`` fixes the whole
    trajectory.  :meth:`sample_next` draws further independent next states from
    the same (s, a) for double sampling (docs/errata.md item 5).
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        model: LQR | None = None,
        *,
        A=None,
        B=None,
        Q=None,
        R=None,
        gamma=None,
        noise_cov=None,
        init_cov=None,
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
    ):
        given = {k: v for k, v in dict(A=A, B=B, Q=Q, R=R, gamma=gamma, noise_cov=noise_cov).items() if v is not None}
        if model is not None:
            if not isinstance(model, LQR):
                raise TypeError(f"model must be a cvxlspi.lqr.LQR, got {type(model).__name__}")
            if given:
                raise ValueError(
                    f"give either model or A, B, Q, R, gamma, noise_cov, got model and {sorted(given)}"
                )
        elif not given:
            model = LQR.thesis_1d()
        else:
            model = _model_from_args(A, B, Q, R, gamma, noise_cov)
        if render_mode is not None:
            raise ValueError(f"render_mode must be None (no rendering), got {render_mode!r}")
        self.render_mode = None
        self.model = model
        self.gamma = model.gamma
        n, m = model.state_dim, model.action_dim
        S0 = as_cov(init_cov, n, "init_cov", np.eye(n), "the state dimension")
        lam, U = np.linalg.eigh(S0)
        self._init_factor = U * np.sqrt(np.clip(lam, 0.0, None))
        self.init_cov = S0
        self.max_episode_steps = check_max_steps(max_episode_steps)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float64)
        self.action_space = spaces.Box(-np.inf, np.inf, shape=(m,), dtype=np.float64)
        self._state: np.ndarray | None = None
        self._t = 0

    def _action(self, action) -> np.ndarray:
        m = self.model.action_dim
        raw = np.asarray(action)
        # strings, objects, complex and datetimes would be parsed or truncated silently
        if raw.dtype == object or not (np.issubdtype(raw.dtype, np.integer) or np.issubdtype(raw.dtype, np.floating)):
            raise TypeError(
                f"action must be a real array of shape ({m},), got {type(action).__name__} {action!r}"
            )
        a = raw.astype(np.float64)
        if a.size != m or a.ndim > 1:
            raise ValueError(f"action must have shape ({m},), got shape {a.shape}")
        a = a.reshape(m)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite, got {a}")
        # an action whose cost aᵀRa or effect Ba overflows would return reward -inf
        # or an infinite state: refuse it instead of silently breaking the episode
        with np.errstate(over="ignore", invalid="ignore"):
            cost = float(a @ self.model.R @ a)
            effect = self.model.B @ a
        if not (np.isfinite(cost) and np.all(np.isfinite(effect))):
            raise ValueError(
                f"action is too large: aᵀRa = {cost} and Ba = {effect} must be finite, got action {a}"
            )
        return a

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode at :math:`s_0 \\sim \\mathcal N(0, S_0)` (or ``options["state"]``)."""
        super().reset(seed=seed)
        n = self.model.state_dim
        if options and options.get("state") is not None:
            s = np.asarray(options["state"], dtype=np.float64).reshape(-1)
            if s.shape != (n,) or not np.all(np.isfinite(s)):
                raise ValueError(f"options['state'] must be a finite array of shape ({n},), got {options['state']!r}")
        else:
            s = self._init_factor @ self.np_random.standard_normal(n)
        self._state = s
        self._t = 0
        return s.copy(), {}

    def step(self, action):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        a = self._action(action)
        s = self._state
        reward = float(self.model.reward(s[None, :], a[None, :])[0])
        s_next = self.model.sample(s[None, :], a[None, :], self.np_random)[0]
        self._state = s_next
        self._t += 1
        truncated = self.max_episode_steps is not None and self._t >= self.max_episode_steps
        return s_next.copy(), reward, False, bool(truncated), {}

    def outcome(self, state, action, next_state) -> tuple[float, bool]:
        """Reward and termination of the transition ``(state, action) -> next_state``.

        The double-sampling hook of :func:`cvxlspi.collect`: the LQR reward
        ``−(sᵀQs + aᵀRa)`` depends on ``(s, a)`` only and the system never terminates.
        """
        n, m = self.model.state_dim, self.model.action_dim
        s = np.asarray(state, dtype=np.float64).reshape(1, n)
        a = np.asarray(action, dtype=np.float64).reshape(1, m)
        return float(np.asarray(self.model.reward(s, a)).reshape(-1)[0]), False

    def sample_next(self, state, action, rng=None) -> np.ndarray:
        """Another independent next state from ``(state, action)`` (double sampling).

        Parameters
        ----------
        state : array_like, shape (n,) or (N, n)
        action : array_like, shape (m,) or (N, m)
        rng : numpy.random.Generator or int or None
            Source of the noise; independent of the env's own ``np_random``
            (which is left untouched).

        Returns
        -------
        ndarray, shape (n,) or (N, n)
        """
        n, m = self.model.state_dim, self.model.action_dim
        s = np.asarray(state, dtype=np.float64)
        a = np.asarray(action, dtype=np.float64)
        single = s.ndim <= 1
        if single:
            if s.size != n or a.size != m:
                raise ValueError(
                    f"state and action must have shapes ({n},) and ({m},), got "
                    f"{s.shape} and {a.shape}"
                )
            s, a = s.reshape(1, n), a.reshape(1, m)
        out = self.model.sample(s, a, rng)
        return out[0] if single else out
