"""Cart-Pole as the thesis uses it (``cvxlspi/CartPoleBalance-v0``)."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.envs.classic_control.cartpole import CartPoleEnv

from cvxlspi._validation import check_max_steps, check_real

__all__ = ["CartPoleBalance"]

_RENDER_INSTALL = 'pip install "cvxlspi[render]"  (or "gymnasium[classic-control]")'


def _require_pygame() -> None:
    """Rendering is optional, as in gymnasium: fail at construction, naming the extra."""
    try:
        import pygame  # noqa: F401
    except ImportError:
        raise gym.error.DependencyNotInstalled(
            f"render_mode needs pygame, which is not installed; run `{_RENDER_INSTALL}`, "
            "or pass render_mode=None"
        ) from None


class CartPoleBalance(gym.Env):
    """Gymnasium's CartPole-v1 dynamics seen through the thesis' eyes (Sec. 5.2, 6.2).

    Observation :math:`[\\theta, \\dot\\theta]`, reward :math:`-\\theta^2`, actions
    ``Discrete(2)``: 0 = push left (-10 N), 1 = push right (+10 N) (the thesis'
    {-1, +1}).

    Parameters
    ----------
    max_episode_steps : int or None, default 200
        Time limit: ``truncated=True`` once this many steps were taken (the
        thesis' success criterion is 200 steps; CartPole-v1's limit is 500).
        None = no limit.
    theta_threshold_deg : float, default 12.0
        Pole angle at which the episode terminates.  Gymnasium uses 12°; the
        thesis text says 15° but its sample counts match 12° (docs/errata.md item 25).
        The cart-position limit :math:`|x| > 2.4` is gymnasium's.
    reward_timing : {"next", "current"}, default "next"
        Whether the reward uses the angle of the state reached by the step
        (:math:`-\\theta_{t+1}^2`) or of the state it started from
        (:math:`-\\theta_t^2`).  The thesis does not say (docs/errata.md item 26).
    dtype : numpy float dtype, default float64
        dtype of the observations.
    render_mode : None or "rgb_array" or "human"
        Passed to gymnasium's CartPole renderer.  Rendering is optional, as in
        gymnasium: it needs pygame (extra ``cvxlspi[render]``), and asking for a
        render mode without it raises ``gymnasium.error.DependencyNotInstalled``
        here, at construction.  Without a render mode pygame is never imported.

    Notes
    -----
    The dynamics, termination rule and start distribution :math:`U(-0.05, 0.05)^4`
    are gymnasium's ``CartPoleEnv`` (Euler, :math:`\\tau = 0.02` s); the start state
    is drawn from this env's ``np_random``.  ``terminated`` is the pole/cart
    failure; ``truncated`` only the time limit (as with gymnasium's ``TimeLimit``,
    both are True when the pole falls on the last allowed step).  ``info["state"]`` holds the full
    state :math:`[x, \\dot x, \\theta, \\dot\\theta]` (float64) after the step.

    The registered id ``cvxlspi/CartPoleBalance-v0`` is built with this env's own
    limit switched off (``max_episode_steps=None``) and gymnasium's ``TimeLimit``
    wrapper doing the truncation (200 steps by default), so
    ``gymnasium.make("cvxlspi/CartPoleBalance-v0", max_episode_steps=k)`` both
    shortens and lengthens episodes (e.g. ``k = 500``, CartPole-v1's limit).
    Constructing the class directly uses the ``max_episode_steps`` argument
    above instead.

    ``gymnasium.utils.env_checker.check_env`` passes on ``env.unwrapped``; its
    render check (which makes the env once per declared render mode) needs
    pygame, exactly as for gymnasium's own CartPole-v1, so without pygame pass
    ``skip_render_check=True``.  Stepping after termination warns, as
    CartPole-v1 does.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 50}

    def __init__(
        self,
        max_episode_steps: int | None = 200,
        theta_threshold_deg: float = 12.0,
        reward_timing: str = "next",
        dtype=np.float64,
        render_mode: str | None = None,
    ):
        theta_threshold_deg = check_real(theta_threshold_deg, "theta_threshold_deg", low=0, high=90,
                                         low_open=True, high_open=True)
        if reward_timing not in ("next", "current"):
            raise ValueError(f"reward_timing must be 'next' or 'current', got {reward_timing!r}")
        dtype = np.dtype(dtype)
        if dtype not in (np.dtype(np.float32), np.dtype(np.float64)):
            raise ValueError(f"dtype must be float32 or float64, got {dtype}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}"
            )
        if render_mode is not None:
            _require_pygame()
        self.max_episode_steps = check_max_steps(max_episode_steps)
        self.reward_timing = reward_timing
        self.render_mode = render_mode
        self._cp = CartPoleEnv(render_mode=render_mode)
        self._cp.theta_threshold_radians = float(theta_threshold_deg) * 2 * math.pi / 360
        self.theta_threshold_radians = self._cp.theta_threshold_radians
        self.x_threshold = self._cp.x_threshold
        self._dtype = dtype
        # after a failure |theta| exceeds the threshold by one Euler step at most
        high = np.array([2 * self.theta_threshold_radians, np.inf], dtype=dtype)
        self.observation_space = spaces.Box(-high, high, dtype=dtype)
        self.action_space = spaces.Discrete(2)
        self._t = 0

    @property
    def state(self) -> np.ndarray | None:
        """Full CartPole state ``[x, x_dot, theta, theta_dot]`` (a copy)."""
        return None if self._cp.state is None else np.array(self._cp.state, dtype=np.float64)

    def _obs(self) -> np.ndarray:
        return np.array(self._cp.state[2:4], dtype=self._dtype)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        # gymnasium's CartPoleEnv.reset, but drawn from this env's generator
        self._cp.state = self.np_random.uniform(low=-0.05, high=0.05, size=(4,))
        self._cp.steps_beyond_terminated = None
        self._t = 0
        if self.render_mode == "human":
            self._cp.render()
        return self._obs(), {"state": self.state}

    def step(self, action):
        if self._cp.state is None:
            raise RuntimeError("call reset() before step()")
        if not self.action_space.contains(action):
            raise ValueError(f"action must be 0 (push left) or 1 (push right), got {action!r}")
        theta_before = float(self._cp.state[2])
        _, _, terminated, _, _ = self._cp.step(int(action))
        self._t += 1
        theta = float(self._cp.state[2]) if self.reward_timing == "next" else theta_before
        truncated = self.max_episode_steps is not None and self._t >= self.max_episode_steps
        return self._obs(), -(theta**2), bool(terminated), bool(truncated), {"state": self.state}

    def render(self):
        return self._cp.render()

    def close(self):
        self._cp.close()
