r"""Policy evaluation as one convex regression problem of the :mod:`solvers` package.

For a batch of transitions :math:`(s_i, a_i, r_i, s'_i)`, a basis :math:`\phi` and the
actions :math:`a'_i = \pi(s'_i)` of the evaluated policy, write

.. math::

    \Phi = [\phi(s_i, a_i)^\top]_i, \qquad \Phi' = [m_i\, \phi(s'_i, a'_i)^\top]_i, \qquad
    C = \Phi - \gamma \Phi',

where :math:`m_i \in \{0, 1\}` masks the bootstrap term of terminated transitions (see
*Terminal transitions*). The three evaluation rules give a pair :math:`(A, b)`:

``"lstdq"`` — LSTD-Q / least-squares fixed point (thesis eq. 3.22–3.24, docs/errata.md item 3)
    :math:`A = \Phi^\top C / N,\ b = \Phi^\top r / N` (square, p × p).
``"brm"`` — Bellman-residual minimisation, BRPI (thesis eq. 3.20–3.21, docs/errata.md item 2)
    :math:`A = C / \sqrt N,\ b = r / \sqrt N` (N × p). Biased under stochastic transitions
    (docs/errata.md item 5: the limit Gram is :math:`C^\top\Delta C + \gamma^2 E[\mathrm{Cov}\,\phi']`).
``"brm-double"`` — double-sampled, unbiased BRM (docs/errata.md item 5; not in the thesis)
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
    open by docs/errata.md item 26; for λ → 0 both tend to :math:`A^{-1}b`.

Scaling (``scale``)
    ``"mean"`` (default) divides by N as above, so ``lam`` of ridge/lasso/sqrt-lasso means
    the same for any batch size (docs/errata.md items 4, 26). ``"sum"`` uses the thesis' unnormalised
    sums (:math:`A = \Phi^\top C`, :math:`A = C`). The unregularised and the weighted
    square-root LASSO solutions (SPICE weights, docs/errata.md item 8) do not depend on it.

Weighted square-root LASSO weights
    ``"lstdq"``: SPICE weights of the p × p system, :math:`\lambda_i = \|a_i\|/\sqrt p`
    (Algorithm 1 applied to the LSTD pair, n = rows). ``"brm"``: :math:`\|c_i\|/\sqrt N` —
    the thesis' WL1 BRPI. ``"brm-double"``: :math:`\sqrt{M_{ii}}/\sqrt N`, i.e. the same as
    ``"brm"`` with :math:`\|c_i\|^2` replaced by its unbiased estimate.

Terminal transitions (``terminal``)
    ``"zero"`` (default, the standard choice of docs/errata.md item 26 and gymnasium): rows of
    :math:`\Phi'` of *terminated* transitions are 0 (Q(terminal) = 0); *truncated* ones
    bootstrap as usual. ``"bootstrap"``: every transition bootstraps, termination included.
    With rewards :math:`r \le 0` (CartPole's :math:`-\theta^2`) zeroing makes termination
    look better than living on (docs/errata.md item 26), which BRPI exploits by learning to fall;
    bootstrapping removes that incentive.

The builder :class:`EvaluationData` computes Φ, r and the masks once per batch; only
:math:`\Phi'` changes between policy-iteration steps, and for separable bases it is formed
from the cached state factor of the next states,
:math:`\phi(s', a') = \phi^S(s') \odot \phi^A(a')`.

References
----------
Thesis §3.1–3.3 (eq. 3.10–3.24) and §4.4; docs/errata.md items 1–5, 8, 24, 26. M. G. Lagoudakis and
R. Parr, "Least-squares policy iteration", JMLR 4 (2003).
"""

from __future__ import annotations

import dataclasses
import numbers
from dataclasses import dataclass

import numpy as np

import solvers

from cvxlspi._validation import check_action_indices, check_choice, check_gamma, check_int, check_matrix, check_real
from cvxlspi.vocabulary import EVALUATIONS, NEEDS_LAM, PSD_MODES, REGULARIZERS, SCALES, TERMINALS, problem_class

