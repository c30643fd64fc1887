"""The Laplace-operator eigenfunction basis (thesis §3.4.3, docs/errata.md item 16)."""

from __future__ import annotations

import warnings

import numpy as np

from cvxlspi._validation import (
    check_int,
    check_positive_float,
)

from cvxlspi.bases._core import Basis, register_basis, _fmt, _json_array




# ---------------------------------------------------------------------------
# Laplace (Hilbert-space / Dirichlet-Laplacian eigenfunction) basis
# ---------------------------------------------------------------------------
@register_basis
class Laplace(Basis):
    r"""Laplace-operator eigenfunctions on the box :math:`\prod_j [-L_j, L_j]` (thesis §3.4.3, docs/errata.md item 16).

    .. math::

        \phi_k(z) = \prod_{j=1}^{d} L_j^{-1/2} \sin\Big(\frac{\pi k_j (z_j + L_j)}{2 L_j}\Big),
        \qquad k \in \{1, \dots, M\}^d, \qquad
        \lambda_k = \sum_{j=1}^d \Big(\frac{\pi k_j}{2 L_j}\Big)^2,

    with the product over **all** d inputs of z = [s, a] (the thesis' (3.35) stops at d − 1,
    docs/errata.md item 16). :math:`M^d` functions plus the optional constant (eq. 3.30): M = 20 on the 1-D
    LQR's (s, a) gives 401 features. Ordering: the constant, then k in C order over the inputs
    (the last input's index varies fastest): ``(1,1), (1,2), ..., (1,M), (2,1), ...``.

    The functions vanish at :math:`z_j = \pm L_j` and are orthonormal on the box; outside it the
    formula is evaluated as is (no clipping): the sines continue periodically (period
    :math:`4L_j`, odd reflection at :math:`\pm L_j`), so Q-values outside the box are echoes of
    the values inside and mean nothing. In particular a greedy action grid that extends
    beyond the fitted action bounds can pick spurious maxima. Evaluating (``__call__``,
    ``state_factor``, ``action_factor``, ``q_grid``) at inputs with :math:`|z_j| > L_j` by more
    than :attr:`OUTSIDE_RTOL` (relative) emits one ``UserWarning`` per call; in-range data are
    silent. :math:`\lambda_k` are the eigenvalues of
    :math:`-\Delta` (Dirichlet); they matter only for spectral weighting / GP priors (Solin &
    Särkkä 2020). Evaluated via per-dimension sine tables combined by row-wise Kronecker
    (Khatri–Rao) products.

    Parameters
    ----------
    M : int >= 1
        Resolution (frequencies per input).
    bounds : array_like of shape (d,), optional
        Half-widths :math:`L_j > 0`. Default: set by :meth:`fit` to ``1.1 · max_i |z_ij|`` per input
        (thesis §6.1.2, docs/errata.md item 16).
    constant : bool, default True
    state_dim, action_dim : int, optional
        Split of z; otherwise set by :meth:`fit`.

    Attributes
    ----------
    bounds_ : ndarray (d,)
        Half-widths in use (after :meth:`fit`, or the given ``bounds``).
    """

    #: margin of the default bounds over the data (thesis §6.1.2)
    BOUNDS_MARGIN = 1.1
    #: inputs beyond ``bounds * (1 + OUTSIDE_RTOL)`` trigger a UserWarning (the sines are periodic)
    OUTSIDE_RTOL = 0.01

    def to_dict(self) -> dict:
        """A JSON-able description (M, the fitted bounds or None, constant and dimensions); inverse: :meth:`from_dict`.

        Returns
        -------
        dict
            ``{"type": ..., ...}`` of plain JSON types, as :func:`basis_to_dict`.
        """
        L = self._L()
        return {"type": "Laplace", "M": self.M, "bounds": None if L is None else np.asarray(L).tolist(),
                "constant": self.constant, **self._saved_dims()}

    @classmethod
    def from_dict(cls, d: dict) -> Laplace:
        bounds = None if d["bounds"] is None else _json_array(d["bounds"], "bounds")
        return cls(d["M"], bounds, d["constant"], state_dim=d["state_dim"], action_dim=d["action_dim"])

    def __init__(self, M: int, bounds=None, constant: bool = True, *, state_dim=None, action_dim=None):
        self.M = check_int(M, "M", minimum=1)
        self.bounds = None if bounds is None else check_positive_float(bounds, "bounds")
        super().__init__(constant=constant, state_dim=state_dim, action_dim=action_dim)

    # -- dimensions / fitting
    def _implied_input_dim(self):
        return None if self.bounds is None else self.bounds.size

    def _needs_data(self):
        return self.bounds is None

    def _needs_data_reason(self):
        return "bounds=None are set from the data"

    def _fit_data(self, S, A):
        Z = S if A is None else np.hstack([S, A])
        if self.bounds is not None:
            self.bounds_ = self.bounds.copy()
            return
        L = self.BOUNDS_MARGIN * np.abs(Z).max(axis=0)
        if np.any(L <= 0):
            j = int(np.flatnonzero(L <= 0)[0])
            raise ValueError(
                f"input column {j} of [states, actions] is identically 0, so the default bound "
                f"1.1*max|x| would be 0; pass bounds explicitly (bounds must be > 0)"
            )
        self.bounds_ = L

    def _L(self) -> np.ndarray:
        return self.bounds_ if hasattr(self, "bounds_") else self.bounds

    def _count(self, d):
        return self.M**d + int(self.constant)

    # -- evaluation
    def _table(self, x: np.ndarray, L: float) -> np.ndarray:
        """(n, M) sine table L^{-1/2} sin(pi k (x + L) / (2L)), k = 1..M."""
        k = np.arange(1, self.M + 1)
        return np.sin(np.outer((x + L) * (np.pi / (2.0 * L)), k)) / np.sqrt(L)

    def _khatri_rao(self, X: np.ndarray, L: np.ndarray) -> np.ndarray:
        """Row-wise Kronecker product of the per-column tables: (n, M**X.shape[1])."""
        out = np.ones((X.shape[0], 1))
        for j in range(X.shape[1]):
            out = (out[:, :, None] * self._table(X[:, j], L[j])[:, None, :]).reshape(X.shape[0], out.shape[1] * self.M)
        return out

    def _warn_outside(self, X: np.ndarray, L: np.ndarray, offset: int = 0, stacklevel: int = 4) -> bool:
        """One UserWarning if some |X[:, j]| exceeds L[j] by more than OUTSIDE_RTOL; True if warned."""
        if X.size == 0 or X.shape[1] == 0:
            return False
        top = np.abs(X).max(axis=0)  # vectorised, O(n d)
        over = top > L * (1.0 + self.OUTSIDE_RTOL)
        if not over.any():
            return False
        j = int(np.flatnonzero(over)[0])
        warnings.warn(
            f"Laplace basis evaluated outside its bounds: input column {offset + j} of [states, actions] "
            f"reaches |z| = {float(top[j]):.4g} > L = {float(L[j]):.4g}; the sine features continue "
            "periodically outside [-L, L], so Q-values there are meaningless (a greedy grid beyond the "
            "bounds can pick spurious maxima). Refit on data covering the range or pass larger bounds.",
            UserWarning,
            stacklevel=stacklevel,
        )
        return True

    def _evaluate(self, S, A) -> np.ndarray:
        Z = S if A is None else np.hstack([S, A])
        self._warn_outside(Z, self._L())
        return self._features(Z)

    def _with_constant(self, F: np.ndarray) -> np.ndarray:
        return np.hstack([np.ones((F.shape[0], 1)), F]) if self.constant else F

    def _features(self, Z):
        return self._with_constant(self._khatri_rao(Z, self._L()))

    def _state_factor(self, S):
        ds, da = self._dims()
        self._warn_outside(S, self._L()[:ds])
        F = self._khatri_rao(S, self._L()[:ds])
        return self._with_constant(np.repeat(F, self.M**da, axis=1))

    def _action_factor(self, A):
        ds, da = self._dims()
        self._warn_outside(A, self._L()[ds:], offset=ds)
        F = self._khatri_rao(A, self._L()[ds:])
        return self._with_constant(np.tile(F, (1, self.M**ds)))

    def q_grid(self, w, states, actions) -> np.ndarray:
        """As :meth:`Basis.q_grid`, using the low-rank form ``w0 + Ψ_S W Ψ_Aᵀ`` (W = w reshaped
        to (M**state_dim, M**action_dim)); same values, O(n M^ds M^da + n m M^da) flops.

        States or candidate actions outside the bounds :math:`[-L_j, L_j]` (by more than
        :attr:`OUTSIDE_RTOL`) give meaningless, periodically continued Q-values; a ``UserWarning``
        is emitted once per call. Keep greedy action grids inside the fitted action bounds.
        """
        w = self._check_w(w)
        ds, da = self._ready()
        if da == 0:
            return super().q_grid(w, states, actions)
        S = self._check_states(states, ds)
        A = self._check_actions(actions, da, None)
        L = self._L()
        if not self._warn_outside(S, L[:ds], stacklevel=3):  # at most one warning per call
            self._warn_outside(A, L[ds:], offset=ds, stacklevel=3)
        w0, W = (w[0], w[1:]) if self.constant else (0.0, w)
        W = W.reshape(self.M**ds, self.M**da)
        return w0 + (self._khatri_rao(S, L[:ds]) @ W) @ self._khatri_rao(A, L[ds:]).T

    # -- spectral information
    @property
    def multi_indices(self) -> np.ndarray:
        """Integer (n_features, d): the frequency vector k of each feature; the constant gets k = 0."""
        ds, da = self._ready()
        d = ds + da
        K = np.stack(np.meshgrid(*[np.arange(1, self.M + 1)] * d, indexing="ij"), axis=-1).reshape(-1, d)
        return np.vstack([np.zeros((1, d), dtype=int), K]) if self.constant else K

    @property
    def eigenvalues(self) -> np.ndarray:
        r"""Eigenvalues :math:`\lambda_k = \sum_j (\pi k_j / (2L_j))^2` aligned with the features.

        Shape (n_features,); the constant feature (if any) gets 0.
        """
        K = self.multi_indices
        lam = ((np.pi * K / (2.0 * self._L())) ** 2).sum(axis=1)
        return lam

    def _feature_names(self):
        K = self.multi_indices
        rows = K[1:] if self.constant else K
        names = ["phi(" + ",".join(str(int(v)) for v in k) + ")" for k in rows]
        return (["1"] if self.constant else []) + names

    def _params_repr(self):
        L = self._L()
        b = "None" if L is None else _fmt(L)
        return f"M={self.M}, bounds={b}, constant={self.constant}{self._dims_repr()}"
