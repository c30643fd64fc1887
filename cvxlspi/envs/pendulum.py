"""Inverted pendulum of Lagoudakis & Parr (2003) (``cvxlspi/InvertedPendulum-v0``)."""

from __future__ import annotations

import numbers

import gymnasium as gym
import numpy as np
from gymnasium import logger, spaces

from cvxlspi._validation import check_max_steps, check_real

__all__ = ["InvertedPendulum"]


class InvertedPendulum(gym.Env):
    """Balance a pendulum on a cart with three noisy forces (the LSPI benchmark).

    State :math:`(\\theta, \\dot\\theta)`, with equation of motion

    .. math::

        \\ddot\\theta = \\frac{g\\sin\\theta - \\alpha m l \\dot\\theta^2 \\sin(2\\theta)/2
                             - \\alpha \\cos\\theta \\, u}
                            {4l/3 - \\alpha m l \\cos^2\\theta},
        \\qquad \\alpha = \\frac{1}{m + M},

    :math:`g = 9.8`, :math:`m = 2`, :math:`M = 8`, :math:`l = 0.5`.  Actions
    ``Discrete(3)``: 0, 1, 2 = -50, 0, +50 N, to which uniform noise in
    :math:`[-10, 10]` N is added.  The force is held for :math:`\\Delta t = 0.1` s.
    The episode fails when :math:`|\\theta| > \\pi/2`: reward -1 and
    ``terminated``; every other step has reward 0.

    Parameters
    ----------
    max_episode_steps : int or None, default 3000
        Time limit (Lagoudakis & Parr evaluate policies for up to 3000 steps,
        i.e. 5 minutes); None = no limit.
    init_scale : float, default 0.1
        Start state :math:`(\\theta_0, \\dot\\theta_0) \\sim U(-s, s)^2` with
        ``s = init_scale`` — "a randomly perturbed state close to the equilibrium"
        (LP03 do not give the distribution; this choice is ours).
        ``reset(options={"state": (theta, theta_dot)})`` starts elsewhere.
    noise : float, default 10.0
        Half-width of the uniform force noise (N).
    dt : float, default 0.1
        Control interval (s).
    n_substeps : int, default 10
        The ODE is integrated with classical Runge-Kutta 4 in ``n_substeps``
        equal sub-steps of ``dt`` with the (noisy) force held constant.
    render_mode : None
        No rendering is implemented.

    Notes
    -----
    The noise is drawn from ``self.np_random``.  :meth:`sample_next` gives an
    independent next state from the same (s, a) for double sampling.  The
    discount used by LP03 is 0.95 (not part of the env).

    References
    ----------
    M. G. Lagoudakis and R. Parr, "Least-squares policy iteration", JMLR 4,
    pp. 1107-1149, 2003, Sec. 9.1 (after Wang, Tanaka & Griffin, 1996).
    """

    metadata = {"render_modes": []}

    g = 9.8
    m = 2.0
    M = 8.0
    l = 0.5  # noqa: E741  (the paper's symbol)
    forces = (-50.0, 0.0, 50.0)

    def __init__(
        self,
        max_episode_steps: int | None = 3000,
        init_scale: float = 0.1,
        noise: float = 10.0,
        dt: float = 0.1,
        n_substeps: int = 10,
        render_mode: str | None = None,
    ):
        self.max_episode_steps = check_max_steps(max_episode_steps)
        self.init_scale = check_real(init_scale, "init_scale", low=0.0)
        self.noise = check_real(noise, "noise", low=0.0)
        self.dt = check_real(dt, "dt", low=0.0, low_open=True)
        if isinstance(n_substeps, bool) or not isinstance(n_substeps, numbers.Integral):
            raise TypeError(f"n_substeps must be an int, got {type(n_substeps).__name__}")
        if n_substeps < 1:
            raise ValueError(f"n_substeps must be >= 1, got {n_substeps}")
        self.n_substeps = int(n_substeps)
        if render_mode is not None:
            raise ValueError(f"render_mode must be None (no rendering), got {render_mode!r}")
        self.render_mode = None
        self.alpha = 1.0 / (self.m + self.M)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float64)
        self.action_space = spaces.Discrete(3)
        self._state: np.ndarray | None = None
        self._t = 0
        self._steps_beyond_terminated: int | None = None

    # ------------------------------------------------------------- dynamics
    def _accel(self, theta, theta_dot, u):
        a, m, l = self.alpha, self.m, self.l
        num = self.g * np.sin(theta) - a * m * l * theta_dot**2 * np.sin(2 * theta) / 2 - a * np.cos(theta) * u
        return num / (4 * l / 3 - a * m * l * np.cos(theta) ** 2)

    def _integrate(self, theta, theta_dot, u):
        """RK4 over dt (vectorised over arrays of states/forces)."""
        h = self.dt / self.n_substeps
        for _ in range(self.n_substeps):
            k1x, k1v = theta_dot, self._accel(theta, theta_dot, u)
            k2x, k2v = theta_dot + h / 2 * k1v, self._accel(theta + h / 2 * k1x, theta_dot + h / 2 * k1v, u)
            k3x, k3v = theta_dot + h / 2 * k2v, self._accel(theta + h / 2 * k2x, theta_dot + h / 2 * k2v, u)
            k4x, k4v = theta_dot + h * k3v, self._accel(theta + h * k3x, theta_dot + h * k3v, u)
            theta = theta + h / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
            theta_dot = theta_dot + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        return theta, theta_dot

    def _check_action(self, action) -> int:
        if not self.action_space.contains(action):
            raise ValueError(f"action must be 0 (-50 N), 1 (0 N) or 2 (+50 N), got {action!r}")
        return int(action)

    # ------------------------------------------------------------------ API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start at :math:`U(-s, s)^2` (``s = init_scale``) or at ``options["state"]``."""
        super().reset(seed=seed)
        if options and options.get("state") is not None:
            s = np.asarray(options["state"], dtype=np.float64).reshape(-1)
            if s.shape != (2,) or not np.all(np.isfinite(s)):
                raise ValueError(
                    f"options['state'] must be a finite (theta, theta_dot), got {options['state']!r}"
                )
        else:
            s = self.np_random.uniform(-self.init_scale, self.init_scale, size=2)
        self._state = s
        self._t = 0
        self._steps_beyond_terminated = None
        return s.copy(), {}

    def step(self, action):
        """Advance one control interval; stepping after termination warns (as CartPole-v1 does)."""
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        a = self._check_action(action)
        if self._steps_beyond_terminated is not None:
            # gymnasium's CartPoleEnv convention: keep simulating, warn once per episode
            if self._steps_beyond_terminated == 0:
                logger.warn(
                    "You are calling 'step()' even though this environment has already returned "
                    "terminated = True. You should always call 'reset()' once you receive "
                    "'terminated = True' -- any further steps are undefined behavior."
                )
            self._steps_beyond_terminated += 1
        u = self.forces[a] + self.np_random.uniform(-self.noise, self.noise)
        theta, theta_dot = self._integrate(self._state[0], self._state[1], u)
        self._state = np.array([theta, theta_dot], dtype=np.float64)
        self._t += 1
        terminated = bool(abs(theta) > np.pi / 2)
        if terminated and self._steps_beyond_terminated is None:
            self._steps_beyond_terminated = 0
        truncated = self.max_episode_steps is not None and self._t >= self.max_episode_steps
        return self._state.copy(), -1.0 if terminated else 0.0, terminated, bool(truncated), {}

    def outcome(self, state, action, next_state) -> tuple[float, bool]:
        r"""Reward and termination of the transition to ``next_state`` (double-sampling hook).

        Terminated iff :math:`|\theta'| > \pi/2`, with reward −1 then and 0 otherwise
        (the same rule as :meth:`step`).
        """
        theta = float(np.asarray(next_state, dtype=np.float64).reshape(-1)[0])
        terminated = bool(abs(theta) > np.pi / 2)
        return (-1.0 if terminated else 0.0), terminated

    def sample_next(self, state, action, rng=None) -> np.ndarray:
        """An independent next state from ``(state, action)`` (double sampling).

        Parameters
        ----------
        state : array_like, shape (2,) or (N, 2)
        action : int or array_like of int, shape () or (N,)
        rng : numpy.random.Generator or int or None
            Source of the force noise (the env's ``np_random`` is untouched).

        Returns
        -------
        ndarray, shape (2,) or (N, 2)

        Raises
        ------
        ValueError
            If ``state`` is not of shape (2,) or (N, 2) (e.g. a (3, 4) array is
            rejected, not read as 6 states), is not finite, or ``action`` does not
            hold one value in {0, 1, 2} per state.
        """
        s = np.asarray(state, dtype=np.float64)
        # only (2,) and (N, 2) are states; never reshape other layouts into made-up states
        if s.ndim not in (1, 2) or s.shape[-1] != 2:
            raise ValueError(f"state must have shape (2,) or (N, 2), got {s.shape}")
        if not np.all(np.isfinite(s)):
            raise ValueError("state must be finite, got non-finite entries")
        single = s.ndim == 1
        S = s.reshape(1, 2) if single else s
        acts = np.asarray(action).reshape(-1)
        if acts.shape[0] != S.shape[0] or not np.all(np.isin(acts, (0, 1, 2))):
            raise ValueError(
                f"action must hold {S.shape[0]} value(s) in {{0, 1, 2}}, got {action!r}"
            )
        rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        u = np.asarray(self.forces)[acts.astype(int)] + rng.uniform(-self.noise, self.noise, size=S.shape[0])
        theta, theta_dot = self._integrate(S[:, 0], S[:, 1], u)
        out = np.stack([theta, theta_dot], axis=1)
        return out[0] if single else out