__all__ = [
    "EVALUATIONS",
    "REGULARIZERS",
    "TERMINALS",
    "BatchArrays",
    "EvaluationData",
    "Evaluator",
    "LinearSystem",
    "build_linear_system",
    "build_problem",
    "make_problem",
    "check_gamma",
    "check_regularizer",
]


def check_regularizer(regularizer, lam):
    """Validate a (regularizer, lam) pair; return ``(regularizer, lam_as_float_or_None)``.

    ``"ridge"``, ``"lasso"`` and ``"sqrt-lasso"`` need ``lam >= 0``; ``"none"`` and
    ``"wsqrt-lasso"`` (SPICE weights, no hyper-parameter, docs/errata.md item 8) refuse one.

    Parameters
    ----------
    regularizer : {"none", "ridge", "lasso", "sqrt-lasso", "wsqrt-lasso"}
        The regularizer.
    lam : float or None
        The penalty level.

    Returns
    -------
    tuple of (str, float or None)
        ``regularizer`` and ``lam`` as a float (None for ``"none"`` and ``"wsqrt-lasso"``).

    Raises
    ------
    ValueError
        An unknown ``regularizer``, a missing, superfluous, negative or non-finite ``lam``.
    TypeError
        A ``lam`` that is not a real number.
    """
    check_choice(regularizer, "regularizer", REGULARIZERS)
    if regularizer in NEEDS_LAM:
        if lam is None:
            raise ValueError(f"lam is required for regularizer={regularizer!r} (a number >= 0), got None")
        if isinstance(lam, (bool, np.bool_)) or not isinstance(lam, numbers.Real):
            raise TypeError(f"lam must be a real number >= 0, got {type(lam).__name__} {lam!r}")
        lam = float(lam)
        if not (np.isfinite(lam) and lam >= 0):
            raise ValueError(f"lam must be a finite number >= 0, got {lam!r}")
        return regularizer, lam
    if lam is not None:
        why = ("it has no hyper-parameter (SPICE weights, docs/errata.md item 8)" if regularizer == "wsqrt-lasso"
               else "it is unregularized")
        raise ValueError(f"lam must be None for regularizer={regularizer!r} ({why}), got {lam!r}")
    return regularizer, None


@dataclass(frozen=True, eq=False)
class BatchArrays:
    """Validated arrays of a batch of transitions (read from a ``Transitions`` or a duck-typed object).

    Attributes
    ----------
    next_state_sets : list of ndarray
        ``[next_states]``, or ``[next_states, next_states2]`` for a double-sampled batch.
    """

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

    @property
    def next_state_sets(self) -> list:
        return [self.next_states] + ([] if self.next_states2 is None else [self.next_states2])

    @classmethod
    def from_transitions(cls, transitions) -> BatchArrays:
        """Read a ``cvxlspi.Transitions``, or any object with the same attributes.

        A duck-typed batch goes through the validation of :class:`~cvxlspi.transitions.Transitions`
        (boolean flags, finite real arrays, integer discrete actions); missing ``terminated`` /
        ``truncated`` mean False. An attribute ``discrete`` is honoured: ``discrete=True`` needs
        integer actions, ``discrete=False`` reads integer actions as real numbers.
        """
        from cvxlspi.transitions import Transitions

        if isinstance(transitions, BatchArrays):
            return transitions
        if not isinstance(transitions, Transitions):
            transitions = _as_transitions(transitions, Transitions)
        t = transitions
        return cls(t.states, t.actions, t.rewards, t.next_states, t.terminated, t.truncated, t.next_states2,
                   t.discrete, t.rewards2, t.terminated2)


