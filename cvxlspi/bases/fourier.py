"""The Fourier basis (Konidaris, Osentoski & Thomas 2011)."""

from __future__ import annotations

import itertools
import math

import numpy as np

from cvxlspi._validation import (
    check_int,
    check_matrix,
)

from cvxlspi.bases._core import Basis, register_basis, _fmt, _json_array




# ---------------------------------------------------------------------------
# Fourier (cosine) basis of Konidaris, Osentoski & Thomas (2011)
# ---------------------------------------------------------------------------
@register_basis
class Fourier(Basis):
    r"""Fourier cosine basis on a box (Konidaris, Osentoski & Thomas 2011).

    With every input scaled to the unit interval, :math:`\bar x_j = (x_j - l_j)/(h_j - l_j)`,
    a state basis has one feature per integer frequency vector :math:`c \in \{0, \dots, n\}^{d_s}`:

    .. math:: \phi_c(s) = \cos(\pi\, c^\top \bar s),

    the "full Fourier basis of order n", :math:`(n + 1)^{d_s}` features; :math:`c = 0` is the
    constant. On the input ``[s, a]`` of a continuous action the features are products of a
    state and an action cosine,

    .. math:: \phi_{(c_s, c_a)}(s, a) = \cos(\pi\, c_s^\top \bar s)\,\cos(\pi\, c_a^\top \bar a),

    which keeps every feature a product of a function of s and one of a (the separable
    structure the greedy step uses). Konidaris et al.'s cosine of the concatenated input,
    :math:`\cos(\pi (c_s^\top\bar s + c_a^\top\bar a))`, is not separable. For a discrete
    action set use ``ActionBlocks(Fourier(n), n_actions)``, the usual choice on classic control.

    Parameters
    ----------
    order : int >= 0
        Highest frequency n per input.
    bounds : array_like of shape (d, 2), optional
        ``[low, high]`` of each input of ``z = [s, a]`` (low < high; ``[low, high]`` alone
        for a single input). Default: set by
        :meth:`fit` to the range of the data.
    max_nonzero : int, optional
        Keep only frequency vectors with at most this many non-zero entries (Konidaris et
        al.'s remedy for the :math:`(n+1)^d` growth in high dimensions); None keeps all.
    constant : bool, default True
        Keep the constant feature (c = 0), first.
    state_dim, action_dim : int, optional
        Split of z; otherwise set by :meth:`fit`.

    Attributes
    ----------
    bounds_ : ndarray (d, 2)
        The box in use (after :meth:`fit`, or the given ``bounds``).
    frequencies : ndarray (n_features, d)
        The frequency vectors c, state part then action part, in C order (the last input's
        frequency varies fastest).

    Notes
    -----
    Outside the box the cosines continue as their even reflection about the box faces
    (:math:`\cos(\pi c(1 + \epsilon)) = \cos(\pi c(1 - \epsilon))`), so a state slightly beyond
    the data range gets the features of its mirror image inside; nothing is clipped.

    References
    ----------
    G. Konidaris, S. Osentoski and P. Thomas, "Value function approximation in reinforcement
    learning using the Fourier basis", AAAI 2011.
    """

    def to_dict(self) -> dict:
        """A JSON-able description, fitted box included (inverse: :meth:`from_dict`)."""
        box = self._box()
        return {"type": "Fourier", "order": self.order, "bounds": None if box is None else np.asarray(box).tolist(),
                "max_nonzero": self.max_nonzero, "constant": self.constant, **self._saved_dims()}

    @classmethod
    def from_dict(cls, d: dict) -> Fourier:
        """Rebuild a basis from :meth:`to_dict`."""
        bounds = None if d["bounds"] is None else _json_array(d["bounds"], "bounds")
        return cls(d["order"], bounds, d["max_nonzero"], d["constant"], state_dim=d["state_dim"],
                   action_dim=d["action_dim"])

    def __init__(self, order: int, bounds=None, max_nonzero: int | None = None, constant: bool = True, *,
                 state_dim=None, action_dim=None):
        self.order = check_int(order, "order", minimum=0)
        self.max_nonzero = None if max_nonzero is None else check_int(max_nonzero, "max_nonzero", minimum=1)
        self.bounds = None if bounds is None else self._check_box(bounds, "bounds")
        super().__init__(constant=constant, state_dim=state_dim, action_dim=action_dim)
        if self.order == 0 and not self.constant:
            raise ValueError("order must be >= 1 when constant=False (order 0 has only the constant feature)")

    @staticmethod
    def _check_box(bounds, name: str) -> np.ndarray:
        if np.ndim(bounds) == 1 and np.size(bounds) == 2:  # one input: [low, high]
            bounds = [bounds]
        box = check_matrix(bounds, name, n_cols=2, allow_empty=False)
        if np.any(box[:, 1] <= box[:, 0]):
            j = int(np.flatnonzero(box[:, 1] <= box[:, 0])[0])
            raise ValueError(f"{name} must hold rows [low, high] with low < high, got {box[j].tolist()} in row {j}")
        return box

    # -- dimensions / fitting
    def _implied_input_dim(self):
        return None if self.bounds is None else self.bounds.shape[0]

    def _needs_data(self):
        return self.bounds is None

    def _needs_data_reason(self):
        return "bounds=None are set from the data range"

    def _fit_data(self, S, A):
        if self.bounds is not None:
            self.bounds_ = self.bounds.copy()
            return
        Z = S if A is None else np.hstack([S, A])
        box = np.stack([Z.min(axis=0), Z.max(axis=0)], axis=1)
        if np.any(box[:, 1] <= box[:, 0]):
            j = int(np.flatnonzero(box[:, 1] <= box[:, 0])[0])
            raise ValueError(
                f"input column {j} of [states, actions] is constant ({box[j, 0]!r}), so its range is "
                "empty; pass bounds=[[low, high], ...] explicitly"
            )
        self.bounds_ = box

    def _box(self) -> np.ndarray:
        return self.bounds_ if hasattr(self, "bounds_") else self.bounds

    def _frequencies(self, d: int) -> np.ndarray:
        cache = self.__dict__.setdefault("_freq_cache", {})
        if d not in cache:
            cache[d] = self._make_frequencies(d)
        return cache[d]

    def _make_frequencies(self, d: int) -> np.ndarray:
        grid = np.array(list(itertools.product(range(self.order + 1), repeat=d)), dtype=np.int64).reshape(-1, d)
        keep = np.ones(grid.shape[0], dtype=bool)
        if self.max_nonzero is not None:
            keep &= (grid != 0).sum(axis=1) <= self.max_nonzero
        if not self.constant:
            keep &= grid.any(axis=1)
        return grid[keep]

    def _count(self, d):
        # counted, not enumerated: a huge order must be refusable before any array exists
        kmax = d if self.max_nonzero is None else min(self.max_nonzero, d)
        total = sum(math.comb(d, j) * self.order**j for j in range(kmax + 1))
        return int(total - (0 if self.constant else 1))

    @property
    def frequencies(self) -> np.ndarray:
        """Integer (n_features, d): the frequency vector c of each feature."""
        ds, da = self._ready()
        return self._frequencies(ds + da)

    # -- evaluation
    def _scaled(self, X: np.ndarray, box: np.ndarray) -> np.ndarray:
        return (X - box[:, 0]) / (box[:, 1] - box[:, 0])

    def _cos(self, X: np.ndarray, box: np.ndarray, C: np.ndarray) -> np.ndarray:
        """cos(pi * Xbar @ C.T), shape (n, n_features); a row of ones when there are no inputs."""
        if X.shape[1] == 0:
            return np.ones((X.shape[0], C.shape[0]))
        return np.cos(np.pi * (self._scaled(X, box) @ C.T))

    def _features(self, Z):
        ds, da = self._dims()
        C, box = self._frequencies(ds + da), self._box()
        return self._cos(Z[:, :ds], box[:ds], C[:, :ds]) * self._cos(Z[:, ds:], box[ds:], C[:, ds:])

    def _state_factor(self, S):
        ds, da = self._dims()
        return self._cos(S, self._box()[:ds], self._frequencies(ds + da)[:, :ds])

    def _action_factor(self, A):
        ds, da = self._dims()
        return self._cos(A, self._box()[ds:], self._frequencies(ds + da)[:, ds:])

    def _feature_names(self):
        ds, da = self._dims()

        def cos(c, x):
            return "cos(pi*[" + ",".join(str(int(v)) for v in c) + f"].{x})"

        if da == 0:
            return [cos(c, "s") for c in self.frequencies]
        return [cos(c[:ds], "s") + "*" + cos(c[ds:], "a") for c in self.frequencies]

    def _params_repr(self):
        box = self._box()
        b = "None" if box is None else "[" + ", ".join(_fmt(r) for r in box) + "]"
        extra = "" if self.max_nonzero is None else f", max_nonzero={self.max_nonzero}"
        return f"order={self.order}, bounds={b}{extra}, constant={self.constant}{self._dims_repr()}"
