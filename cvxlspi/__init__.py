"""cvxlspi: regularized least-squares policy iteration.

Approximate policy iteration with a linear Q-function ``Q(s, a) = phi(s, a) @ w``
learned from a fixed batch of transitions. Each policy-evaluation step is a convex
regression on a pair ``(A, b)`` (LSTD-Q fixed point or Bellman residual), stated in
cvxpy and solved by any solver of the :mod:`solvers` package.

Importing :mod:`cvxlspi` registers its gymnasium environments:
``cvxlspi/LQR-v0``, ``cvxlspi/CartPoleBalance-v0`` and ``cvxlspi/InvertedPendulum-v0``.
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

# Public names resolved lazily so that ``import cvxlspi`` stays cheap (no numba or
# cvxpy import until something needs them).
_LAZY = {
    "Transitions": "cvxlspi.transitions",
    "collect": "cvxlspi.transitions",
    "LQR": "cvxlspi.lqr",
    "LSPI": "cvxlspi.policy_iteration",
    "bases": "cvxlspi.bases",
    "lqr": "cvxlspi.lqr",
    "envs": "cvxlspi.envs",
    "evaluation": "cvxlspi.evaluation",
    "greedy": "cvxlspi.greedy",
    "policies": "cvxlspi.policies",
    "LinearPolicy": "cvxlspi.policies",
    "GreedyPolicy": "cvxlspi.policies",
    "RandomPolicy": "cvxlspi.policies",
    "build_problem": "cvxlspi.evaluation",
}

__all__ = sorted(_LAZY) + ["__version__"]


def __getattr__(name: str):
    if name in _LAZY:
        module = importlib.import_module(_LAZY[name])
        value = module if _LAZY[name].endswith("." + name) else getattr(module, name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'cvxlspi' has no attribute {name!r}")


def __dir__():
    return __all__


def _register_envs() -> None:
    import gymnasium

    # Time limits are registered through gymnasium (so ``gym.make(id, max_episode_steps=N)``
    # can lengthen as well as shorten an episode); the envs' own limits are switched off.
    specs = {
        "cvxlspi/LQR-v0": ("cvxlspi.envs.lqr_env:LQREnv", None, {}),
        "cvxlspi/CartPoleBalance-v0": ("cvxlspi.envs.cartpole:CartPoleBalance", 200, {"max_episode_steps": None}),
        "cvxlspi/InvertedPendulum-v0": ("cvxlspi.envs.pendulum:InvertedPendulum", 3000, {"max_episode_steps": None}),
    }
    for env_id, (entry_point, limit, kwargs) in specs.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point, max_episode_steps=limit, kwargs=kwargs)


_register_envs()
