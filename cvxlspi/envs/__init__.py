"""Gymnasium environments of cvxlspi.

``import cvxlspi`` registers them as ``cvxlspi/LQR-v0`` (:class:`LQREnv`),
``cvxlspi/CartPoleBalance-v0`` (:class:`CartPoleBalance`) and
``cvxlspi/InvertedPendulum-v0`` (:class:`InvertedPendulum`).
"""

from cvxlspi.envs.cartpole import CartPoleBalance
from cvxlspi.envs.lqr_env import LQREnv
from cvxlspi.envs.pendulum import InvertedPendulum

__all__ = ["CartPoleBalance", "InvertedPendulum", "LQREnv"]