def _as_transitions(obj, Transitions):
    """A duck-typed batch as a validated ``Transitions`` (named errors prefixed ``transitions.``)."""
    missing = [k for k in ("states", "actions", "rewards", "next_states") if not hasattr(obj, k)]
    if missing:
        raise TypeError(
            "transitions must be a cvxlspi.Transitions (attributes states, actions, rewards, next_states, "
            f"terminated, truncated), got {type(obj).__name__} without {missing}"
        )
    actions = obj.actions
    discrete = getattr(obj, "discrete", None)
    if discrete is not None:
        if not isinstance(discrete, (bool, np.bool_)):
            raise TypeError(f"transitions.discrete must be a bool, got {type(discrete).__name__} {discrete!r}")
        raw = np.asarray(actions)
        if discrete and not (np.issubdtype(raw.dtype, np.integer) or raw.dtype == np.bool_):
            raise TypeError(
                f"transitions.actions must be integer action indices when transitions.discrete is True, got "
                f"dtype {raw.dtype}"
            )
        if not discrete and np.issubdtype(raw.dtype, np.integer):
            actions = raw.astype(np.float64)
    n = np.shape(obj.states)[0] if np.ndim(obj.states) else 0
    fields = {k: getattr(obj, k) for k in ("states", "rewards", "next_states")}
    for k in ("terminated", "truncated"):
        v = getattr(obj, k, None)
        fields[k] = np.zeros(n, dtype=bool) if v is None else v
    for k in ("next_states2", "rewards2", "terminated2"):
        fields[k] = getattr(obj, k, None)
    try:
        return Transitions(actions=actions, **fields)
    except (TypeError, ValueError) as exc:
        raise type(exc)(f"transitions.{exc}") from None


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


