"""Strict JSON for saved cvxlspi objects: floats with non-finite values as strings, bounded nesting.

JSON has no NaN or infinity; a saved model writes them as the strings ``"nan"``, ``"inf"`` and
``"-inf"`` (and ``json.dumps(..., allow_nan=False)`` refuses anything else). Reading converts
them back and names the field of any value that is not a number.
"""

from __future__ import annotations

import numbers

import numpy as np

__all__ = ["MAX_DEPTH", "json_float", "json_floats", "float_from_json", "named_float", "int_from_json",
           "floats_from_json", "check_depth"]

#: nesting depth of a saved object beyond which loading refuses it (a real model needs < 10)
MAX_DEPTH = 32


def json_float(x):
    """Finite floats as numbers; nan/inf/-inf as the strings 'nan'/'inf'/'-inf' (strict JSON)."""
    x = float(x)
    return x if np.isfinite(x) else repr(x)


def json_floats(a):
    """A float array as nested lists with non-finite entries encoded by :func:`json_float`."""
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 0:
        return json_float(a)
    return [json_floats(x) for x in a]


def float_from_json(x):
    if isinstance(x, bool) or not isinstance(x, (numbers.Real, str)):
        raise ValueError(f"expected a number or 'nan'/'inf'/'-inf', got {x!r}")
    if isinstance(x, str) and x not in ("nan", "inf", "-inf"):
        raise ValueError(f"expected a number or 'nan'/'inf'/'-inf', got {x!r}")
    return float(x)


def named_float(x, name):
    try:
        return float_from_json(x)
    except ValueError as exc:
        raise ValueError(f"{name}: {exc}") from None


def int_from_json(x, name, minimum):
    if isinstance(x, bool) or not isinstance(x, numbers.Integral) or x < minimum:
        raise ValueError(f"{name} must be an int >= {minimum}, got {x!r}")
    return int(x)


def floats_from_json(x, name):
    def conv(v):
        if isinstance(v, list):
            return [conv(u) for u in v]
        return float_from_json(v)
    if not isinstance(x, list):
        raise ValueError(f"{name} must be a list of numbers, got {type(x).__name__}")
    try:
        out = np.asarray(conv(x), dtype=np.float64)
    except ValueError as exc:
        raise ValueError(f"{name}: {exc}") from None
    return out


def check_depth(obj, limit: int = MAX_DEPTH) -> None:
    """Refuse containers nested deeper than ``limit`` (walked without recursion)."""
    stack = [(obj, 0)]
    while stack:
        x, depth = stack.pop()
        if isinstance(x, (dict, list)):
            if depth >= limit:
                raise ValueError(f"the saved object is nested deeper than {limit} levels; it is not a cvxlspi file")
            stack.extend((v, depth + 1) for v in (x.values() if isinstance(x, dict) else x))
