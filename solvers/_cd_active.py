r"""The active-set stage of :mod:`solvers.cd`: primal active-set (feature-sign) steps.

The steps themselves are the compiled kernel :func:`solvers._cd_jit.active_set_run`, the
one implementation; this module gives it the face of the warm start (:class:`_Face`), runs
it (:func:`run_steps`) and certifies where it ends (:func:`active_set`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._cd_state import State, _kernels
from ._cd_support import _append, _factor, finish_and_consider

__all__ = ["active_set"]

#: violators added at once after a cut step (doubling, up to 64, after each exact minimum);
#: a few rather than one: a warm start's face changes by several coordinates at once, and
#: each addition costs a step (the step counts are in the benchmark, ``cvxlspi bench solvers``)
_ADD0 = 4

#: the codes :func:`solvers._cd_jit.active_set_run` returns: budget spent, no KKT violator
#: left, an unbounded face it cannot leave (round-off), a face whose minimum fits ``b``
BUDGET, KKT, UNBOUNDED, INTERPOLATES = 0, 1, 2, 3


@dataclass
class _Face:
    """The active set's state, in the kernel's layout (its arrays are updated in place).

    Attributes
    ----------
    w : ndarray of shape (p,)
        The iterate.
    S, sgn : ndarray of shape (p,)
        The support ``S[:m]`` (int64) and its signs ``sgn[:m]`` (0 on unpenalized coordinates).
    L : ndarray of shape (c, c)
        ``L[:m, :m]``: the lower Cholesky factor of :math:`G_{SS}` (``c``: the largest support,
        ``p``, or at most ``max(n, m)`` when the Gram is not formed).
    banned : ndarray of shape (p,)
        The columns set aside (bool).
    m : int
        The support's size.
    at_min : bool
        Whether ``w`` is the minimum of its face.
    n_new, k_add : int
        The coordinates that joined last, the violators to add next.
    """

    w: np.ndarray
    S: np.ndarray
    sgn: np.ndarray
    L: np.ndarray
    banned: np.ndarray
    m: int
    at_min: bool
    n_new: int = 0
    k_add: int = _ADD0

    @property
    def support(self) -> np.ndarray:
        return self.S[: self.m]

    @classmethod
    def start(cls, st: State) -> _Face:
        """The face of the warm start: its support and the unpenalized columns, less those
        (numerically) in the span of the others, with the signs of ``w``."""
        w = st.w.copy()
        S = np.flatnonzero((w != 0) | st.free)
        R = _factor(st.block(S, S))
        if R is None:
            # a singular support (rank-deficient LSPI systems): the columns that are not in
            # the span of the ones before them, as they would join; w leaves the others at 0
            R, ok = _append(st, np.zeros((0, 0), order="F"), np.zeros(0, dtype=np.intp), S)
            w[S[~ok]] = 0.0
            S = S[ok]
        p, m = st.p, S.size
        G, _, _ = st.source()
        # without the Gram (p > 2n), a p × p factor would cost the memory the residual mode
        # saves: a support has at most rank(A) ≤ n independent columns
        cap = p if G.size else min(p, max(st.problem.n, m))
        L = np.empty((cap, cap))
        L[:m, :m] = R.T
        S_full, sgn = np.zeros(p, dtype=np.int64), np.zeros(p)
        S_full[:m] = S
        sgn[:m] = np.where(st.free[S], 0.0, np.sign(w[S]))
        return cls(w=w, S=S_full, sgn=sgn, L=L, banned=np.array(st.zero_col), m=m, at_min=m == 0)


@dataclass(frozen=True)
class _Run:
    """What a run of the kernel returns besides the face: its code (:data:`KKT`, …), the steps
    taken, and with :data:`KKT` the ``ζ = Aᵀ(b − Aw)`` and ``η = ‖b − Aw‖²`` of its last check."""

    code: int
    steps: int
    zeta: np.ndarray
    eta: float


def run_steps(st: State, f: _Face, budget: int) -> _Run:
    """Up to ``budget`` steps of the compiled active set from ``f`` (updated in place)."""
    G, At, b = st.source()
    code, m, at_min, n_new, k_add, used, zeta, eta = _kernels().active_set_run(
        G, At, b, st.Atb, st.bb, st.diag, st.lam, st.zero_col, f.w, f.S, f.sgn, f.L, f.banned, int(f.m),
        bool(f.at_min), int(f.n_new), int(f.k_add), int(budget), st.sqrt, _ADD0)
    f.m, f.at_min, f.n_new, f.k_add = int(m), bool(at_min), int(n_new), int(k_add)
    return _Run(code=int(code), steps=int(used), zeta=zeta, eta=float(eta))


def active_set(st: State, budget: int) -> bool:
    r"""Primal active-set (feature-sign) iterations, from ``st.w``.

    Repeat: minimize the smooth objective on the support ``S`` with its signs fixed (a
    closed form from the Cholesky factor of :math:`G_{SS}`, extended a column at a time
    when columns join and updated by Givens rotations when they leave); if a sign would
    flip, stop at the first zero crossing and drop the zeroed coordinates; otherwise add
    the worst KKT violators :math:`|\zeta_i| > \rho\lambda_i` (ρ = ‖r‖, or 1/2 for the
    LASSO; 4 after a cut step, twice as many after each exact minimum, up to 64) with the
    sign of :math:`\zeta_i`. Each untruncated step is the exact minimum on a distinct
    (support, sign) pair with a lower objective, so the iteration is finite (Lee, Battle,
    Raina, Ng, "Efficient sparse coding algorithms", NIPS 2006). When several signs would
    flip, the projected arc drops them in one step if that is no worse. A column that is
    (numerically) dependent on the support, or that cannot enter with its sign, is set
    aside; a face on which the square-root objective is unbounded below is left along its
    descent direction. When no violator is left, the point is certified (by its Gram gap
    when that is reliable, else by the support finish on ``A``). A face whose minimum fits
    ``b`` exactly ends the stage with ``st.interpolates`` set (basis pursuit and smoothing
    take that regime). One step = one unit of budget. Returns True when certified optimal.

    The steps are :func:`solvers._cd_jit.active_set_run`, on the Gram, or on the columns of
    ``A`` when the Gram is not formed (``p > 2n``, :attr:`State.residual_mode`).
    """
    f = _Face.start(st)
    run = run_steps(st, f, budget)
    st.steps += run.steps
    st.w = f.w
    if run.code == INTERPOLATES:
        st.interpolates = True
    if run.code == KKT:  # ζ and η at f.w, from the KKT check that ended the run
        return st.certify_on_gram(f.w, "active-set", run.zeta, run.eta) or finish_and_consider(st, "active-set")
    return False