def make_problem(system: LinearSystem, regularizer: str = "none", lam=None, *,
                 check_input: bool = True, copy: bool = True) -> solvers.Problem:
    """Wrap a :class:`LinearSystem` into the ``solvers`` problem of the chosen regularizer.

    ``"none"`` → :class:`solvers.LeastSquares`, ``"ridge"`` → :class:`solvers.Ridge`,
    ``"lasso"`` → :class:`solvers.Lasso`, ``"sqrt-lasso"`` → :class:`solvers.SqrtLasso`,
    ``"wsqrt-lasso"`` → :class:`solvers.WeightedSqrtLasso` with ``system.spice_weights``.
    ``check_input=False`` skips the validation of ``(regularizer, lam)`` (for an inner loop
    that validated them once).

    Parameters
    ----------
    system : LinearSystem
        The pair ``(A, b)`` (and its SPICE weights).
    regularizer : {"none", "ridge", "lasso", "sqrt-lasso", "wsqrt-lasso"}, default "none"
        The regularizer.
    lam : float, optional
        Required for ridge/lasso/sqrt-lasso; must be None otherwise.
    check_input : bool, default True
        Validate ``(regularizer, lam)`` with :func:`check_regularizer`.
    copy : bool, default True
        False: the problem uses ``system.A`` and ``system.b`` as they are (and makes them
        read-only) instead of copying them; for a caller that built the system for this
        problem alone, as the policy-iteration loop does.

    Returns
    -------
    solvers.Problem
        The problem on ``(system.A, system.b)``.
    """
    if check_input:
        regularizer, lam = check_regularizer(regularizer, lam)
    cls = problem_class(regularizer)
    if regularizer == "wsqrt-lasso":
        return cls(system.A, system.b, weights=system.spice_weights, copy=copy)
    if regularizer == "none":
        return cls(system.A, system.b, copy=copy)
    return cls(system.A, system.b, lam=lam, copy=copy)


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
    check_input : bool, default True
        False skips the validation of the arguments and of the basis against the batch
        (``transitions`` must then be a :class:`BatchArrays`), for callers that did it.
    chunk_size : int, optional
        Work in chunks of this many rows and keep no N × p matrix (``Phi`` is then None):
        memory O(chunk_size · p + p²). See :class:`Evaluator`.

    Attributes
    ----------
    Phi : ndarray (N, p)
        Features of the batch, computed once.
    masks : list of ndarray (N,)
        Per next-state set: 1.0 where the next state bootstraps, 0.0 for terminated
        transitions when ``terminal="zero"``.
    mask : ndarray (N,)
        ``masks[0]``.
    """

    def __init__(self, transitions, basis, gamma, *, terminal: str = "zero", scale: str = "mean",
                 check_input: bool = True, chunk_size: int | None = None):
        if chunk_size is not None:
            chunk_size = check_int(chunk_size, "chunk_size", minimum=1)
        self.chunk_size = chunk_size
        if check_input:
            self.batch = BatchArrays.from_transitions(transitions)
            self.gamma = check_gamma(gamma)
            self.terminal = check_choice(terminal, "terminal", TERMINALS)
            self.scale = check_choice(scale, "scale", SCALES)
            check_basis_matches(basis, self.batch)
        else:
            self.batch, self.gamma, self.terminal, self.scale = transitions, float(gamma), terminal, scale
        self.basis = basis
        bt = self.batch
        self.Phi = None if chunk_size is not None else np.ascontiguousarray(basis(bt.states, bt.actions))
        self.rewards = bt.rewards
        zero = terminal == "zero"
        self.mask = (~bt.terminated).astype(np.float64) if zero else np.ones(bt.n)
        # second sample (brm-double): its own reward and termination when recorded
        self.rewards2 = bt.rewards2 if bt.rewards2 is not None else bt.rewards
        if bt.terminated2 is not None and zero:
            mask2 = (~bt.terminated2).astype(np.float64)
        else:
            mask2 = np.ones(bt.n) if bt.terminated2 is not None else self.mask
        self.masks = [self.mask] + ([mask2] if bt.next_states2 is not None else [])
        self._sf: dict = {}
        self._gram = None
        self._Phi_r = None

    @property
    def n_samples(self) -> int:
        return self.batch.n

    @property
    def n_features(self) -> int:
        return self.basis.n_features

    def chunks(self):
        """Row slices of at most ``chunk_size`` rows (one slice of all rows without chunking)."""
        n = self.n_samples
        step = n if self.chunk_size is None else self.chunk_size
        return (slice(i, min(i + step, n)) for i in range(0, n, step))

    @property
    def has_second_sample(self) -> bool:
        return self.batch.next_states2 is not None

    @property
    def divisor(self) -> float:
        """N for ``scale="mean"``, 1 for ``"sum"``."""
        return float(self.n_samples) if self.scale == "mean" else 1.0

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

    def check_next_actions(self, next_actions, which: int = 1, name: str = "next actions") -> np.ndarray:
        """Validated actions at next-state set ``which`` (a callable is applied to its states).

        Discrete actions must be integer indices in ``[0, n_actions)``: the chunked route
        would otherwise give an out-of-range action a zero Q-value silently. ``name`` is the
        argument named in the errors (e.g. ``"policy0"``).
        """
        if callable(next_actions):
            next_actions = next_actions(self.next_states(which))
        if self.batch.discrete:
            return check_action_indices(next_actions, name, self.basis.n_actions, self.n_samples)
        return check_matrix(next_actions, name, n_rows=self.n_samples, n_cols=self.batch.action_dim,
                            cols_label="action_dim")

    def next_features(self, next_actions, which: int = 1, rows=None) -> np.ndarray:
        r"""Masked :math:`\Phi'` with rows :math:`m_i\,\phi(s'_i, a'_i)` (only ``rows`` if given).

        With ``rows`` (an index array), ``next_actions`` holds the actions of those rows and
        is trusted (no validation): the incremental route of :class:`Evaluator`. The array
        returned is new (the evaluator forms ``Φ − γΦ'`` in it, in place).
        """
        if rows is None:
            a = self.check_next_actions(next_actions, which)
            S2 = self.next_states(which)
        else:
            a = next_actions
            S2 = self.next_states(which)[rows]
        if hasattr(self.basis, "greedy_gain"):  # cheap direct evaluation (Quadratic)
            F = self.basis(S2, a)
        else:
            sf = self.next_state_factor(which)
            F = (sf if rows is None else sf[rows]) * self.basis.action_factor(a)
        mask = self.masks[which - 1]
        if rows is not None:
            mask = mask[rows]
        if not (F.flags.owndata and F.flags.writeable):  # the caller's to modify (a product just formed is)
            F = np.array(F)
        if not mask.all():
            F *= mask[:, None]
        return F

    def gram(self):
        """``(ΦᵀΦ, Φᵀr)``, computed once (in row chunks when chunked)."""
        if self._gram is None:
            bt = self.batch
            G, Pr = 0.0, 0.0
            for c in self.chunks():
                Phi = self.Phi[c] if self.Phi is not None else self.basis(bt.states[c], bt.actions[c])
                G = G + Phi.T @ Phi
                Pr = Pr + Phi.T @ self.rewards[c]
            self._gram, self._Phi_r = G, Pr
        return self._gram, self._Phi_r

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
        check_choice(evaluation, "evaluation", EVALUATIONS)
        check_choice(psd, "psd", PSD_MODES)
        actions = [next_actions]
        if evaluation == "brm-double":
            if next_actions2 is None:
                if not callable(next_actions):
                    raise ValueError(
                        "next_actions2 is required for evaluation='brm-double' when next_actions is an array "
                        "(or pass the policy as a callable)"
                    )
                next_actions2 = next_actions
            actions.append(next_actions2)
        ev = Evaluator(self, evaluation, psd=psd, incremental=False)
        return ev.system([self.check_next_actions(a, j + 1) for j, a in enumerate(actions)])

    def problem(self, next_actions, evaluation: str = "lstdq", regularizer: str = "none", lam=None,
                next_actions2=None, psd: str = "clip") -> solvers.Problem:
        """The ``solvers`` problem of one evaluation step (:meth:`linear_system` + :func:`make_problem`)."""
        check_regularizer(regularizer, lam)
        return make_problem(self.linear_system(next_actions, evaluation, next_actions2, psd), regularizer, lam)


def _spice(A, rows) -> np.ndarray:
    return np.linalg.norm(A, axis=0) / np.sqrt(rows)


def _changed_rows(new, old) -> np.ndarray:
    """Indices of the rows where two action arrays differ (exact comparison)."""
    d = new != old
    return np.flatnonzero(d.any(axis=1) if d.ndim == 2 else d)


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


def _sum_statistics(parts) -> dict:
    total = {k: np.array(v, dtype=np.float64, copy=True) for k, v in parts[0].items()}
    for part in parts[1:]:
        for k, v in part.items():
            total[k] += v
    return total


class Evaluator:
    r"""The linear system of each policy-evaluation step, updated over the rows that changed.

    Policy iteration evaluates a new policy at every step, but only the rows of
    :math:`\Phi'` whose greedy next action changed differ from the last step. The evaluator
    keeps the per-batch statistics and replaces the contribution of those rows only:

    - ``"lstdq"``: :math:`T = \Phi^\top\Phi'` gains :math:`\Phi_R^\top(\Phi'_{R,new} - \Phi'_{R,old})`
      (:math:`\Phi^\top\Phi` and :math:`\Phi^\top r` never change);
    - ``"brm"``: the rows of :math:`C = \Phi - \gamma\Phi'` and the statistics :math:`C^\top C`,
      :math:`C^\top r` (the column norms of C are the SPICE weights);
    - ``"brm-double"``: :math:`C_1^\top C_2`, :math:`C_1^\top r_2` and :math:`C_2^\top r_1`, over
      the union of the changed rows of both sets.

    When more than ``rebuild_share`` of the rows changed, a fresh build is cheaper and is done
    instead (it also resets round-off accumulated by the updates).

    **Chunked route** (``data.chunk_size`` set): no N × p matrix is kept. Every statistic is
    summed over row chunks (:func:`chunk_statistics`), and an update recomputes the features
    of the changed rows only, so memory is O(chunk · p + p²). The system is then built from
    p × p statistics: ``"brm"`` becomes the exact (p + 1) × p factor of
    :math:`\|r - Cw\|^2 = w^\top C^\top C w - 2 r^\top C w + r^\top r` (as ``"brm-double"``
    does), which squares the condition number of C: prefer ``"lstdq"`` or a regularizer
    with ill-conditioned features. With ``scheduler`` (a ``distributed.Client``, or a dask
    scheduler name such as ``"threads"``), the chunks of a fresh build run as dask tasks.

    Parameters
    ----------
    data : EvaluationData
    evaluation : {"lstdq", "brm", "brm-double"}
    psd : {"clip", "raise"}, default "clip"
    incremental : bool, default True
        False rebuilds the system from scratch at every call (the reference route).
    rebuild_share : float in [0, 1], default 0.5
    scheduler : distributed.Client or str, optional
        Chunked route only: where the chunks of a fresh build are computed (dask).

    Attributes
    ----------
    rows_updated : float
        Share of the rows of Φ′ recomputed by the last :meth:`system` call (1.0 for a fresh build).
    """

    def __init__(self, data: EvaluationData, evaluation: str, *, psd: str = "clip", incremental: bool = True,
                 rebuild_share: float = 0.5, scheduler=None):
        if not isinstance(data, EvaluationData):
            raise TypeError(f"data must be an EvaluationData, got {type(data).__name__}")
        if not isinstance(incremental, (bool, np.bool_)):
            raise TypeError(f"incremental must be a bool, got {type(incremental).__name__} {incremental!r}")
        self.data = data
        self.evaluation = check_choice(evaluation, "evaluation", EVALUATIONS)
        self.psd = check_choice(psd, "psd", PSD_MODES)
        self.incremental = bool(incremental)
        self.rebuild_share = check_real(rebuild_share, "rebuild_share", low=0.0, high=1.0)
        self.scheduler = scheduler
        self.chunked = data.chunk_size is not None
        self.n_sets = 2 if evaluation == "brm-double" else 1
        if self.n_sets == 2:
            data.next_states(2)  # a clear error when the second sample is missing
            bt = data.batch
            if bt.terminated2 is None and bt.terminated.any():
                raise ValueError(
                    f"evaluation='brm-double' needs transitions.terminated2 (termination of the second sample) "
                    f"when any transition is terminated ({int(bt.terminated.sum())} of {bt.n} are), got None: "
                    "record it (collect(..., double_sample=True) does) or use 'lstdq'/'brm'"
                )
        self._actions: list | None = None  # last actions per next-state set
        self._F = None  # in-memory route: last masked Φ' per set
        self._C = None  # in-memory "brm": the rows of C
        self._stats: dict | None = None
        self.rows_updated = 1.0

    # -- one evaluation step
    def system(self, next_actions) -> LinearSystem:
        """The system of the policy whose actions at the next-state sets are ``next_actions``.

        Parameters
        ----------
        next_actions : list of ndarray
            One array per next-state set (``[a1]``, or ``[a1, a2]`` for ``"brm-double"``),
            already validated (:meth:`EvaluationData.check_next_actions`).
        """
        if len(next_actions) != self.n_sets:
            raise ValueError(f"next_actions must hold {self.n_sets} action array(s) for evaluation="
                             f"{self.evaluation!r}, got {len(next_actions)}")
        rows: np.ndarray | None = None
        if self.incremental and self._actions is not None:
            per_set = [_changed_rows(a, old) for a, old in zip(next_actions, self._actions)]
            rows = per_set[0] if len(per_set) == 1 else np.union1d(*per_set)
            if rows.size > self.rebuild_share * self.data.n_samples:
                rows = None
        if rows is None:
            self._build(next_actions)
            self.rows_updated = 1.0
        else:
            if rows.size:
                self._update(next_actions, rows)
            self.rows_updated = rows.size / self.data.n_samples
        if self.incremental:
            self._actions = [np.array(a, copy=True) for a in next_actions]
        return self._system()

    def _chunk_args(self, rows, next_actions):
        d = self.data
        bt = d.batch
        return (d.basis, d.gamma, self.evaluation, bt.states[rows], bt.actions[rows], d.rewards[rows],
                [S[rows] for S in bt.next_state_sets[: self.n_sets]], [a[rows] for a in next_actions],
                [m[rows] for m in d.masks[: self.n_sets]], d.rewards2[rows], d._gram is None)

    def _build(self, next_actions):
        d, g = self.data, self.data.gamma
        if self.chunked:
            chunks = list(d.chunks())
            if self.scheduler is not None:
                self._stats = _dask_statistics([self._chunk_args(c, next_actions) for c in chunks], self.scheduler)
            else:
                self._stats = _sum_statistics([chunk_statistics(*self._chunk_args(c, next_actions)) for c in chunks])
            if "G" in self._stats:  # ΦᵀΦ and Φᵀr came with the first build: keep them
                d._gram, d._Phi_r = self._stats.pop("G"), self._stats.pop("Pr")
            return
        F = [d.next_features(a, j + 1, rows=slice(None)) for j, a in enumerate(next_actions)]
        if self.evaluation == "lstdq":
            self._stats = {"T": d.Phi.T @ F[0]}
        elif self.evaluation == "brm":
            # C = Φ − γΦ' in place in the fresh Φ' (BRM keeps C, not Φ': the update of a row
            # reads its old C back, the same numbers as Φ − γΦ' recomputed)
            C = F[0]
            C *= -g
            C += d.Phi
            self._C = C
            self._stats = {"colsq": np.einsum("ij,ij->j", self._C, self._C)}
            F = None
        else:
            C1, C2 = d.Phi - g * F[0], d.Phi - g * F[1]
            self._stats = {"C12": C1.T @ C2, "m1": C1.T @ d.rewards2, "m2": C2.T @ d.rewards}
        self._F = F if self.incremental and F is not None else None

    def _update(self, next_actions, rows):
        """Replace the contribution of ``rows`` (in chunks on the chunked route)."""
        step = self.data.chunk_size if self.chunked else rows.size
        for i in range(0, rows.size, step):
            self._update_rows(next_actions, rows[i: i + step])

    def _update_rows(self, next_actions, u):
        d, g, st = self.data, self.data.gamma, self._stats
        assert st is not None  # built by system() first
        if self.chunked:  # recompute the statistics of the rows under both policies: nothing N x p is kept
            new = chunk_statistics(*self._chunk_args(u, next_actions))
            old = chunk_statistics(*self._chunk_args(u, self._actions))
            for k in new:
                st[k] += new[k] - old[k]
            return
        Phi = d.Phi[u]
        new = [d.next_features(a[u], j + 1, rows=u) for j, a in enumerate(next_actions)]
        if self.evaluation == "brm":
            Co, Cn = self._C[u], new[0]
            Cn *= -g
            Cn += Phi  # Φ − γΦ' of the rows, in place in their fresh Φ'
            st["colsq"] += np.einsum("ij,ij->j", Cn, Cn) - np.einsum("ij,ij->j", Co, Co)
            self._C[u] = Cn
            return
        old = [F[u] for F in self._F]
        for F, Fn in zip(self._F, new):
            F[u] = Fn
        if self.evaluation == "lstdq":
            st["T"] += Phi.T @ (new[0] - old[0])
            return
        Cn = [Phi - g * Fn for Fn in new]
        Co = [Phi - g * Fo for Fo in old]
        st["C12"] += Cn[0].T @ Cn[1] - Co[0].T @ Co[1]
        st["m1"] += (Cn[0] - Co[0]).T @ d.rewards2[u]
        st["m2"] += (Cn[1] - Co[1]).T @ d.rewards[u]

    def _system(self) -> LinearSystem:
        d, g, st = self.data, self.data.gamma, self._stats
        N, div = d.n_samples, d.divisor
        if self.evaluation == "lstdq":
            G, Pr = d.gram()
            A = (G - g * st["T"]) / div
            return LinearSystem(A, Pr / div, "lstdq", N, d.scale, _spice(A, A.shape[0]))
        if self.evaluation == "brm" and not self.chunked:
            sq = np.sqrt(div)
            spice = np.sqrt(np.maximum(st["colsq"], 0.0) / div) / np.sqrt(N)
            return LinearSystem(self._C / sq, d.rewards / sq, "brm", N, d.scale, spice)
        if self.evaluation == "brm":
            system = _double_sampled_system(st["CC"] / div, st["Cr"] / div, float(st["rr"]) / div, N, d.scale, "clip")
            return dataclasses.replace(system, evaluation="brm")
        M = 0.5 * (st["C12"] + st["C12"].T) / div
        m = 0.5 * (st["m1"] + st["m2"]) / div
        return _double_sampled_system(M, m, float(d.rewards @ d.rewards2) / div, N, d.scale, self.psd)


def _dask_statistics(args_per_chunk, scheduler) -> dict:
    """:func:`chunk_statistics` of every chunk as dask tasks, summed by a tree of dask tasks."""
    try:
        import dask
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("scheduler= needs dask; install the optional extra: pip install 'cvxlspi[dask]'") from exc
    parts = [dask.delayed(chunk_statistics)(*args) for args in args_per_chunk]
    while len(parts) > 1:  # pairwise sums: a tree, so no single task holds every part
        parts = [dask.delayed(_sum_statistics)(parts[i: i + 2]) for i in range(0, len(parts), 2)]
    total = parts[0]
    if hasattr(scheduler, "compute") and hasattr(scheduler, "gather"):  # a distributed.Client
        return scheduler.compute(total).result()
    return total.compute(scheduler=scheduler)


def _double_sampled_system(M, m, kappa, N, scale, psd) -> LinearSystem:
    r"""The exact factor :math:`(A, b)` of :math:`w^\top Mw - 2m^\top w + \kappa` (module notes)."""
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
    return LinearSystem(A, b, "brm-double", N, scale, _spice(A, N), n_clipped, min_eig)


def _prepare(transitions, basis, policy_or_next_actions, gamma, evaluation, terminal, scale):
    data = EvaluationData(transitions, basis, gamma, terminal=terminal, scale=scale)
    p = policy_or_next_actions
    a2 = None
    if isinstance(p, (tuple, list)) and len(p) == 2 and evaluation == "brm-double" and not callable(p):
        p, a2 = p
    return data, p, a2


def build_linear_system(transitions, basis, policy_or_next_actions, gamma, evaluation: str = "lstdq", *,
                        terminal: str = "zero", scale: str = "mean", psd: str = "clip") -> LinearSystem:
    """The raw pair (A, b) of one policy-evaluation step; see :func:`build_problem`.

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
        The discount factor.
    evaluation : {"lstdq", "brm", "brm-double"}, default "lstdq"
        The evaluation rule (see the module notes for the formulas).
    terminal : {"zero", "bootstrap"}, default "zero"
        ``"zero"``: no bootstrap from the next state of a terminated transition.
    scale : {"mean", "sum"}, default "mean"
        Divide the sums by N (``lam`` then means the same for any batch size) or not.
    psd : {"clip", "raise"}, default "clip"
        ``"brm-double"``: clip an indefinite double-sampled Gram M to PSD, or raise ``ValueError``.

    Returns
    -------
    LinearSystem
        ``A``, ``b``, the SPICE weights and the clipping diagnostics.
    """
    check_choice(evaluation, "evaluation", EVALUATIONS)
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
