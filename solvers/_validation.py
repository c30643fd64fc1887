"""Validation of arrays and solver options at the public boundary (named errors, never a silent cast)."""

from __future__ import annotations

import math
from numbers import Integral, Real

import numpy as np

__all__ = ["as_real_array", "check_options", "check_int", "check_real"]

_REAL_KINDS = "biuf"  # bool, signed/unsigned int, float
_KIND_NAMES = {"c": "complex", "U": "string", "S": "bytes", "M": "datetime64", "m": "timedelta64", "O": "object", "V": "structured"}


def as_real_array(x, name: str, what: str) -> np.ndarray:
    """``x`` as a C-ordered float64 array copy; a TypeError naming ``name`` for anything that is not real numbers.

    Complex values (whose imaginary part a cast would drop), strings (even numeric ones),
    datetimes and object arrays are refused rather than converted.
    """
    if isinstance(x, (str, bytes)) or x is None:
        raise TypeError(f"{name} must be {what} of real numbers, got {type(x).__name__}")
    try:
        arr = np.asarray(x)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be {what} of real numbers, got {type(x).__name__}") from exc
    if arr.dtype.kind not in _REAL_KINDS:
        kind = _KIND_NAMES.get(arr.dtype.kind, str(arr.dtype))
        raise TypeError(f"{name} must be {what} of real numbers, got an array of dtype {arr.dtype} ({kind})")
    return np.array(arr, dtype=np.float64, copy=True, order="C")


def _is_real(v) -> bool:
    return isinstance(v, (Real, np.floating, np.integer)) and not isinstance(v, (bool, np.bool_))


def check_options(solver: str, options: dict, spec: dict) -> None:
    """Check ``options`` against ``spec`` (``name -> (kind, lo, hi)``); ValueError/TypeError naming the option.

    ``kind`` is ``"int"``, ``"float"`` (finite unless ``hi`` is inf) or ``"bool"``; ``lo``/``hi``
    are inclusive bounds written as ``(">", x)``/``(">=", x)``/``("<", x)``/``("<=", x)`` or None.
    Options not in ``spec`` are left to the backend.
    """
    for key, value in options.items():
        if key not in spec:
            continue
        kind, lo, hi = spec[key]
        expected = _describe(kind, lo, hi)
        if kind == "bool":
            if not isinstance(value, (bool, np.bool_)):
                raise TypeError(f"[{solver}] option {key} must be {expected}, got {type(value).__name__} {value!r}")
            continue
        if kind == "int" and not (isinstance(value, (Integral, np.integer)) and not isinstance(value, (bool, np.bool_))):
            raise TypeError(f"[{solver}] option {key} must be {expected}, got {type(value).__name__} {value!r}")
        if kind == "float" and not _is_real(value):
            raise TypeError(f"[{solver}] option {key} must be {expected}, got {type(value).__name__} {value!r}")
        v = float(value)
        ok = not math.isnan(v) and (math.isfinite(v) or (hi is None or hi[1] == math.inf))
        for bound in (lo, hi):
            if bound is not None and ok:
                op, x = bound
                ok = {">": v > x, ">=": v >= x, "<": v < x, "<=": v <= x}[op]
        if not ok:
            raise ValueError(f"[{solver}] option {key} must be {expected}, got {value!r}")


def _describe(kind: str, lo, hi) -> str:
    if kind == "bool":
        return "a bool"
    word = "an int" if kind == "int" else "a finite float"
    parts = [f"{op} {x:d}" if isinstance(x, int) else f"{op} {x:g}" for op, x in (b for b in (lo, hi) if b is not None) if x != math.inf]
    return word + (" " + " and ".join(parts) if parts else "")


def check_int(value, name: str, *, minimum: int | None = None) -> int:
    """Return ``value`` as an ``int``; reject bools, floats and values below ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, Integral):
        raise TypeError(f"{name} must be an int, got {type(value).__name__} {value!r}")
    value = int(value)
    if minimum is not None and value < minimum:
        raise ValueError(f"{name} must be an int >= {minimum}, got {value}")
    return value


def check_real(value, name: str, *, low=None, high=None, low_open: bool = False, high_open: bool = False) -> float:
    """Return ``value`` as a finite float in the interval given by ``low``/``high`` (closed unless ``*_open``).

    Bools, strings, complex numbers and non-finite values are refused: ``TypeError`` for a
    value that is not a real number, ``ValueError`` outside the interval, both naming
    ``name``, the interval and the value received.
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, Real):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__} {value!r}")
    v = float(value)
    bad = not math.isfinite(v)
    if low is not None:
        bad |= v <= low if low_open else v < low
    if high is not None:
        bad |= v >= high if high_open else v > high
    if bad:
        if low is not None and high is not None:
            where = f" in {'(' if low_open else '['}{low}, {high}{')' if high_open else ']'}"
        elif low is not None:
            where = f" {'>' if low_open else '>='} {low}"
        elif high is not None:
            where = f" {'<' if high_open else '<='} {high}"
        else:
            where = ""
        raise ValueError(f"{name} must be a finite number{where}, got {value!r}")
    return v
