r"""Basis functions for linear Q-functions :math:`Q(s, a) = \phi(s, a)^\top w`.

Every basis is a function of a state and an action (thesis §3.4, eq. 3.29–3.31):

- the *continuous* bases :class:`Polynomial`, :class:`GaussianRBF`, :class:`Laplace` and
  :class:`Quadratic` take the concatenated input :math:`z = [s, a]` (thesis §3.4: "the input x
  should be the vector [s, a]");
- :class:`ActionBlocks` builds a basis for a *discrete* action set from a state-only basis
  :math:`\psi`, :math:`\phi(s, a) = e_a \otimes \psi(s)` (eq. 3.31, docs/errata.md item 27).

Separable structure
-------------------
Every feature of every basis here is a product of a function of the state and a function of
the action (rank one per feature), so

.. math:: \phi(s, a) = \phi^S(s) \odot \phi^A(a) \qquad\text{(row-wise product)},

exposed as :meth:`Basis.state_factor` and :meth:`Basis.action_factor`. :meth:`Basis.q_grid`
uses it to evaluate :math:`Q(s_i, a_j)` on all pairs of ``n`` states and ``m`` actions as
``(state_factor(S) * w) @ action_factor(Acts).T`` — an ``(n, p) @ (p, m)`` product instead of an
``n × m × p`` feature array. This is what the greedy step of policy iteration uses (thesis §6.1.2
maximizes over a grid of 201 actions).

State-only bases
----------------
:class:`Polynomial`, :class:`GaussianRBF` and :class:`Laplace` also serve as functions of the
state alone: build them with ``action_dim=0`` or fit them with ``fit(states)`` (``actions=None``).
A state-only basis is called as ``basis(states)``; passing actions to it is an error (rather than
silently ignoring them). Its :meth:`~Basis.action_factor` is a row of ones. :class:`ActionBlocks`
turns any basis into a state-only copy, so ``ActionBlocks(Laplace(M=10), n_actions=2)`` works.

Dimensions and fitting
----------------------
The split of ``z`` into ``state_dim`` and ``action_dim`` is taken from the constructor arguments
``state_dim=``/``action_dim=`` (one of them suffices when the input dimension is implied by
``bounds`` or ``centers``) or from :meth:`Basis.fit`, which also sets data-dependent defaults
(the Laplace half-widths). ``fit`` returns ``self``; fitted attributes end in ``_``. Using a basis
whose dimensions are unknown, or a :class:`Laplace` without bounds before ``fit``, raises
``ValueError``. Policy iteration should always call ``basis.fit(states, actions)`` on the batch.

Array conventions: ``states`` is ``(n, state_dim)``, continuous ``actions`` ``(n, action_dim)``;
1-D arrays are accepted as one column when that dimension is 1. Discrete actions
(:class:`ActionBlocks`) are ``(n,)`` integers in ``[0, n_actions)``. All outputs are float64.

References
----------
Thesis "Regularized Least-squares Policy Iteration", §3.4 (eq. 3.29–3.35), §6.1.1 (eq. 6.3),
§6.1.2; docs/errata.md items 16, 17, 24 and 27. A. Solin and S. Särkkä, "Hilbert space methods for
reduced-rank Gaussian process regression", Statistics and Computing 30 (2020).
"""

from cvxlspi.bases._core import BASIS_TYPES, Basis, GreedyStepUndefined, basis_from_dict, basis_to_dict, register_basis
from cvxlspi.bases.blocks import ActionBlocks
from cvxlspi.bases.fourier import Fourier
from cvxlspi.bases.laplace import Laplace
from cvxlspi.bases.polynomial import Polynomial, Quadratic, QuadraticForm
from cvxlspi.bases.rbf import GaussianRBF

__all__ = [
    "Basis",
    "Polynomial",
    "GaussianRBF",
    "Laplace",
    "Quadratic",
    "QuadraticForm",
    "ActionBlocks",
    "Fourier",
    "GreedyStepUndefined",
    "BASIS_TYPES",
    "register_basis",
    "basis_to_dict",
    "basis_from_dict",
]
