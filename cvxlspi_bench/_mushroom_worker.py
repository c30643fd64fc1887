"""Worker run inside MushroomRL's own virtualenv: MushroomRL's ``LSPI`` on a batch read from ``.npz``.

``python _mushroom_worker.py IN1.npz OUT1.npz [IN2.npz OUT2.npz ...]`` (one fit per pair). It imports numpy and ``mushroom_rl`` only (not
cvxlspi, which is not installed in that venv) and reads and writes with ``allow_pickle=False``.

Input arrays: ``states, actions, rewards, next_states, absorbing, last`` (the batch, one row per
transition), ``gamma, max_iter, n_actions, epsilon`` (scalars), ``zero_terminal_features`` (0/1),
and the state features, either

- ``features = "laplace"`` with ``M``, ``bounds`` (half-widths L_j) and ``constant``: MushroomRL
  ``Features(n_outputs=..., function=...)`` with the Laplace eigenfunctions written out here
  again, one state at a time (an independent route to the runner's vectorised basis), or
- ``features = "table"`` with ``table`` (the state features of every state and next state):
  the batch's states are replaced by their row index in ``table`` and the features look it up.

Output arrays: ``weights`` (one row per iteration, MushroomRL's ``get_weights()`` order),
``phi`` (the state-action features MushroomRL builds for ``(states, actions)`` with its
``get_action_features``), ``n_iter``, ``stop`` (``"epsilon"`` or ``"max_iter"``), ``fit_time``
and the versions of mushroom_rl, numpy and python.
"""

import sys
import time

import numpy as np


class _Cap(Exception):
    """Raised from ``set_weights`` when the iteration cap is reached (MushroomRL's loop has no cap)."""


def _laplace_features(M, bounds, constant):
    """ψ(s) = [1,] ⊗_j L_j^{-1/2} sin(π k (s_j + L_j) / (2 L_j)), k = 1..M, C order (last index fastest)."""
    k = np.arange(1, M + 1, dtype=np.float64)
    bounds = np.asarray(bounds, dtype=np.float64)

    def psi(s):
        s = np.asarray(s, dtype=np.float64).reshape(-1)
        out = np.ones(1)
        for x, L in zip(s, bounds):
            out = np.multiply.outer(out, np.sin(np.pi * k * (x + L) / (2.0 * L)) / np.sqrt(L)).ravel()
        return np.concatenate([[1.0], out]) if constant else out

    return psi, int(M ** bounds.size + int(constant))


def fit_one(src, dst):
    """One MushroomRL LSPI fit: the batch and features of ``src``, the iterates and Φ written to ``dst``."""
    from mushroom_rl.algorithms.value import LSPI
    from mushroom_rl.core import MDPInfo
    from mushroom_rl.features import Features, get_action_features
    from mushroom_rl.policy import EpsGreedy
    from mushroom_rl.utils.dataset import parse_dataset
    from mushroom_rl.utils.spaces import Box, Discrete
    import mushroom_rl

    with np.load(src, allow_pickle=False) as f:
        d = {k: f[k] for k in f.files}
    n_actions, max_iter = int(d["n_actions"]), int(d["max_iter"])
    S, S2 = d["states"], d["next_states"]
    absorbing = d["absorbing"].astype(bool)
    kind = str(d["features"])
    if kind == "laplace":
        psi, k = _laplace_features(int(d["M"]), d["bounds"], bool(d["constant"]))
        low, high = -np.asarray(d["bounds"], dtype=float), np.asarray(d["bounds"], dtype=float)
    elif kind == "table":
        table = d["table"]
        k = table.shape[1]
        psi = lambda i: table[int(np.asarray(i).reshape(-1)[0])]  # noqa: E731
        S = np.arange(len(S), dtype=np.float64)[:, None]  # states -> rows 0..n-1, next states -> n..2n-1
        S2 = len(S) + np.arange(len(S2), dtype=np.float64)[:, None]
        low, high = np.zeros(1), np.array([float(len(table))])
    else:
        raise ValueError(f"features must be 'laplace' or 'table', got {kind!r}")
    if bool(d["zero_terminal_features"]):
        # the variant that zeroes ψ(s') at absorbing states (terminated rows do not bootstrap)
        base = psi
        terminal = {tuple(np.asarray(s, dtype=np.float64).reshape(-1)) for s in S2[absorbing]}
        psi = lambda s: np.zeros(k) if tuple(np.asarray(s, dtype=np.float64).reshape(-1)) in terminal else base(s)  # noqa: E731
        if kind == "laplace" and any(tuple(s) in terminal for s in S):
            raise ValueError("a terminal next state is also a start state; zeroing its features is ambiguous")
    features = Features(n_outputs=k, function=psi)
    mdp_info = MDPInfo(Box(low, high), Discrete(n_actions), float(d["gamma"]), 500)
    approximator_params = dict(input_shape=(k,), output_shape=(n_actions,), n_actions=n_actions)
    agent = LSPI(mdp_info, EpsGreedy(epsilon=0.0), approximator_params=approximator_params,
                 epsilon=float(d["epsilon"]), features=features)
    dataset = [(S[i], np.array([d["actions"][i]]), float(d["rewards"][i]), S2[i], bool(absorbing[i]), bool(d["last"][i]))
               for i in range(len(S))]

    iterates = []
    approximator = agent.approximator
    set_weights = approximator.set_weights

    def record(w):
        set_weights(w)
        iterates.append(np.array(w, dtype=np.float64).ravel())
        if len(iterates) >= max_iter:
            raise _Cap

    approximator.set_weights = record
    stop = "epsilon"
    t0 = time.perf_counter()
    try:
        agent.fit(dataset)
    except _Cap:
        stop = "max_iter"
    fit_time = time.perf_counter() - t0
    phi_s, a, _, _, _, _ = parse_dataset(dataset, agent.phi)
    phi = get_action_features(phi_s, a, n_actions)
    np.savez(dst, weights=np.array(iterates), phi=phi, n_iter=len(iterates), stop=stop, fit_time=fit_time,
             mushroom_rl=mushroom_rl.__version__, numpy=np.__version__, python=sys.version.split()[0])


def main(argv):
    if len(argv) < 2 or len(argv) % 2:
        raise SystemExit(f"usage: _mushroom_worker.py IN.npz OUT.npz [IN.npz OUT.npz ...]; got {len(argv)} arguments")
    for src, dst in zip(argv[::2], argv[1::2]):
        fit_one(src, dst)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
