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
from typing import Any

import numpy as np

import solvers

from cvxlspi._batch import BatchArrays, check_basis_matches
from cvxlspi._chunks import (Parts, batch_summary, check_scheduler, part_greedy, part_masks, part_statistics,
                             part_statistics_change)
from cvxlspi._linear_system import LinearSystem, check_regularizer, double_sampled_system, make_problem, spice
from cvxlspi._validation import check_action_indices, check_choice, check_gamma, check_int, check_matrix, check_real
from cvxlspi.transitions import ShardedTransitions
from cvxlspi.vocabulary import EVALUATIONS, PSD_MODES, REGULARIZERS, SCALES, TERMINALS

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


class EvaluationData:
    r"""Per-batch cache for repeated policy evaluation: Φ, r, masks and next-state factors.

    Parameters
    ----------
    transitions : Transitions or ShardedTransitions
        The batch (any object with ``states, actions, rewards, next_states, terminated,
        truncated`` and optionally ``next_states2``), or shards on disk
        (:class:`~cvxlspi.transitions.ShardedTransitions`, which needs ``chunk_size``).
    basis : Basis
        A *fitted* basis (LSPI fits a copy on the batch).
    gamma : float in [0, 1)
    terminal : {"zero", "bootstrap"}, default "zero"
    scale : {"mean", "sum"}, default "mean"
    check_input : bool, default True
        False skips the validation of the arguments and of the basis against the batch
        (``transitions`` must then be a :class:`BatchArrays` or a ``ShardedTransitions``),
        for callers that did it.
    chunk_size : int, optional
        Work in chunks of this many rows and keep no N × p matrix (``Phi`` is then None):
        memory O(chunk_size · p + p²). See :class:`Evaluator`.
    scheduler : distributed.Client or str, optional
        Chunked route only: the chunks' work runs as dask tasks (:mod:`cvxlspi._chunks`);
        a ``ShardedTransitions`` is then read by the workers, never by this process.

    Attributes
    ----------
    Phi : ndarray (N, p)
        Features of the batch, computed once (None when chunked).
    masks : list of ndarray (N,)
        Per next-state set: 1.0 where the next state bootstraps, 0.0 for terminated
        transitions when ``terminal="zero"`` (None for shards).
    mask : ndarray (N,)
        ``masks[0]``.
    parts : cvxlspi._chunks.Parts or None
        The chunked route's parts of the batch.
    """

    def __init__(self, transitions, basis, gamma, *, terminal: str = "zero", scale: str = "mean",
                 check_input: bool = True, chunk_size: int | None = None, scheduler=None):
        sharded = isinstance(transitions, ShardedTransitions)
        if chunk_size is not None:
            chunk_size = check_int(chunk_size, "chunk_size", minimum=1)
        elif sharded:
            raise ValueError("chunk_size must be an int >= 1 for a ShardedTransitions (its statistics are summed "
                             "chunk by chunk), got None")
        self.chunk_size = chunk_size
        self.scheduler = check_scheduler(scheduler)
        self.batch: Any  # BatchArrays, or ShardedTransitions (self.sharded)
        if check_input:
            self.batch = transitions if sharded else BatchArrays.from_transitions(transitions)
            self.gamma = check_gamma(gamma)
            self.terminal = check_choice(terminal, "terminal", TERMINALS)
            self.scale = check_choice(scale, "scale", SCALES)
            if not sharded:
                check_basis_matches(basis, self.batch)
        else:
            self.batch, self.gamma, self.terminal, self.scale = transitions, float(gamma), terminal, scale
        self.basis = basis
        self.sharded = sharded
        bt = self.batch
        self.parts = None if chunk_size is None else Parts(bt, chunk_size, self.scheduler)
        self.Phi = None if chunk_size is not None else np.ascontiguousarray(basis(bt.states, bt.actions))
        if sharded:  # nothing per transition is held here
            self.rewards = self.rewards2 = self.mask = self.masks = None
        else:
            self.rewards = bt.rewards
            # second sample (brm-double): its own reward and termination when recorded
            self.rewards2 = bt.rewards2 if bt.rewards2 is not None else bt.rewards
            self.masks = part_masks(bt, terminal)
            self.mask = self.masks[0]
        self._sf: dict = {}
        self._gram = None
        self._Phi_r = None
        self._summary: dict | None = None

    @property
    def n_samples(self) -> int:
        return len(self.batch) if self.sharded else self.batch.n

    @property
    def n_features(self) -> int:
        return self.basis.n_features

    @property
    def discrete(self) -> bool:
        return bool(self.batch.discrete)

    @property
    def action_dim(self) -> int:
        return int(self.batch.action_dim)

    def chunks(self):
        """Row slices of at most ``chunk_size`` rows (one slice of all rows without chunking)."""
        n = self.n_samples
        step = n if self.chunk_size is None else self.chunk_size
        return (slice(i, min(i + step, n)) for i in range(0, n, step))

    @property
    def has_second_sample(self) -> bool:
        if self.sharded:
            return "next_states2" in self.batch.optional_fields
        return self.batch.next_states2 is not None

    @property
    def has_terminated2(self) -> bool:
        if self.sharded:
            return "terminated2" in self.batch.optional_fields
        return self.batch.terminated2 is not None

    def summary(self) -> dict:
        """Ranges of states and actions, discrete actions seen and terminations (:func:`cvxlspi._chunks.batch_summary`)."""
        if self._summary is None:
            self._summary = batch_summary(self.parts if self.parts is not None
                                          else Parts(self.batch, max(1, self.n_samples), None))
        return self._summary

    def n_terminated(self) -> int:
        """Terminated transitions of the batch."""
        if self.sharded:
            return int(self.summary()["n_terminated"])
        return int(self.batch.terminated.sum())

    @property
    def divisor(self) -> float:
        """N for ``scale="mean"``, 1 for ``"sum"``."""
        return float(self.n_samples) if self.scale == "mean" else 1.0

    def _in_memory(self, what: str) -> None:
        if self.sharded:
            raise ValueError(f"{what} needs the batch in memory, got a ShardedTransitions (its shards are read "
                             "chunk by chunk); load it with Transitions.concatenate([...shard(i)...]) if it fits")

    def next_states(self, which: int = 1) -> np.ndarray:
        """The next states (``which=2``: the double sample)."""
        self._in_memory("next_states")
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
        argument named in the errors (e.g. ``"policy0"``). For shards a callable is applied
        here, one shard after another (``policy0`` of LSPI; the greedy steps run on the parts).
        """
        if callable(next_actions):
            if self.sharded:
                if which == 2 and not self.has_second_sample:
                    self.next_states(2)  # the named error
                parts = self.parts
                assert parts is not None  # a ShardedTransitions is always chunked
                next_actions = np.concatenate([np.asarray(next_actions(parts.local(i).next_state_sets[which - 1]))
                                               for i in range(parts.n_parts)])
            else:
                next_actions = next_actions(self.next_states(which))
        if self.discrete:
            return check_action_indices(next_actions, name, self.basis.n_actions, self.n_samples)
        return check_matrix(next_actions, name, n_rows=self.n_samples, n_cols=self.action_dim,
                            cols_label="action_dim")

    def greedy_indices(self, step, w, n_sets: int) -> list:
        """Candidate indices of the greedy ``step`` at each next-state set, part by part (chunked route)."""
        parts = self.parts
        assert parts is not None, "greedy_indices is the chunked route's"
        out = parts.map(part_greedy, common=(step, w, n_sets, self.chunk_size))
        return [np.concatenate([o[j] for o in out]) for j in range(n_sets)]

    def statistics(self, next_actions, evaluation: str, gram: bool, parts=None) -> dict:
        """The chunked route's statistics of the policy with these ``next_actions``, summed over the parts."""
        parts = self.parts if parts is None else parts
        assert parts is not None, "statistics is the chunked route's"
        per_part = [list(x) for x in zip(*[parts.split(a) for a in next_actions])]
        return parts.map(part_statistics, per_part=[per_part],
                         common=(self.basis, self.gamma, evaluation, self.terminal, gram, self.chunk_size),
                         reduce=True)

    def statistics_change(self, rows, new_actions, old_actions, evaluation: str, parts=None) -> dict:
        """What the chunked statistics gain when the next actions of ``rows`` (sorted) change from old to new."""
        parts = self.parts if parts is None else parts
        assert parts is not None, "statistics_change is the chunked route's"
        cut = np.searchsorted(rows, parts.offsets)
        which, per_part = [], []
        for i in range(parts.n_parts):
            r = rows[cut[i]: cut[i + 1]]
            if r.size:
                which.append(i)
                per_part.append((r - parts.offsets[i], [a[r] for a in new_actions], [a[r] for a in old_actions]))
        return parts.map(part_statistics_change, per_part=[per_part],
                         common=(self.basis, self.gamma, evaluation, self.terminal, self.chunk_size),
                         which=which, reduce=True)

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
        """``(ΦᵀΦ, Φᵀr)``, computed once (summed over the parts when chunked)."""
        if self._gram is None:
            if self.parts is not None:
                n = self.n_samples
                zeros = np.zeros(n, dtype=np.int64) if self.discrete else np.zeros((n, self.action_dim))
                st = self.statistics([zeros], "lstdq", True)
                self._gram, self._Phi_r = st["G"], st["Pr"]
            else:
                self._gram, self._Phi_r = self.Phi.T @ self.Phi, self.Phi.T @ self.rewards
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


