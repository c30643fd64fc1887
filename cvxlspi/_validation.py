"""Small, generic input-validation helpers shared inside :mod:`cvxlspi`.

Every helper raises ``TypeError`` for a wrong type and ``ValueError`` for a bad value,
with a message that names the argument, what was expected and what was received, e.g.
``ValueError("states must have 2 columns (state_dim), got shape (10, 3)")``.
"""

from __future__ import annotations

import numbers

import numpy as np

__all__ = [
    "as_array",
    "check_rows",
    "check_flags",
    "check_choice",
    "check_gamma",
    "check_real",
    "check_int",
    "check_positive_float",
    "check_matrix",
    "check_vector",
    "check_finite",
]


def _shape(x) -> str:
    return str(tuple(np.shape(x)))


def check_int(value, name: str, *, minimum: int | None = None) -> int:
    """Return ``value`` as an ``int``; reject bools, floats and values below ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an int, got {type(value).__name__} {value!r}")
    value = int(value)
    if minimum is not None and value < minimum:
        raise ValueError(f"{name} must be an int >= {minimum}, got {value}")
    return value


def check_choice(value, name: str, choices) -> str:
    """Return ``value`` if it is one of the strings ``choices``; ``TypeError``/``ValueError`` otherwise."""
    if not isinstance(value, str):
        raise TypeError(f"{name} must be a string, one of {list(choices)}, got {type(value).__name__} {value!r}")
    if value not in choices:
        raise ValueError(f"{name} must be one of {list(choices)}, got {value!r}")
    return value


def check_real(value, name: str, *, low=None, high=None, low_open: bool = False, high_open: bool = False) -> float:
    """Return ``value`` as a finite float in the interval given by ``low``/``high`` (closed unless ``*_open``).

    Bools, strings, complex numbers and non-finite values are refused.
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__} {value!r}")
    v = float(value)
    bad = not np.isfinite(v)
    if low is not None:
        bad |= v <= low if low_open else v < low
    if high is not None:
        bad |= v >= high if high_open else v > high
    if bad:
        lo = "-inf" if low is None else low
        hi = "inf" if high is None else high
        brackets = ("(" if low_open or low is None else "[", ")" if high_open or high is None else "]")
        raise ValueError(f"{name} must be a finite number in {brackets[0]}{lo}, {hi}{brackets[1]}, got {value!r}")
    return v


def check_gamma(gamma) -> float:
    """Return the discount ``gamma`` as a float in [0, 1); ``TypeError``/``ValueError`` otherwise.

    Parameters
    ----------
    gamma : float
        The discount factor (a real number, not a bool).

    Returns
    -------
    float
        ``gamma``.

    Raises
    ------
    TypeError
        Not a real number.
    ValueError
        Outside ``[0, 1)`` (or NaN).
    """
    if isinstance(gamma, (bool, np.bool_)) or not isinstance(gamma, numbers.Real):
        raise TypeError(f"gamma must be a real number in [0, 1), got {type(gamma).__name__} {gamma!r}")
    gamma = float(gamma)
    if not 0.0 <= gamma < 1.0:
        raise ValueError(f"gamma must be in [0, 1), got {gamma!r}")
    return gamma


def check_finite(x: np.ndarray, name: str) -> np.ndarray:
    """Raise ``ValueError`` if ``x`` holds NaN or infinite entries (says where and which)."""
    if x.size and not np.all(np.isfinite(x)):
        bad = np.argwhere(~np.isfinite(x))[0]
        where = tuple(int(i) for i in bad)
        raise ValueError(
            f"{name} must be finite, got {float(x[tuple(bad)])!r} at index {where if len(where) > 1 else where[0]}"
        )
    return x


def _as_float_array(x, name: str) -> np.ndarray:
    if x is None:
        raise TypeError(f"{name} must be an array of numbers, got None")
    try:
        arr = np.asarray(x)
    except Exception as exc:  # ragged lists and the like
        raise TypeError(f"{name} must be an array of numbers, got {type(x).__name__}: {exc}") from None
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.number) or arr.dtype == bool):
        raise TypeError(f"{name} must be an array of real numbers, got dtype {arr.dtype}")
    if np.issubdtype(arr.dtype, np.complexfloating):
        raise TypeError(f"{name} must be real, got dtype {arr.dtype}")
    return arr.astype(np.float64, copy=False)


def check_vector(x, name: str, *, length: int | None = None, finite: bool = True) -> np.ndarray:
    """Return ``x`` as a 1-D float64 array (a scalar becomes length 1 only if ``length`` allows it).

    ``length`` fixes the expected length; a scalar is broadcast to ``length``.
    """
    arr = _as_float_array(x, name)
    if arr.ndim == 0:
        arr = np.full(1 if length is None else length, float(arr))
    if arr.ndim != 1:
        raise ValueError(f"{name} must be a 1-D array, got shape {_shape(arr)}")
    if length is not None and arr.shape[0] != length:
        raise ValueError(f"{name} must have length {length}, got length {arr.shape[0]}")
    if finite:
        check_finite(arr, name)
    return arr


