r"""Policy evaluation as one convex regression problem of the :mod:`solvers` package.

For a batch of transitions :math:`(s_i, a_i, r_i, s'_i)`, a basis :math:`\phi` and the
actions :math:`a'_i = \pi(s'_i)` of the evaluated policy, write

.. math::

    \Phi = [\phi(s_i, a_i)^\top]_i, \qquad \Phi' = [m_i\, \phi(s'_i, a'_i)^\top]_i, \qquad
    C = \Phi - \gamma \Phi',

where :math:`m_i \in \{0, 1\}` masks the bootstrap term of terminated transitions (see
*Terminal transitions*). The three evaluation rules give a pair :math:`(A, b)`:

``"lstdq"`` — LSTD-Q / least-squares fixed point (thesis eq. 3.22–3.24, ERRATA 3)
    :math:`A = \Phi^\top C / N,\ b = \Phi^\top r / N` (square, p × p).
``"brm"`` — Bellman-residual minimisation, BRPI (thesis eq. 3.20–3.21, ERRATA 2)
    :math:`A = C / \sqrt N,\ b = r / \sqrt N` (N × p). Biased under stochastic transitions
    (ERRATA 5: the limit Gram is :math:`C^\top\Delta C + \gamma^2 E[\mathrm{Cov}\,\phi']`).
``"brm-double"`` — double-sampled, unbiased BRM (ERRATA 5; not in the thesis)
    Two independent next states :math:`s'_{i,1}, s'_{i,2}` from the same :math:`(s_i, a_i)`
    give :math:`C_1, C_2` and the unbiased estimate of the squared Bellman residual

    .. math::

        f(w) = \frac1N \sum_i (r_{1,i} - c_{1,i}^\top w)(r_{2,i} - c_{2,i}^\top w)
             = w^\top M w - 2 m^\top w + \kappa,

    :math:`M = \tfrac{1}{2N}(C_1^\top C_2 + C_2^\top C_1)`,
    :math:`m = \tfrac{1}{2N}(C_1^\top r_2 + C_2^\top r_1)`, :math:`\kappa = r_1^\top r_2 / N`,
    where :math:`r_{k,i}` is the reward of the k-th sample and :math:`C_k` uses the mask
    :math:`m_{k,i}` of its termination flag (``rewards2`` / ``terminated2`` of the
    transitions). Without ``rewards2`` the second reward is taken equal to the first — right
    only when the reward depends on :math:`(s, a)` alone, *not* on :math:`s'` (it does on the
    InvertedPendulum, :math:`r = -1` iff :math:`s'` is terminal); without ``terminated2`` a
    batch with any terminated transition is refused (``ValueError``).
    With the eigendecomposition :math:`M = V\Lambda V^\top` and :math:`\Lambda \succeq 0`
    we write :math:`f(w) = \|b - Aw\|_2^2` *exactly* with the (p + 1) × p factor

    .. math::

        A = \begin{bmatrix} \Lambda^{1/2} V^\top \\ 0 \end{bmatrix}, \qquad
        b = \begin{bmatrix} \Lambda^{-1/2} V^\top m \\ \sqrt{\delta} \end{bmatrix}, \qquad
        \delta = \kappa - m^\top M^{+} m \ (\ge 0),

    (entries of :math:`\Lambda^{-1/2}V^\top m` for zero eigenvalues are set to 0). So the
    squared-loss kinds minimise :math:`f` plus the penalty, and the square-root kinds
    minimise :math:`\sqrt{f}` plus the penalty, the same meaning as for ``"brm"``.

    **Limits.** For finite N, :math:`M` can be indefinite and :math:`\delta` negative (f is
    an unbiased estimate, not a sum of squares). ``psd="clip"`` (default) sets negative
    eigenvalues (below a round-off threshold) and a negative δ to 0, and
    :attr:`LinearSystem.n_clipped` / ``min_eigenvalue`` say so; ``psd="raise"`` raises
    ``ValueError`` instead. The clipped problem is *not* simply "the nearest PSD version of
    f": (i) clipping the eigenvalues gives the nearest PSD matrix to M (Frobenius norm), but
    the factor also drops the component of m outside the kept eigenvectors (for the
    unregularised problem that is the minimum-norm minimiser on the kept subspace; f itself
    is unbounded below along a negative eigenvector with :math:`v^\top m \ne 0`); (ii)
    clipping δ to 0 only shifts f by a constant for the squared kinds, but for the
    square-root kinds (``"sqrt-lasso"``, ``"wsqrt-lasso"``) :math:`\sqrt{f + c}` has a
    different minimiser than :math:`\sqrt{f}` plus the penalty, so the solution changes.
    Use more samples, a regulariser, or ``"lstdq"`` when clipping is substantial.

Ridge with LSTD-Q
    ``regularizer="ridge"`` with ``"lstdq"`` minimises :math:`\|Aw - b\|_2^2 + \lambda\|w\|_2^2`
    on the square LSTD pair, i.e. :math:`w = (A^\top A + \lambda I)^{-1}A^\top b` — a ridge
    on the normal equations of :math:`Aw = b`, which squares the condition number of A. It is
    *not* the :math:`(A + \lambda I)^{-1}b` form of regularised LSTD (Kolter & Ng 2009;
    Farahmand et al. 2009's L2-regularised fixed point). Which one the thesis means is left
    open by ERRATA 26; for λ → 0 both tend to :math:`A^{-1}b`.

Scaling (``scale``)
    ``"mean"`` (default) divides by N as above, so ``lam`` of ridge/lasso/sqrt-lasso means
    the same for any batch size (ERRATA 4, 26). ``"sum"`` uses the thesis' unnormalised
    sums (:math:`A = \Phi^\top C`, :math:`A = C`). The unregularised and the weighted
    square-root LASSO solutions (SPICE weights, ERRATA 8) do not depend on it.

Weighted square-root LASSO weights
    ``"lstdq"``: SPICE weights of the p × p system, :math:`\lambda_i = \|a_i\|/\sqrt p`
    (Algorithm 1 applied to the LSTD pair, n = rows). ``"brm"``: :math:`\|c_i\|/\sqrt N` —
    the thesis' WL1 BRPI. ``"brm-double"``: :math:`\sqrt{M_{ii}}/\sqrt N`, i.e. the same as
    ``"brm"`` with :math:`\|c_i\|^2` replaced by its unbiased estimate.

Terminal transitions (``terminal``)
    ``"zero"`` (default, the standard choice of ERRATA 26 and gymnasium): rows of
    :math:`\Phi'` of *terminated* transitions are 0 (Q(terminal) = 0); *truncated* ones
    bootstrap as usual. ``"bootstrap"``: every transition bootstraps, termination included.
    With rewards :math:`r \le 0` (CartPole's :math:`-\theta^2`) zeroing makes termination
    look better than living on (ERRATA 26), which BRPI exploits by learning to fall;
    bootstrapping removes that incentive.

The builder :class:`EvaluationData` computes Φ, r and the masks once per batch; only
:math:`\Phi'` changes between policy-iteration steps, and for separable bases it is formed
from the cached state factor of the next states,
:math:`\phi(s', a') = \phi^S(s') \odot \phi^A(a')`.

References
----------
Thesis §3.1–3.3 (eq. 3.10–3.24) and §4.4; ERRATA items 1–5, 8, 24, 26. M. G. Lagoudakis and
R. Parr, "Least-squares policy iteration", JMLR 4 (2003).
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np

import solvers

from cvxlspi._validation import check_matrix, check_vector

__all__ = [
    "EVALUATIONS",
    "REGULARIZERS",
    "TERMINALS",
    "BatchArrays",
    "EvaluationData",
    "LinearSystem",
    "build_linear_system",
    "build_problem",
    "make_problem",
    "check_gamma",
    "check_regularizer",
]

EVALUATIONS = ("lstdq", "brm", "brm-double")
REGULARIZERS = ("none", "ridge", "lasso", "sqrt-lasso", "wsqrt-lasso")
TERMINALS = ("zero", "bootstrap")
SCALES = ("mean", "sum")
PSD_MODES = ("clip", "raise")
_NEEDS_LAM = ("ridge", "lasso", "sqrt-lasso")


# ----------------------------------------------------------------------------- validation
def _check_choice(value, name: str, choices) -> str:
    if not isinstance(value, str):
        raise TypeError(f"{name} must be a string, one of {list(choices)}, got {type(value).__name__} {value!r}")
    if value not in choices:
        raise ValueError(f"{name} must be one of {list(choices)}, got {value!r}")
    return value


def check_gamma(gamma) -> float:
    """Return ``gamma`` as a float in [0, 1); ``TypeError``/``ValueError`` otherwise."""
    if isinstance(gamma, bool) or not isinstance(gamma, (numbers.Real, np.floating)):
        raise TypeError(f"gamma must be a real number in [0, 1), got {type(gamma).__name__} {gamma!r}")
    gamma = float(gamma)
    if not 0.0 <= gamma < 1.0:
        raise ValueError(f"gamma must be in [0, 1), got {gamma!r}")
    return gamma


def check_regularizer(regularizer, lam):
    """Validate a (regularizer, lam) pair; return ``(regularizer, lam_as_float_or_None)``.

    ``"ridge"``, ``"lasso"`` and ``"sqrt-lasso"`` need ``lam >= 0``; ``"none"`` and
    ``"wsqrt-lasso"`` (SPICE weights, no hyper-parameter, ERRATA 8) refuse one.
    """
    _check_choice(regularizer, "regularizer", REGULARIZERS)
    if regularizer in _NEEDS_LAM:
        if lam is None:
            raise ValueError(f"lam is required for regularizer={regularizer!r} (a number >= 0), got None")
        if isinstance(lam, bool) or not isinstance(lam, (numbers.Real, np.floating, np.integer)):
            raise TypeError(f"lam must be a real number >= 0, got {type(lam).__name__} {lam!r}")
        lam = float(lam)
        if not (np.isfinite(lam) and lam >= 0):
            raise ValueError(f"lam must be a finite number >= 0, got {lam!r}")
        return regularizer, lam
    if lam is not None:
        why = "it has no hyper-parameter (SPICE weights, ERRATA 8)" if regularizer == "wsqrt-lasso" else "it is unregularized"
        raise ValueError(f"lam must be None for regularizer={regularizer!r} ({why}), got {lam!r}")
    return regularizer, None


@dataclass(frozen=True, eq=False)
class BatchArrays:
    """Validated arrays of a batch of transitions (a duck-typed view of ``Transitions``)."""

    states: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_states: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    next_states2: np.ndarray | None
    discrete: bool
    rewards2: np.ndarray | None = None
    terminated2: np.ndarray | None = None

    @property
    def n(self) -> int:
        return self.states.shape[0]

    @property
    def state_dim(self) -> int:
        return self.states.shape[1]

    @property
    def action_dim(self) -> int:
        return 1 if self.actions.ndim == 1 else self.actions.shape[1]

    @classmethod
    def from_transitions(cls, transitions) -> "BatchArrays":
        """Read a ``cvxlspi.Transitions`` (or any object with the same attributes)."""
        if isinstance(transitions, BatchArrays):
            return transitions
        missing = [k for k in ("states", "actions", "rewards", "next_states") if not hasattr(transitions, k)]
        if missing:
            raise TypeError(
                "transitions must be a cvxlspi.Transitions (attributes states, actions, rewards, next_states, "
                f"terminated, truncated), got {type(transitions).__name__} without {missing}"
            )
        S = check_matrix(transitions.states, "transitions.states", allow_empty=False)
        n, ds = S.shape
        raw = np.asarray(transitions.actions)
        discrete = bool(getattr(transitions, "discrete", np.issubdtype(raw.dtype, np.integer)))
        if discrete:
            a = raw[:, 0] if raw.ndim == 2 and raw.shape[1] == 1 else raw
            if a.ndim != 1 or a.shape[0] != n:
                raise ValueError(f"transitions.actions must have shape ({n},) (discrete), got shape {raw.shape}")
            A = a.astype(np.int64)
        else:
            A = check_matrix(raw, "transitions.actions", n_rows=n)
        r = check_vector(transitions.rewards, "transitions.rewards", length=n)
        S2 = check_matrix(transitions.next_states, "transitions.next_states", n_cols=ds, n_rows=n, cols_label="state_dim")

        def flags(name):
            v = getattr(transitions, name, None)
            if v is None:
                return np.zeros(n, dtype=bool)
            v = np.asarray(v).astype(bool).reshape(-1)
            if v.shape != (n,):
                raise ValueError(f"transitions.{name} must have shape ({n},), got shape {np.shape(v)}")
            return v

        nxt2 = getattr(transitions, "next_states2", None)
        r2 = getattr(transitions, "rewards2", None)
        t2 = getattr(transitions, "terminated2", None)
        if nxt2 is not None:
            nxt2 = check_matrix(nxt2, "transitions.next_states2", n_cols=ds, n_rows=n, cols_label="state_dim")
        elif r2 is not None or t2 is not None:
            raise ValueError("transitions.rewards2/terminated2 need transitions.next_states2, got next_states2=None")
        if r2 is not None:
            r2 = check_vector(r2, "transitions.rewards2", length=n)
        if t2 is not None:
            t2 = flags("terminated2")
        return cls(S, A, r, S2, flags("terminated"), flags("truncated"), nxt2, discrete, r2, t2)


def check_basis_matches(basis, batch: BatchArrays) -> None:
    """Raise ``ValueError`` if a (fitted) basis does not fit the batch's dimensions/action type."""
    b_discrete = bool(getattr(basis, "discrete", False))
    if b_discrete != batch.discrete:
        if b_discrete:
            raise ValueError(
                f"basis {basis!r} is for discrete actions (integer indices) but the transitions have continuous "
                f"actions of shape {batch.actions.shape}"
            )
        raise ValueError(
            f"basis {basis!r} is for continuous actions but the transitions have discrete (integer) actions; "
            "use ActionBlocks(state_basis, n_actions)"
        )
    ds = basis.state_dim
    if ds is not None and ds != batch.state_dim:
        raise ValueError(
            f"basis state_dim={ds} does not match the transitions' state dimension {batch.state_dim} "
            f"(states shape {batch.states.shape})"
        )
    if not b_discrete:
        da = basis.action_dim
        if da is not None and da != batch.action_dim:
            raise ValueError(
                f"basis action_dim={da} does not match the transitions' action dimension {batch.action_dim} "
                f"(actions shape {batch.actions.shape})"
            )
    else:
        na = basis.n_actions
        if batch.actions.size and (batch.actions.min() < 0 or batch.actions.max() >= na):
            raise ValueError(
                f"transitions.actions must be in [0, {na}) for {basis!r}, got values in "
                f"[{batch.actions.min()}, {batch.actions.max()}]"
            )


