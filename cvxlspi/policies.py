r"""Policy objects: callables ``states -> actions`` that also act in gymnasium environments.

Every policy maps a batch of states ``(n, state_dim)`` to a batch of actions — ``(n,)``
integers for discrete actions, ``(n, action_dim)`` floats for continuous ones — and
:meth:`Policy.act` maps one observation to one action in the form ``env.step`` expects.
:meth:`Policy.evaluate` runs seeded episodes and returns a :class:`RolloutResult`.

- :class:`LinearPolicy` — :math:`a = -Ks` (the LQR convention of :mod:`cvxlspi.lqr`);
  ``LinearPolicy(0)`` is the zero-action policy (the thesis' start :math:`L_0 = 0`).
- :class:`GreedyPolicy` — :math:`\pi(s) = \arg\max_a \phi(s, a)^\top w` through
  :func:`cvxlspi.greedy.greedy_actions` (closed form, action grid or discrete argmax).
- :class:`RandomPolicy` — uniform over ``n_actions`` discrete actions or Gaussian /
  uniform continuous actions (the data-collection policies of thesis §6).
- :class:`ConstantPolicy` — always the same action (e.g. "always push left").
- :class:`CallablePolicy` — wraps any function ``states -> actions``.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np

from cvxlspi._validation import check_int, check_matrix, check_real, check_seed

__all__ = [
    "Policy",
    "LinearPolicy",
    "GreedyPolicy",
    "RandomPolicy",
    "ConstantPolicy",
    "CallablePolicy",
    "RolloutResult",
    "as_policy",
    "run_episodes",
]


@dataclass(frozen=True, eq=False)
class RolloutResult:
    r"""Outcome of :meth:`Policy.evaluate`.

    Attributes
    ----------
    returns : ndarray (n_episodes,)
        Undiscounted sum of rewards of each episode.
    discounted_returns : ndarray (n_episodes,)
        :math:`\sum_t \gamma^t r_t` (equal to ``returns`` when ``gamma`` was None).
    lengths : ndarray of int (n_episodes,)
        Steps of each episode (for CartPole: steps balanced).
    terminated : ndarray of bool (n_episodes,)
        Whether each episode ended by termination (failure) rather than truncation.
    """

    returns: np.ndarray
    discounted_returns: np.ndarray
    lengths: np.ndarray
    terminated: np.ndarray

    @property
    def mean_return(self) -> float:
        return float(np.mean(self.returns))

    @property
    def mean_length(self) -> float:
        return float(np.mean(self.lengths))

    @property
    def n_episodes(self) -> int:
        return int(self.lengths.size)

    def __repr__(self) -> str:
        return (
            f"RolloutResult(n_episodes={self.n_episodes}, mean_length={self.mean_length:.4g}, "
            f"mean_return={self.mean_return:.4g}, terminated={int(self.terminated.sum())})"
        )


class Policy:
    """Base class: ``policy(states) -> actions``; subclasses implement :meth:`__call__`.

    Attributes
    ----------
    discrete : bool
        True if the actions are integer indices.
    """

    discrete = False

    def __call__(self, states) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def act(self, observation):
        """One action for one observation, as ``env.step`` expects it.

        Discrete policies return a Python ``int``; continuous ones an array of shape
        ``(action_dim,)``.
        """
        s = np.asarray(observation, dtype=np.float64).reshape(1, -1)
        a = self(s)
        if self.discrete:
            return int(np.asarray(a).reshape(-1)[0])
        return np.asarray(a, dtype=np.float64).reshape(-1)

    def evaluate(self, env, n_episodes: int = 10, seed: int | None = None, *, gamma: float | None = None,
                 max_steps: int | None = None) -> RolloutResult:
        """Run ``n_episodes`` episodes with this policy.

        Parameters
        ----------
        env : gymnasium.Env or str
            An environment or a registered id (made with ``gymnasium.make``).
        n_episodes : int >= 1, default 10
        seed : int or None
            Episode ``k`` is reset with ``seed + k`` (None: unseeded).
        gamma : float in [0, 1], optional
            Discount for :attr:`RolloutResult.discounted_returns`.
        max_steps : int, optional
            Extra cap on the steps of one episode (the env's own time limit still applies).
            Needed for envs without a time limit (the LQR env).

        Returns
        -------
        RolloutResult
        """
        import gymnasium

        n_episodes = check_int(n_episodes, "n_episodes", minimum=1)
        if seed is not None:
            seed = check_int(seed, "seed", minimum=0)
        if max_steps is not None:
            max_steps = check_int(max_steps, "max_steps", minimum=1)
        if gamma is not None:
            gamma = check_real(gamma, "gamma", low=0, high=1)
        made = isinstance(env, str)
        if made:
            env = gymnasium.make(env)
        elif not hasattr(env, "reset") or not hasattr(env, "step"):
            raise TypeError(f"env must be a gymnasium.Env or an env id (str), got {type(env).__name__}")
        try:
            return run_episodes(self, [env], n_episodes, seed, gamma=gamma, max_steps=max_steps,
                                discrete=self.discrete)
        finally:
            if made:
                env.close()

    # gymnasium-style alias
    rollout = evaluate


class LinearPolicy(Policy):
    r"""Linear state feedback :math:`a = -Ks` (python-control / :mod:`cvxlspi.lqr` convention).

    Parameters
    ----------
    K : array_like of shape (action_dim, state_dim), or a scalar for 1-D systems
        The thesis calls it L (:math:`a = -Ls`).  ``LinearPolicy(0)`` on a 1-D system is
        the zero-action start of docs/errata.md item 24; for an n-D system pass
        ``np.zeros((action_dim, state_dim))``.
    """

    def __init__(self, K):
        K = np.asarray(K, dtype=np.float64)
        if K.ndim == 0:
            K = K.reshape(1, 1)
        elif K.ndim == 1:
            K = K.reshape(1, -1)
        if K.ndim != 2:
            raise ValueError(f"K must have shape (action_dim, state_dim), got shape {K.shape}")
        if not np.all(np.isfinite(K)):
            raise ValueError("K must be finite, got NaN/inf")
        self.K = K

    @property
    def action_dim(self) -> int:
        return self.K.shape[0]

    @property
    def state_dim(self) -> int:
        return self.K.shape[1]

    def __call__(self, states) -> np.ndarray:
        S = check_matrix(states, "states", n_cols=self.state_dim, cols_label="state_dim (K.shape[1])")
        return -S @ self.K.T

    def __repr__(self) -> str:
        return f"LinearPolicy(K={np.array2string(self.K, precision=6)})"


class ConstantPolicy(Policy):
    """Always the same action: an int (discrete) or an array of shape (action_dim,)."""

    def __init__(self, action):
        if isinstance(action, (numbers.Integral, np.integer)) and not isinstance(action, bool):
            self.discrete = True
            self.action = int(action)
        else:
            a = np.asarray(action, dtype=np.float64).reshape(-1)
            if a.size == 0 or not np.all(np.isfinite(a)):
                raise ValueError(f"action must be an int or a finite array, got {action!r}")
            self.action = a

    def __call__(self, states) -> np.ndarray:
        S = check_matrix(states, "states")
        if self.discrete:
            return np.full(S.shape[0], self.action, dtype=np.int64)
        return np.tile(self.action, (S.shape[0], 1))

    def __repr__(self) -> str:
        return f"ConstantPolicy({self.action!r})"


class RandomPolicy(Policy):
    """Random actions, seeded.

    Exactly one of ``n_actions`` and ``action_dim`` must be given.

    Parameters
    ----------
    n_actions : int, optional
        Uniform over ``{0, ..., n_actions - 1}`` (discrete).
    action_dim : int, optional
        Continuous actions of this dimension: Gaussian ``N(0, scale^2)`` by default (the
        thesis' LQR data policy, scale 1) or uniform on ``[low, high]`` when both are given.
    scale : float, default 1.0
        Standard deviation of the Gaussian actions.
    low, high : float, optional
        Bounds of the uniform actions (both or neither; ``high > low``).
    seed : int or None
        Seed of the policy's own :func:`numpy.random.default_rng`.
    """

    def __init__(self, n_actions=None, *, action_dim=None, scale=1.0, low=None, high=None, seed=None):
        if (n_actions is None) == (action_dim is None):
            raise ValueError("give exactly one of n_actions (discrete) and action_dim (continuous)")
        self.rng = np.random.default_rng(check_seed(seed))
        if n_actions is not None:
            self.discrete = True
            self.n_actions = check_int(n_actions, "n_actions", minimum=1)
        else:
            self.action_dim = check_int(action_dim, "action_dim", minimum=1)
            if (low is None) != (high is None):
                raise ValueError("give both low and high (uniform actions) or neither (Gaussian actions)")
            if low is not None and not float(high) > float(low):
                raise ValueError(f"high must be > low, got low={low!r}, high={high!r}")
            self.scale, self.low, self.high = float(scale), low, high

    def __call__(self, states) -> np.ndarray:
        n = check_matrix(states, "states").shape[0]
        if self.discrete:
            return self.rng.integers(0, self.n_actions, size=n)
        if self.low is not None:
            return self.rng.uniform(self.low, self.high, size=(n, self.action_dim))
        return self.scale * self.rng.standard_normal((n, self.action_dim))

    def __repr__(self) -> str:
        if self.discrete:
            return f"RandomPolicy(n_actions={self.n_actions})"
        return f"RandomPolicy(action_dim={self.action_dim})"


class CallablePolicy(Policy):
    """Wrap a function ``states (n, state_dim) -> actions``.

    Parameters
    ----------
    fn : callable
    discrete : bool, default False
        Whether ``fn`` returns integer action indices.
    """

    def __init__(self, fn, discrete: bool = False):
        if not callable(fn):
            raise TypeError(f"fn must be callable, got {type(fn).__name__}")
        self.fn = fn
        self.discrete = bool(discrete)

    def __call__(self, states) -> np.ndarray:
        return np.asarray(self.fn(check_matrix(states, "states")))

    def __repr__(self) -> str:
        return f"CallablePolicy({getattr(self.fn, '__name__', repr(self.fn))})"


class GreedyPolicy(Policy):
    r"""Greedy policy of a linear Q-function, :math:`\pi(s) = \arg\max_a \phi(s, a)^\top w`.

    Parameters
    ----------
    basis : Basis
        A fitted basis.
    w : array_like (n_features,)
    actions : array_like, optional
        Candidate actions (the action grid); see :func:`cvxlspi.greedy.greedy_actions`.
    method : str, default "auto"
        See :func:`cvxlspi.greedy.greedy_actions`.
    """

    def __init__(self, basis, w, actions=None, method: str = "auto"):
        from cvxlspi.greedy import GreedyStep

        self.basis = basis
        self.w = np.asarray(w, dtype=np.float64).copy()
        self._step = GreedyStep(basis, actions=actions, method=method)
        self.discrete = bool(getattr(basis, "discrete", False))
        self.method = self._step.method

    def __call__(self, states) -> np.ndarray:
        # one gymnasium observation of shape (state_dim,), state_dim > 1: one action (as act);
        # with state_dim == 1 a flat array stays a batch of scalar states
        ds = getattr(self.basis, "state_dim", None)
        if ds is not None and ds > 1 and np.ndim(states) == 1 and np.shape(states)[0] == ds:
            return self.act(states)
        return self._step(self.w, states)

    @property
    def gain(self):
        """K of :math:`a = -Ks` for the closed-form (Quadratic) case, else None.

        Raises :class:`~cvxlspi.greedy.GreedyStepUndefined` when :math:`H_{aa}` is not
        negative definite.
        """
        if self._step.method != "closed-form":
            return None
        return self.basis.greedy_gain(self.w)

    def __repr__(self) -> str:
        return f"GreedyPolicy(basis={self.basis!r}, method={self.method!r})"


def as_policy(policy, *, discrete: bool = False) -> Policy:
    """Return ``policy`` as a :class:`Policy` (wrap plain callables).

    Parameters
    ----------
    policy : Policy or callable
        A :class:`Policy` (returned as is) or a function ``states (n, state_dim) -> actions``.
    discrete : bool, default False
        For a plain callable: whether it returns integer action indices.

    Returns
    -------
    Policy
        ``policy`` itself or a :class:`CallablePolicy` around it.

    Raises
    ------
    TypeError
        Neither a :class:`Policy` nor callable.
    """
    if isinstance(policy, Policy):
        return policy
    if callable(policy):
        return CallablePolicy(policy, discrete=discrete)
    raise TypeError(f"policy must be a Policy or a callable states -> actions, got {type(policy).__name__}")


def run_episodes(predict, envs, n_episodes: int, seed: int | None = None, *, gamma: float | None = None,
                 max_steps: int | None = None, discrete: bool | None = None) -> RolloutResult:
    """The one rollout loop: ``n_episodes`` seeded episodes on a pool of environments, in lockstep.

    Episode ``k`` is reset with ``seed + k`` on the next free environment; all live
    environments advance together, so ``predict`` is called once per time step on the batch
    of their observations (with one environment the episodes run one after the other).

    Parameters
    ----------
    predict : callable
        ``(m, state_dim) -> (m,)`` integer or ``(m, action_dim)`` float actions.
    envs : sequence of gymnasium.Env
    n_episodes : int >= 1
    seed : int or None
    gamma : float in [0, 1], optional
        Discount of :attr:`RolloutResult.discounted_returns`.
    max_steps : int, optional
        Extra cap on the steps of one episode.
    discrete : bool, optional
        Step with Python ints (discrete) or float arrays; None: integer dtype means discrete.

    Returns
    -------
    RolloutResult
        Episodes in the order of their index ``k``, whatever environment ran them.
    """
    g = 1.0 if gamma is None else float(gamma)
    rets, drets = np.zeros(n_episodes), np.zeros(n_episodes)
    lens, terms = np.zeros(n_episodes, dtype=np.int64), np.zeros(n_episodes, dtype=bool)
    live = {}  # env slot -> [episode, observation, discount]
    next_episode = 0

    def start(slot):
        nonlocal next_episode
        k = next_episode
        next_episode += 1
        obs, _ = envs[slot].reset(seed=None if seed is None else seed + k)
        live[slot] = [k, obs, 1.0]

    for slot in range(min(len(envs), n_episodes)):
        start(slot)
    while live:
        slots = list(live)
        obs = np.stack([np.asarray(live[j][1], dtype=np.float64).reshape(-1) for j in slots])
        acts = np.asarray(predict(obs))
        integer = np.issubdtype(acts.dtype, np.integer) if discrete is None else discrete
        for j, a in zip(slots, acts if acts.ndim else acts.reshape(1)):
            k, _, disc = live[j]
            o, r, terminated, truncated, _ = envs[j].step(int(a) if integer else np.asarray(a, dtype=np.float64)
                                                          .reshape(-1))
            rets[k] += float(r)
            drets[k] += disc * float(r)
            lens[k] += 1
            live[j][1], live[j][2] = o, disc * g
            if terminated or truncated or (max_steps is not None and lens[k] >= max_steps):
                terms[k] = bool(terminated)
                del live[j]
                if next_episode < n_episodes:
                    start(j)
    return RolloutResult(returns=rets, discounted_returns=drets, lengths=lens, terminated=terms)