def check_positive_float(x, name: str, *, length: int | None = None) -> np.ndarray:
    """Return ``x`` as a 1-D array of strictly positive finite floats (scalar broadcast to ``length``)."""
    arr = check_vector(x, name, length=length)
    if np.any(arr <= 0):
        bad = arr[arr <= 0][0]
        raise ValueError(f"{name} must be > 0, got {float(bad)!r}")
    return arr


def check_matrix(
    x,
    name: str,
    *,
    n_cols: int | None = None,
    n_rows: int | None = None,
    cols_label: str = "",
    finite: bool = True,
    allow_empty: bool = True,
) -> np.ndarray:
    """Return ``x`` as a 2-D float64 array of shape ``(n, n_cols)``.

    A 1-D array of length ``n`` is accepted as ``(n, 1)`` when ``n_cols`` is 1 or unknown
    (``None``), following the convention that 1-D states/actions of dimension 1 are reshaped.
    ``cols_label`` names what the column count stands for in error messages (e.g. ``"state_dim"``).
    """
    arr = _as_float_array(x, name)
    label = f" ({cols_label})" if cols_label else ""
    if arr.ndim == 0:
        raise ValueError(f"{name} must be a 2-D array of shape (n, {n_cols if n_cols is not None else 'd'}), got a scalar")
    if arr.ndim == 1:
        if n_cols is None or n_cols == 1:
            arr = arr[:, None]
        else:
            raise ValueError(
                f"{name} must have shape (n, {n_cols}){label}, got shape {_shape(arr)}; "
                "1-D input is only accepted when the dimension is 1"
            )
    if arr.ndim != 2:
        raise ValueError(f"{name} must be a 2-D array, got shape {_shape(arr)}")
    if n_cols is not None and arr.shape[1] != n_cols:
        raise ValueError(f"{name} must have {n_cols} columns{label}, got shape {_shape(arr)}")
    if n_rows is not None and arr.shape[0] != n_rows:
        raise ValueError(f"{name} must have {n_rows} rows, got shape {_shape(arr)}")
    if not allow_empty and arr.shape[0] == 0:
        raise ValueError(f"{name} must have at least one row, got shape {_shape(arr)}")
    if finite:
        check_finite(arr, name)
    return arr


def as_array(x, name: str) -> np.ndarray:
    """``np.asarray`` with a named error for ragged nested sequences and the like."""
    if isinstance(x, (str, bytes)) or x is None:
        raise TypeError(f"{name} must be an array, got {type(x).__name__}")
    try:
        return np.asarray(x)
    except (ValueError, TypeError) as exc:  # "setting an array element with a sequence"
        raise TypeError(
            f"{name} must be a rectangular array (all rows of the same length), got a ragged "
            f"{type(x).__name__}"
        ) from exc


def check_rows(x, name: str, n: int | None = None, dim: int | None = None) -> np.ndarray:
    """``(n, dim)`` finite float64 rows of a batch (1-D means one column); real dtypes only."""
    arr = as_array(x, name)
    if arr.dtype == object or not (
        np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)
    ):
        raise TypeError(f"{name} must be a real-valued array, got dtype {arr.dtype}")
    arr = arr.astype(np.float64)
    if arr.ndim == 1:
        arr = arr.reshape(-1, 1)
    if arr.ndim != 2:
        raise ValueError(f"{name} must have shape (n, dim) or (n,), got shape {np.shape(x)}")
    if n is not None and arr.shape[0] != n:
        raise ValueError(f"{name} must have {n} rows (len(states)), got shape {arr.shape}")
    if dim is not None and arr.shape[1] != dim:
        raise ValueError(f"{name} must have shape ({arr.shape[0]}, {dim}), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.argwhere(~np.isfinite(arr))[0, 0])
        raise ValueError(f"{name} must be finite, got a non-finite value in row {bad}")
    return arr


def check_flags(x, name: str, n: int) -> np.ndarray:
    """A boolean ``(n,)`` flag array (bools, or integers 0/1); anything else is a ``TypeError``."""
    arr = as_array(x, name)
    if arr.ndim == 2 and arr.shape[1] == 1:
        arr = arr[:, 0]
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got shape {np.shape(x)}")
    if arr.dtype == np.bool_:
        return arr.copy()
    if np.issubdtype(arr.dtype, np.integer) and np.all((arr == 0) | (arr == 1)):
        return arr.astype(bool)
    raise TypeError(f"{name} must be a boolean array, got dtype {arr.dtype}")


def check_max_steps(max_episode_steps) -> int | None:
    """``max_episode_steps`` of an environment: an int >= 1, or None for no limit."""
    if max_episode_steps is None:
        return None
    if isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, numbers.Integral):
        raise TypeError(
            f"max_episode_steps must be an int or None, got {type(max_episode_steps).__name__}"
        )
    if max_episode_steps < 1:
        raise ValueError(f"max_episode_steps must be >= 1 or None, got {max_episode_steps}")
    return int(max_episode_steps)