# ----------------------------------------------------------------------------- systems
@dataclass(frozen=True, eq=False)
class LinearSystem:
    r"""The pair ``(A, b)`` of one policy-evaluation step: the problem is a regression on it.

    Attributes
    ----------
    A : ndarray (rows, p)
    b : ndarray (rows,)
    evaluation : str
        ``"lstdq"``, ``"brm"`` or ``"brm-double"``.
    n_samples : int
        N, the number of transitions.
    scale : str
        ``"mean"`` or ``"sum"``.
    spice_weights : ndarray (p,)
        The weights of ``"wsqrt-lasso"`` for this evaluation rule (see module notes).
    n_clipped : int
        ``"brm-double"`` only: eigenvalues of M (and δ) set to 0 by ``psd="clip"``.
    min_eigenvalue : float or None
        ``"brm-double"`` only: the smallest eigenvalue of M before clipping.
    """

    A: np.ndarray
    b: np.ndarray
    evaluation: str
    n_samples: int
    scale: str
    spice_weights: np.ndarray
    n_clipped: int = 0
    min_eigenvalue: float | None = None

    def solve_fixed_point(self) -> np.ndarray:
        """Unregularized solution: ``A⁻¹b`` (LSTD-Q, square A) or least squares."""
        if self.A.shape[0] == self.A.shape[1] and self.evaluation == "lstdq":
            try:
                return np.linalg.solve(self.A, self.b)
            except np.linalg.LinAlgError:
                pass
        return np.linalg.lstsq(self.A, self.b, rcond=None)[0]


