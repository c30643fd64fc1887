"""Gaussian radial basis functions (thesis §3.4.2)."""

from __future__ import annotations

import numbers

import numpy as np

from cvxlspi._validation import (
    check_int,
    check_matrix,
    check_positive_float,
    check_seed,
    check_vector,
)

from cvxlspi.bases._core import Basis, register_basis, _fmt, _json_array




# ---------------------------------------------------------------------------
# Gaussian RBFs
# ---------------------------------------------------------------------------
def _check_box(low, high) -> tuple[np.ndarray, np.ndarray]:
    lo = check_vector(low, "low")
    hi = check_vector(high, "high")
    if lo.size != hi.size:
        if lo.size == 1:
            lo = np.full(hi.size, lo[0])
        elif hi.size == 1:
            hi = np.full(lo.size, hi[0])
        else:
            raise ValueError(f"low and high must have the same length, got {lo.size} and {hi.size}")
    if np.any(hi <= lo):
        j = int(np.flatnonzero(hi <= lo)[0])
        raise ValueError(f"high must be > low in every dimension, got low[{j}]={float(lo[j])!r}, "
                         f"high[{j}]={float(hi[j])!r}")
    return lo, hi


@register_basis
class GaussianRBF(Basis):
    r"""Gaussian radial basis functions on :math:`z = [s, a]` (thesis §3.4.2, eq. 3.34).

    .. math:: \phi_j(z) = \exp\Big(-\sum_{i=1}^d \frac{(z_i - c_{ji})^2}{2\,\ell_i^2}\Big),

    with ``width`` :math:`\ell` a scalar (isotropic, :math:`\exp(-\|z-c_j\|^2/(2\ell^2))`) or a
    vector of per-dimension widths (axis-aligned; useful because states and actions have
    different ranges, thesis §6.1.2). The thesis' :math:`\exp(-\|x-\mu\|^2/l)` is the scalar case
    with :math:`l = 2\ell^2`. Features: the constant (optional) then one per center, in the
    order of ``centers``.

    Default width (``width=None``; the thesis gives no rule): per dimension, the side of the
    box spanned by the centers divided by :math:`n_c^{1/d}` — the typical spacing of ``n_c``
    centers spread over a d-dimensional box. :meth:`uniform` and :meth:`grid` use the box
    ``[low, high]`` instead (for :meth:`grid`, the exact grid spacing). A dimension in which all
    centers coincide gets width 1.

    Parameters
    ----------
    centers : array_like, shape (n_centers, d) (or (n_centers,) for d = 1)
    width : float or array_like of shape (d,), optional
        Strictly positive.
    constant : bool, default True
    state_dim, action_dim : int, optional
        Split of z; one is enough (d is known from ``centers``). Otherwise set by :meth:`fit`.

    Attributes
    ----------
    centers : ndarray (n_centers, d)
    width : ndarray (d,)
        Per-dimension widths actually used.
    """

    def to_dict(self) -> dict:
        """A JSON-able description (centers, widths, constant and dimensions); inverse: :meth:`from_dict`.

        Returns
        -------
        dict
            ``{"type": ..., ...}`` of plain JSON types, as :func:`basis_to_dict`.
        """
        return {"type": "GaussianRBF", "centers": self.centers.tolist(), "width": self.width.tolist(),
                "constant": self.constant, **self._saved_dims()}

    @classmethod
    def from_dict(cls, d: dict) -> GaussianRBF:
        return cls(_json_array(d["centers"], "centers"), _json_array(d["width"], "width"), d["constant"],
                   state_dim=d["state_dim"], action_dim=d["action_dim"])

    def __init__(self, centers, width=None, constant: bool = True, *, state_dim=None, action_dim=None):
        C = check_matrix(centers, "centers", allow_empty=False)
        self.centers = C
        d = C.shape[1]
        if width is None:
            span = C.max(axis=0) - C.min(axis=0)
            w = span / C.shape[0] ** (1.0 / d)
            self.width = np.where(w > 0, w, 1.0)
        else:
            # a scalar is broadcast (isotropic); a vector must have length d
            self.width = check_positive_float(width, "width", length=d)
        super().__init__(constant=constant, state_dim=state_dim, action_dim=action_dim)

    @classmethod
    def uniform(
        cls,
        n_centers: int,
        low,
        high,
        width=None,
        seed: int | None = None,
        constant: bool = True,
        *,
        state_dim=None,
        action_dim=None,
    ) -> GaussianRBF:
        """Centers drawn uniformly in the box ``[low, high]`` (thesis §6.1.2).

        The thesis' 1-D LQR uses states in [−8, 8] and actions in [−4, 4]:
        ``GaussianRBF.uniform(100, low=[-8, -4], high=[8, 4], seed=0)``.
        Default width: ``(high − low) / n_centers ** (1/d)`` per dimension.
        """
        n_centers = check_int(n_centers, "n_centers", minimum=1)
        lo, hi = _check_box(low, high)
        rng = np.random.default_rng(check_seed(seed))
        C = rng.uniform(lo, hi, size=(n_centers, lo.size))
        if width is None:
            width = (hi - lo) / n_centers ** (1.0 / lo.size)
        return cls(C, width, constant, state_dim=state_dim, action_dim=action_dim)

    @classmethod
    def grid(
        cls,
        n_per_dim,
        low,
        high,
        width=None,
        constant: bool = True,
        *,
        state_dim=None,
        action_dim=None,
    ) -> GaussianRBF:
        """Centers on a regular grid over ``[low, high]`` (endpoints included), C order.

        ``n_per_dim`` is an int (same in every dimension) or one int per dimension.
        Default width: the grid spacing ``(high − low) / (n − 1)`` per dimension
        (``high − low`` if n = 1).
        """
        lo, hi = _check_box(low, high)
        if isinstance(n_per_dim, numbers.Integral) and not isinstance(n_per_dim, bool):
            counts = [check_int(n_per_dim, "n_per_dim", minimum=1)] * lo.size
        else:
            counts = [check_int(k, "n_per_dim", minimum=1) for k in n_per_dim]
            if len(counts) != lo.size:
                raise ValueError(f"n_per_dim must have length {lo.size} (as low/high), got {len(counts)}")
        axes = [np.linspace(lo[i], hi[i], counts[i]) for i in range(lo.size)]
        C = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, lo.size)
        if width is None:
            width = np.array([(hi[i] - lo[i]) / max(counts[i] - 1, 1) for i in range(lo.size)])
        return cls(C, width, constant, state_dim=state_dim, action_dim=action_dim)

    @property
    def n_centers(self) -> int:
        return self.centers.shape[0]

    def _implied_input_dim(self):
        return self.centers.shape[1]

    def _count(self, d):
        return self.n_centers + int(self.constant)

    def _gauss(self, X: np.ndarray, cols: slice) -> np.ndarray:
        C = self.centers[:, cols]
        w = self.width[cols]
        r2 = np.zeros((X.shape[0], C.shape[0]))
        for j in range(X.shape[1]):  # loop over input dimensions only
            r2 += ((X[:, j : j + 1] - C[None, :, j]) / w[j]) ** 2
        out = np.exp(-0.5 * r2)
        if self.constant:
            out = np.hstack([np.ones((X.shape[0], 1)), out])
        return out

    def _features(self, Z):
        return self._gauss(Z, slice(None))

    def _state_factor(self, S):
        ds, _ = self._dims()
        return self._gauss(S, slice(0, ds))

    def _action_factor(self, A):
        ds, _ = self._dims()
        return self._gauss(A, slice(ds, None))

    def _feature_names(self):
        return (["1"] if self.constant else []) + [f"rbf{j}" for j in range(self.n_centers)]

    def _params_repr(self):
        return f"n_centers={self.n_centers}, width={_fmt(self.width)}, constant={self.constant}{self._dims_repr()}"
