"""Shape and value checks of the LQR's matrices, covariances and state/action rows.

Used by :class:`cvxlspi.LQR` and :mod:`cvxlspi.envs.lqr_env`; every error names the
argument, the expected shape or property and the received one.
"""

from __future__ import annotations

import numpy as np

#: relative tolerance of the symmetry check of Q, R and covariances
SYM_RTOL = 1e-10


def as_cov(value, n: int, name: str, default: np.ndarray, what: str) -> np.ndarray:
    """A symmetric PSD ``(n, n)`` covariance, or ``default`` when ``value`` is None.

    ``what`` names what fixes ``n`` in the shape error (e.g. ``"A.shape = (3, 3)"``).
    """
    if value is None:
        return default
    S = as_matrix(value, name)
    if S.shape != (n, n):
        raise ValueError(f"{name} must have shape {(n, n)} to match {what}, got {name}.shape = {S.shape}")
    return check_sym(S, name, definite=False)


def state_action_rows(states, actions, state_dim: int, action_dim: int) -> tuple[np.ndarray, np.ndarray]:
    """Validated ``(N, state_dim)`` states and ``(N, action_dim)`` actions with the same N."""
    S = as_rows(states, state_dim, "states")
    U = as_rows(actions, action_dim, "actions")
    if S.shape[0] != U.shape[0]:
        raise ValueError(
            f"states and actions must have the same number of rows, got {S.shape[0]} and {U.shape[0]}"
        )
    return S, U


def as_rows(x, dim: int, name: str) -> np.ndarray:
    """(N, dim) finite float64 rows; scalars and 1-D inputs are promoted as documented."""
    if isinstance(x, (str, bytes)) or x is None:
        raise TypeError(f"{name} must be an array of real numbers, got {type(x).__name__}")
    try:
        X = np.asarray(x)
    except (TypeError, ValueError) as exc:  # ragged lists
        raise TypeError(f"{name} must be an array of real numbers, got {x!r}") from exc
    # complex values would lose their imaginary part, strings and dates would be parsed
    if X.dtype == object or not (np.issubdtype(X.dtype, np.floating) or np.issubdtype(X.dtype, np.integer)
                                 or X.dtype == np.bool_):
        raise TypeError(f"{name} must be an array of real numbers, got dtype {X.dtype}")
    X = X.astype(np.float64, copy=False)
    if X.ndim == 0 and dim == 1:
        X = X.reshape(1, 1)
    elif X.ndim == 1:
        X = X.reshape(-1, 1) if dim == 1 else X.reshape(1, -1)
    if X.ndim != 2 or X.shape[1] != dim:
        raise ValueError(f"{name} must have shape (N, {dim}), got {np.shape(x)}")
    if not np.all(np.isfinite(X)):
        row = int(np.argwhere(~np.isfinite(X))[0, 0])
        raise ValueError(f"{name} must be finite, got a non-finite value in row {row}")
    return X


def as_matrix(x, name: str, shape: tuple[int, int] | None = None) -> np.ndarray:
    """Convert to a finite float64 2-D array; scalars and vectors are promoted."""
    if isinstance(x, (str, bytes)) or x is None:
        raise TypeError(f"{name} must be an array of real numbers, got {type(x).__name__}")
    try:
        arr = np.asarray(x)
    except Exception as exc:  # ragged lists etc.
        raise TypeError(f"{name} must be an array of real numbers, got {x!r}") from exc
    if arr.dtype == object or not (
        np.issubdtype(arr.dtype, np.floating)
        or np.issubdtype(arr.dtype, np.integer)
        or np.issubdtype(arr.dtype, np.bool_)
    ):
        raise TypeError(f"{name} must be an array of real numbers, got dtype {arr.dtype}")
    arr = arr.astype(np.float64)
    if arr.ndim == 0:
        arr = arr.reshape(1, 1)
    elif arr.ndim == 1 and shape is not None:
        if shape[0] == 1 and arr.shape[0] == shape[1]:
            arr = arr.reshape(1, -1)
        elif shape[1] == 1 and arr.shape[0] == shape[0]:
            arr = arr.reshape(-1, 1)
    if arr.ndim != 2:
        expected = f"{shape}" if shape is not None else "a 2-D array"
        raise ValueError(f"{name} must have shape {expected}, got shape {np.shape(x)}")
    if shape is not None and arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got non-finite entries")
    return arr


def check_sym(X: np.ndarray, name: str, definite: bool) -> np.ndarray:
    scale = max(1.0, float(np.max(np.abs(X))))
    asym = float(np.max(np.abs(X - X.T)))
    if asym > SYM_RTOL * scale:
        raise ValueError(
            f"{name} must be symmetric, got max |{name} - {name}.T| = {asym:.3g}"
        )
    X = (X + X.T) / 2
    lam_min = float(np.linalg.eigvalsh(X).min())
    if definite and lam_min <= 0:
        raise ValueError(
            f"{name} must be positive definite, got minimum eigenvalue {lam_min:.6g}"
        )
    if not definite and lam_min < -SYM_RTOL * scale:
        raise ValueError(
            f"{name} must be positive semidefinite, got minimum eigenvalue {lam_min:.6g}"
        )
    return X