def make_problem(system: LinearSystem, regularizer: str = "none", lam=None) -> solvers.Problem:
    """Wrap a :class:`LinearSystem` into the ``solvers`` problem of the chosen regularizer.

    ``"none"`` → :class:`solvers.LeastSquares`, ``"ridge"`` → :class:`solvers.Ridge`,
    ``"lasso"`` → :class:`solvers.Lasso`, ``"sqrt-lasso"`` → :class:`solvers.SqrtLasso`,
    ``"wsqrt-lasso"`` → :class:`solvers.WeightedSqrtLasso` with ``system.spice_weights``.
    """
    regularizer, lam = check_regularizer(regularizer, lam)
    A, b = system.A, system.b
    if regularizer == "none":
        return solvers.LeastSquares(A, b)
    if regularizer == "ridge":
        return solvers.Ridge(A, b, lam=lam)
    if regularizer == "lasso":
        return solvers.Lasso(A, b, lam=lam)
    if regularizer == "sqrt-lasso":
        return solvers.SqrtLasso(A, b, lam=lam)
    return solvers.WeightedSqrtLasso(A, b, weights=system.spice_weights)


class EvaluationData:
    r"""Per-batch cache for repeated policy evaluation: Φ, r, masks and next-state factors.

    Parameters
    ----------
    transitions : Transitions
        The batch (any object with ``states, actions, rewards, next_states, terminated,
        truncated`` and optionally ``next_states2``).
    basis : Basis
        A *fitted* basis (LSPI fits a copy on the batch).
    gamma : float in [0, 1)
    terminal : {"zero", "bootstrap"}, default "zero"
    scale : {"mean", "sum"}, default "mean"

    Attributes
    ----------
    Phi : ndarray (N, p)
        Features of the batch, computed once.
    mask : ndarray (N,)
        1.0 where the next state bootstraps, 0.0 for terminated transitions when
        ``terminal="zero"``.
    """

    def __init__(self, transitions, basis, gamma, *, terminal: str = "zero", scale: str = "mean"):
        self.batch = BatchArrays.from_transitions(transitions)
        self.gamma = check_gamma(gamma)
        self.terminal = _check_choice(terminal, "terminal", TERMINALS)
        self.scale = _check_choice(scale, "scale", SCALES)
        check_basis_matches(basis, self.batch)
        self.basis = basis
        bt = self.batch
        self.Phi = np.ascontiguousarray(basis(bt.states, bt.actions))
        self.rewards = bt.rewards
        self.mask = (~bt.terminated).astype(np.float64) if terminal == "zero" else np.ones(bt.n)
        self._all_bootstrap = bool(self.mask.all())
        # second sample (brm-double): its own reward and termination when recorded
        self.rewards2 = bt.rewards2 if bt.rewards2 is not None else bt.rewards
        if bt.terminated2 is not None:
            self.mask2 = (~bt.terminated2).astype(np.float64) if terminal == "zero" else np.ones(bt.n)
        else:
            self.mask2 = self.mask
        self._sf = {}
        self._gram = None
        self._Phi_r = None

    @property
    def n_samples(self) -> int:
        return self.batch.n

    @property
    def n_features(self) -> int:
        return self.Phi.shape[1]

    @property
    def has_second_sample(self) -> bool:
        return self.batch.next_states2 is not None

    def next_states(self, which: int = 1) -> np.ndarray:
        """The next states (``which=2``: the double sample)."""
        if which == 1:
            return self.batch.next_states
        if self.batch.next_states2 is None:
            raise ValueError(
                "transitions.next_states2 is None: evaluation='brm-double' needs a second independent next state "
                "per transition (collect(..., double_sample=True) on an env with sample_next)"
            )
        return self.batch.next_states2

    def next_state_factor(self, which: int = 1) -> np.ndarray:
        """Cached ``basis.state_factor(next_states)`` (never changes across iterations)."""
        if which not in self._sf:
            self._sf[which] = np.ascontiguousarray(self.basis.state_factor(self.next_states(which)))
        return self._sf[which]

    def next_features(self, next_actions, which: int = 1) -> np.ndarray:
        r"""Masked :math:`\Phi'` with rows :math:`m_i\,\phi(s'_i, a'_i)`."""
        S2 = self.next_states(which)
        if callable(next_actions):
            next_actions = next_actions(S2)
        if self.batch.discrete:
            a = np.asarray(next_actions)
            if a.ndim == 2 and a.shape[1] == 1:
                a = a[:, 0]
            if a.shape != (self.n_samples,):
                raise ValueError(f"next actions must have shape ({self.n_samples},), got shape {a.shape}")
        else:
            a = check_matrix(next_actions, "next actions", n_rows=self.n_samples, n_cols=self.batch.action_dim,
                             cols_label="action_dim")
        if hasattr(self.basis, "greedy_gain"):  # cheap direct evaluation (Quadratic)
            F = self.basis(S2, a)
        else:
            F = self.next_state_factor(which) * self.basis.action_factor(a)
        mask = self.mask if which == 1 else self.mask2
        if not mask.all():
            F = F * mask[:, None]
        return F

    def _PhiT_Phi(self):
        if self._gram is None:
            self._gram = self.Phi.T @ self.Phi
            self._Phi_r = self.Phi.T @ self.rewards
        return self._gram, self._Phi_r

    def _spice(self, A, rows):
        return np.linalg.norm(A, axis=0) / np.sqrt(rows)

    def linear_system(self, next_actions, evaluation: str = "lstdq", next_actions2=None,
                      psd: str = "clip") -> LinearSystem:
        """The raw pair (A, b) of one evaluation step (see module notes for the formulas).

        Parameters
        ----------
        next_actions : array_like or callable
            Actions of the evaluated policy at the next states (or the policy itself).
        evaluation : {"lstdq", "brm", "brm-double"}
        next_actions2 : array_like or callable, optional
            ``"brm-double"``: actions at the second next states (default: ``next_actions``
            if it is callable).
        psd : {"clip", "raise"}
            ``"brm-double"``: what to do when the double-sampled Gram M is indefinite.

        Returns
        -------
        LinearSystem
        """
        _check_choice(evaluation, "evaluation", EVALUATIONS)
        _check_choice(psd, "psd", PSD_MODES)
        N = self.n_samples
        g = self.gamma
        div = float(N) if self.scale == "mean" else 1.0
        if evaluation == "lstdq":
            G, Pr = self._PhiT_Phi()
            Fn = self.next_features(next_actions)
            A = (G - g * (self.Phi.T @ Fn)) / div
            b = Pr / div
            return LinearSystem(A, b, evaluation, N, self.scale, self._spice(A, A.shape[0]))
        if evaluation == "brm":
            Fn = self.next_features(next_actions)
            sq = np.sqrt(div)
            A = (self.Phi - g * Fn) / sq
            b = self.rewards / sq
            return LinearSystem(A, b, evaluation, N, self.scale, self._spice(A, N))
        # double sampling
        if next_actions2 is None:
            if not callable(next_actions):
                raise ValueError(
                    "next_actions2 is required for evaluation='brm-double' when next_actions is an array "
                    "(or pass the policy as a callable)"
                )
            next_actions2 = next_actions
        self.next_states(2)  # raises a clear error when missing
        bt = self.batch
        if bt.terminated2 is None and bt.terminated.any():
            raise ValueError(
                f"evaluation='brm-double' needs transitions.terminated2 (termination of the second sample) when "
                f"any transition is terminated ({int(bt.terminated.sum())} of {N} are), got None: record it "
                "(collect(..., double_sample=True) does) or use 'lstdq'/'brm'"
            )
        C1 = self.Phi - g * self.next_features(next_actions, 1)
        C2 = self.Phi - g * self.next_features(next_actions2, 2)
        r1, r2 = self.rewards, self.rewards2
        M = 0.5 * (C1.T @ C2 + C2.T @ C1) / div
        m = 0.5 * (C1.T @ r2 + C2.T @ r1) / div
        kappa = float(r1 @ r2) / div
        lam, V = np.linalg.eigh(0.5 * (M + M.T))
        thr = max(float(np.abs(lam).max()), 1e-300) * M.shape[0] * np.finfo(float).eps * 10
        n_clipped = 0
        min_eig = float(lam.min())
        if min_eig < -thr:
            n_neg = int(np.sum(lam < -thr))
            if psd == "raise":
                raise ValueError(
                    f"the double-sampled Gram matrix M is indefinite ({n_neg} negative eigenvalues, smallest "
                    f"{min_eig:.3g}, largest {lam.max():.3g}); use more samples, a regularizer, evaluation='lstdq', "
                    "or psd='clip'"
                )
            n_clipped += n_neg
        pos = lam > thr
        lam_p = np.where(pos, lam, 0.0)
        Vm = V.T @ m
        z = np.zeros_like(Vm)
        z[pos] = Vm[pos] / np.sqrt(lam_p[pos])
        delta = kappa - float(z @ z)
        if delta < 0:
            n_clipped += 1
            delta = 0.0
        A = np.vstack([np.sqrt(lam_p)[:, None] * V.T, np.zeros((1, V.shape[0]))])
        b = np.concatenate([z, [np.sqrt(delta)]])
        # SPICE analogue: ||a_i|| = sqrt(M_ii) (clipped), divided by sqrt(N) as for "brm"
        return LinearSystem(A, b, evaluation, N, self.scale, self._spice(A, N), n_clipped, min_eig)

    def problem(self, next_actions, evaluation: str = "lstdq", regularizer: str = "none", lam=None,
                next_actions2=None, psd: str = "clip") -> solvers.Problem:
        """The ``solvers`` problem of one evaluation step (:meth:`linear_system` + :func:`make_problem`)."""
        check_regularizer(regularizer, lam)
        return make_problem(self.linear_system(next_actions, evaluation, next_actions2, psd), regularizer, lam)


