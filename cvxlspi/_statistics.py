r"""The p × p statistics of a chunk of rows: the unit of work of the chunked and dask routes.

See :class:`cvxlspi.evaluation.Evaluator` for where they enter the linear system.
"""

from __future__ import annotations

import numpy as np

__all__ = ["chunk_statistics", "masked_next_features", "sum_statistics"]


def masked_next_features(basis, next_states, next_actions, mask) -> np.ndarray:
    r"""Rows :math:`m_i\,\phi(s'_i, a'_i)` (separable product, or a direct evaluation for Quadratic)."""
    if hasattr(basis, "greedy_gain"):  # cheap direct evaluation (Quadratic)
        F = basis(next_states, next_actions)
    else:
        F = basis.state_factor(next_states) * basis.action_factor(next_actions)
    return F if mask.all() else F * mask[:, None]


def _block_cross(a, X, b, Y, n_actions: int) -> np.ndarray:
    r"""ΦᵀΦ″ for block features :math:`\phi = e_a \otimes x`, :math:`\phi'' = e_b \otimes y` (ActionBlocks).

    Only the rows with :math:`a_i = i` and :math:`b_i = j` contribute to block (i, j): the cost is
    N k² instead of N p² for p = n_actions · k.
    """
    k = X.shape[1]
    out = np.zeros((n_actions * k, n_actions * k))
    for i in range(n_actions):
        ri = a == i
        for j in range(n_actions):
            rows = ri & (b == j)
            if rows.any():
                out[i * k:(i + 1) * k, j * k:(j + 1) * k] = X[rows].T @ Y[rows]
    return out


def _block_vec(a, X, r, n_actions: int) -> np.ndarray:
    k = X.shape[1]
    out = np.zeros(n_actions * k)
    for i in range(n_actions):
        rows = a == i
        if rows.any():
            out[i * k:(i + 1) * k] = X[rows].T @ r[rows]
    return out


def chunk_statistics(basis, gamma, evaluation, states, actions, rewards, next_states, next_actions, masks,
                     rewards2=None, gram: bool = True) -> dict:
    r"""The p × p statistics of one chunk of rows: the unit of work of the chunked and dask routes.

    Returns a dict of arrays to be summed over chunks: ``"lstdq"``: ``G`` = ΦᵀΦ, ``T`` = ΦᵀΦ′,
    ``Pr`` = Φᵀr; ``"brm"``: ``CC`` = CᵀC, ``Cr`` = Cᵀr, ``rr`` = rᵀr; ``"brm-double"``:
    ``C12`` = C₁ᵀC₂, ``m1`` = C₁ᵀr₂, ``m2`` = C₂ᵀr₁, ``rr`` = r₁ᵀr₂. ``next_states``,
    ``next_actions`` and ``masks`` are lists with one entry per next-state set. ``gram=False``
    leaves out ``G`` and ``Pr``, which do not depend on the policy.

    For :class:`~cvxlspi.bases.ActionBlocks` the products are formed block by block from the
    state features (n_actions² times fewer operations than on the dense features); C = Φ − γΦ′
    then enters through its expansion, e.g. CᵀC = ΦᵀΦ − γ(ΦᵀΦ′ + Φ′ᵀΦ) + γ²Φ′ᵀΦ′.
    """
    if getattr(basis, "discrete", False):
        return _block_statistics(basis, gamma, evaluation, states, actions, rewards, next_states, next_actions,
                                 masks, rewards2, gram)
    Phi = basis(states, actions)
    F = [masked_next_features(basis, S2, a, m) for S2, a, m in zip(next_states, next_actions, masks)]
    if evaluation == "lstdq":
        out = {"T": Phi.T @ F[0]}
        if gram:
            out.update(G=Phi.T @ Phi, Pr=Phi.T @ rewards)
        return out
    if evaluation == "brm":
        C = Phi - gamma * F[0]
        return {"CC": C.T @ C, "Cr": C.T @ rewards, "rr": np.array(rewards @ rewards)}
    C1, C2 = Phi - gamma * F[0], Phi - gamma * F[1]
    return {"C12": C1.T @ C2, "m1": C1.T @ rewards2, "m2": C2.T @ rewards, "rr": np.array(rewards @ rewards2)}


def _block_statistics(basis, g, evaluation, states, actions, rewards, next_states, next_actions, masks, rewards2,
                      gram) -> dict:
    na = basis.n_actions
    a = np.asarray(actions)
    psi = basis.state_features(states)
    nxt = [basis.state_features(S2) * m[:, None] for S2, m in zip(next_states, masks)]
    b = [np.asarray(x) for x in next_actions]
    if evaluation == "lstdq":
        out = {"T": _block_cross(a, psi, b[0], nxt[0], na)}
        if gram:
            out.update(G=_block_cross(a, psi, a, psi, na), Pr=_block_vec(a, psi, rewards, na))
        return out
    G = _block_cross(a, psi, a, psi, na)
    if evaluation == "brm":
        T = _block_cross(a, psi, b[0], nxt[0], na)
        CC = G - g * (T + T.T) + g**2 * _block_cross(b[0], nxt[0], b[0], nxt[0], na)
        Cr = _block_vec(a, psi, rewards, na) - g * _block_vec(b[0], nxt[0], rewards, na)
        return {"CC": CC, "Cr": Cr, "rr": np.array(rewards @ rewards)}
    T1 = _block_cross(a, psi, b[0], nxt[0], na)  # ΦᵀΦ′₁
    T2 = _block_cross(a, psi, b[1], nxt[1], na)  # ΦᵀΦ′₂
    C12 = G - g * T2 - g * T1.T + g**2 * _block_cross(b[0], nxt[0], b[1], nxt[1], na)
    m1 = _block_vec(a, psi, rewards2, na) - g * _block_vec(b[0], nxt[0], rewards2, na)
    m2 = _block_vec(a, psi, rewards, na) - g * _block_vec(b[1], nxt[1], rewards, na)
    return {"C12": C12, "m1": m1, "m2": m2, "rr": np.array(rewards @ rewards2)}


def sum_statistics(parts) -> dict:
    total = {k: np.array(v, dtype=np.float64, copy=True) for k, v in parts[0].items()}
    for part in parts[1:]:
        for k, v in part.items():
            total[k] += v
    return total