def _changed_rows(new, old) -> np.ndarray:
    """Indices of the rows where two action arrays differ (exact comparison)."""
    d = new != old
    return np.flatnonzero(d.any(axis=1) if d.ndim == 2 else d)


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
    summed over row chunks (``cvxlspi._statistics.chunk_statistics``), and an update recomputes the features
    of the changed rows only, so memory is O(chunk · p + p²). The system is then built from
    p × p statistics: ``"brm"`` becomes the exact (p + 1) × p factor of
    :math:`\|r - Cw\|^2 = w^\top C^\top C w - 2 r^\top C w + r^\top r` (as ``"brm-double"``
    does), which squares the condition number of C: prefer ``"lstdq"`` or a regularizer
    with ill-conditioned features (:attr:`brm_route` says which). With a scheduler (a
    ``distributed.Client``, or a dask scheduler name such as ``"threads"``), the parts' work
    — fresh builds and updates — runs as dask tasks (:mod:`cvxlspi._chunks`).

    Parameters
    ----------
    data : EvaluationData
    evaluation : {"lstdq", "brm", "brm-double"}
    psd : {"clip", "raise"}, default "clip"
    incremental : bool, default True
        False rebuilds the system from scratch at every call (the reference route).
    rebuild_share : float in [0, 1], default 0.5
    scheduler : distributed.Client or str, optional
        Chunked route only: where the chunks are computed (dask); default: ``data.scheduler``.

    Attributes
    ----------
    rows_updated : float
        Share of the rows of Φ′ recomputed by the last :meth:`system` call (1.0 for a fresh build).
    brm_route : {"rows", "gram"} or None
        ``"brm"`` only: the system holds the rows of C (in memory), or the (p + 1) × p factor of
        the Gram CᵀC (chunked: the condition number of C squared).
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
        self.chunked = data.chunk_size is not None
        self.scheduler = check_scheduler(scheduler) if scheduler is not None else data.scheduler
        # the parts the chunked statistics are summed over (a scheduler of the evaluator's own: its own map)
        self._parts = data.parts if scheduler is None or not self.chunked else Parts(data.batch, data.chunk_size,
                                                                                    self.scheduler)
        self.n_sets = 2 if evaluation == "brm-double" else 1
        if self.n_sets == 2:
            if not data.has_second_sample:
                data.next_states(2)  # the named error
            if not data.has_terminated2 and data.n_terminated():
                raise ValueError(
                    f"evaluation='brm-double' needs transitions.terminated2 (termination of the second sample) "
                    f"when any transition is terminated ({data.n_terminated()} of {data.n_samples} are), got None: "
                    "record it (collect(..., double_sample=True) does) or use 'lstdq'/'brm'"
                )
        #: "gram": the chunked "brm" system is formed from CᵀC (the condition number squared); "rows": from C
        self.brm_route = "gram" if self.chunked and evaluation == "brm" else ("rows" if evaluation == "brm" else None)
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

    def _build(self, next_actions):
        d, g = self.data, self.data.gamma
        if self.chunked:
            self._stats = d.statistics(next_actions, self.evaluation, d._gram is None, parts=self._parts)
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
        """Replace the contribution of ``rows`` (part by part on the chunked route)."""
        d, g, st = self.data, self.data.gamma, self._stats
        assert st is not None and self._actions is not None  # built by system() first
        if self.chunked:  # recompute the statistics of the rows under both policies: nothing N x p is kept
            change = d.statistics_change(rows, next_actions, self._actions, self.evaluation, parts=self._parts)
            for k in change:
                st[k] += change[k]
            return
        u = rows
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
            return LinearSystem(A, Pr / div, "lstdq", N, d.scale, spice(A, A.shape[0]))
        if self.evaluation == "brm" and not self.chunked:
            sq = np.sqrt(div)
            weights = np.sqrt(np.maximum(st["colsq"], 0.0) / div) / np.sqrt(N)
            return LinearSystem(self._C / sq, d.rewards / sq, "brm", N, d.scale, weights)
        if self.evaluation == "brm":
            system = double_sampled_system(st["CC"] / div, st["Cr"] / div, float(st["rr"]) / div, N, d.scale, "clip")
            return dataclasses.replace(system, evaluation="brm")
        M = 0.5 * (st["C12"] + st["C12"].T) / div
        m = 0.5 * (st["m1"] + st["m2"]) / div
        rr = float(st["rr"]) if self.chunked else float(d.rewards @ d.rewards2)
        return double_sampled_system(M, m, rr / div, N, d.scale, self.psd)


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