def _prepare(transitions, basis, policy_or_next_actions, gamma, evaluation, terminal, scale):
    data = EvaluationData(transitions, basis, gamma, terminal=terminal, scale=scale)
    p = policy_or_next_actions
    a2 = None
    if isinstance(p, (tuple, list)) and len(p) == 2 and evaluation == "brm-double" and not callable(p):
        p, a2 = p
    return data, p, a2


def build_linear_system(transitions, basis, policy_or_next_actions, gamma, evaluation: str = "lstdq", *,
                        terminal: str = "zero", scale: str = "mean", psd: str = "clip") -> LinearSystem:
    """The raw pair (A, b) of one policy-evaluation step; see :func:`build_problem`."""
    _check_choice(evaluation, "evaluation", EVALUATIONS)
    data, p, a2 = _prepare(transitions, basis, policy_or_next_actions, gamma, evaluation, terminal, scale)
    return data.linear_system(p, evaluation, a2, psd)


def build_problem(transitions, basis, policy_or_next_actions, gamma, evaluation: str = "lstdq",
                  regularizer: str = "none", lam=None, terminal: str = "zero", *, scale: str = "mean",
                  psd: str = "clip") -> solvers.Problem:
    r"""Policy evaluation as a ``solvers`` problem (one step of LSPI/BRPI).

    Parameters
    ----------
    transitions : Transitions
        The batch.
    basis : Basis
        A fitted basis (``basis.fit(states, actions)``).
    policy_or_next_actions : callable or array_like
        The evaluated policy (``states -> actions``) or its actions at the next states.
        For ``"brm-double"`` with arrays, pass a pair ``(actions_at_next_states,
        actions_at_next_states2)``.
    gamma : float in [0, 1)
    evaluation : {"lstdq", "brm", "brm-double"}, default "lstdq"
    regularizer : {"none", "ridge", "lasso", "sqrt-lasso", "wsqrt-lasso"}, default "none"
    lam : float, optional
        Required for ridge/lasso/sqrt-lasso; must be None otherwise.
    terminal : {"zero", "bootstrap"}, default "zero"
    scale : {"mean", "sum"}, default "mean"
    psd : {"clip", "raise"}, default "clip"

    Returns
    -------
    solvers.Problem
        ``LeastSquares``, ``Ridge``, ``Lasso``, ``SqrtLasso`` or ``WeightedSqrtLasso``; solve it
        with ``solvers.solve(problem, solver=...)`` or export it with ``problem.to_cvxpy()``.

    Raises
    ------
    ValueError
        Unknown ``evaluation``/``regularizer``/``terminal``, a missing or superfluous ``lam``,
        ``gamma`` outside [0, 1), dimensions of the basis and the batch that disagree,
        ``"brm-double"`` without ``next_states2``.

    Examples
    --------
    >>> import numpy as np, solvers
    >>> from cvxlspi.bases import Quadratic
    >>> from cvxlspi.lqr import LQR
    >>> from cvxlspi.policies import LinearPolicy
    >>> from types import SimpleNamespace
    >>> m, rng = LQR.thesis_1d(), np.random.default_rng(0)
    >>> s = rng.standard_normal((500, 1)); a = rng.standard_normal((500, 1))
    >>> t = SimpleNamespace(states=s, actions=a, rewards=m.reward(s, a), next_states=m.sample(s, a, rng))
    >>> p = build_problem(t, Quadratic(1, 1), LinearPolicy(0.0), gamma=0.99)
    >>> p.kind, p.A.shape
    ('least-squares', (4, 4))
    """
    check_regularizer(regularizer, lam)
    system = build_linear_system(transitions, basis, policy_or_next_actions, gamma, evaluation,
                                 terminal=terminal, scale=scale, psd=psd)
    return make_problem(system, regularizer, lam)
