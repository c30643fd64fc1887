"""Small, generic input-validation helpers shared inside :mod:`cvxlspi`.

Every helper raises ``TypeError`` for a wrong type and ``ValueError`` for a bad value,
with a message that names the argument, what was expected and what was received, e.g.
``ValueError("states must have 2 columns (state_dim), got shape (10, 3)")``.
"""

from __future__ import annotations

import numbers
import os

import numpy as np

from solvers._validation import check_int, check_real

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
    "check_fit_size",
    "check_seed",
    "check_action_indices",
    "memory_bytes",
]


def _shape(x) -> str:
    return str(tuple(np.shape(x)))


def check_choice(value, name: str, choices) -> str:
    """Return ``value`` if it is one of the strings ``choices``; ``TypeError``/``ValueError`` otherwise."""
    if not isinstance(value, str):
        raise TypeError(f"{name} must be a string, one of {list(choices)}, got {type(value).__name__} {value!r}")
    if value not in choices:
        raise ValueError(f"{name} must be one of {list(choices)}, got {value!r}")
    return value


def check_seed(seed, name: str = "seed"):
    """Return ``seed`` if it is None or an int >= 0 (what numpy's generators take); named errors otherwise."""
    return None if seed is None else check_int(seed, name, minimum=0)


def check_action_indices(x, name: str, n_actions: int, n: int | None = None) -> np.ndarray:
    """Discrete actions as int64 indices in ``[0, n_actions)``, shape ``(n,)`` (a column ``(n, 1)`` too).

    Integer-valued floats are accepted; NaN, fractions, other dtypes, another length and
    indices out of range are named errors.
    """
    try:
        a = np.asarray(x)
    except Exception as exc:
        raise TypeError(f"{name} must be an integer array, got {type(x).__name__}: {exc}") from None
    if a.ndim == 2 and a.shape[1] == 1:
        a = a[:, 0]
    if a.ndim != 1:
        raise ValueError(f"{name} must have shape (n,) (discrete action indices), got shape {a.shape}")
    if n is not None and a.shape[0] != n:
        raise ValueError(f"{name} must have {n} entries (one per state), got shape {a.shape}")
    if np.issubdtype(a.dtype, np.floating):
        bad = ~np.isfinite(a) | (a != np.round(a))
        if bad.any():
            raise ValueError(f"{name} must be integer action indices, got {float(a[bad][0])!r}")
    elif not (np.issubdtype(a.dtype, np.integer) or a.dtype == np.bool_):
        raise TypeError(f"{name} must be an integer array, got dtype {a.dtype}")
    bad = (a < 0) | (a >= n_actions)
    if bad.any():
        raise ValueError(f"{name} must be in [0, {n_actions}) (n_actions={n_actions}), got {a[bad][0].item()!r}")
    return a.astype(np.int64, copy=False)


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
    if isinstance(x, np.ma.MaskedArray):  # np.asarray would drop the mask and use the masked values
        raise TypeError(f"{name} must not be a masked array (its mask would be dropped): fill it explicitly, "
                        f"{name}.filled(value), or leave the masked rows out")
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
    if arr.shape[1] == 0:
        raise ValueError(f"{name} must have at least one column, got shape {arr.shape}")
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


def memory_bytes() -> int | None:
    """The machine's physical memory in bytes (None where the system does not say)."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (AttributeError, OSError, ValueError):  # pragma: no cover - not POSIX
        return None


def check_fit_size(n_samples: int, n_features: int, what: str) -> None:
    """Refuse a fit whose arrays cannot fit in memory, before building any of them.

    The estimate counts 8 bytes per float for the feature matrices Φ and Φ' and one more
    n × p array (the evaluation problem), plus two p × p arrays (Gram and a copy):
    ``8 (3 n p + 2 p²)``. It must stay below half of the machine's memory.
    """
    need = 8.0 * (3.0 * n_samples * n_features + 2.0 * float(n_features) ** 2)
    total = memory_bytes()
    if total is not None and need > total / 2:
        raise ValueError(
            f"{what} gives {n_features} features for about {n_samples} samples: the fit needs about "
            f"{need / 2**30:.3g} GiB (8·(3np + 2p²) bytes), more than half of this machine's "
            f"{total / 2**30:.3g} GiB; choose a smaller basis"
        )
