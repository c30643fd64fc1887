"""Declared schemas for saved records: a dataclass per record, each field's JSON form in its metadata.

A field declared with :func:`json_field` carries a converter, ``convert(value, name)``, which
returns the Python value of a JSON value or raises ``ValueError`` naming ``name``.
:func:`parse` reads a dict against such a dataclass: it refuses a non-dict, unknown or missing
keys, converts every present field and builds the record, whose ``__post_init__`` may check
what ties fields together. The converters here are the only type checks of a loaded file.

>>> from dataclasses import dataclass
>>> @dataclass(frozen=True)
... class Step:
...     k: int = json_field(integer(1))
...     note: str | None = json_field(text(), default=None, nullable=True)
>>> parse(Step, {"k": 2}, "step")
Step(k=2, note=None)
>>> parse(Step, {"k": 0}, "step")
Traceback (most recent call last):
...
ValueError: step.k must be an int >= 1, got 0
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np

from cvxlspi._json import floats_from_json, int_from_json, named_float

__all__ = ["json_field", "parse", "integer", "boolean", "number", "numbers", "text", "list_of", "record", "raw"]

Convert = Callable[[object, str], object]


def json_field(convert: Convert, *, default=dataclasses.MISSING, nullable: bool = False):
    """A dataclass field read by ``convert``; with a ``default`` it may be absent, ``nullable`` it may be null."""
    return dataclasses.field(default=default, metadata={"json": convert, "nullable": nullable})


def parse(cls, d, name: str):
    """Build the record ``cls`` from the JSON dict ``d``; ``name`` prefixes every error.

    Parameters
    ----------
    cls : type
        A dataclass whose fields are declared with :func:`json_field`.
    d : object
        The parsed JSON.
    name : str
        Where ``d`` sits in the file, e.g. ``"fitted.history_[0]"``.

    Returns
    -------
    cls
        The record.

    Raises
    ------
    ValueError
        ``d`` is not a dict, has unknown or missing keys, a field does not convert, or the
        record's own ``__post_init__`` check fails; the message names the field.
    """
    if not isinstance(d, dict):
        raise ValueError(f"{name} must be a dict, got {type(d).__name__} {d!r:.40}")
    fields = [f for f in dataclasses.fields(cls) if "json" in f.metadata]
    names = [f.name for f in fields]
    unknown = sorted(set(d) - set(names))
    if unknown:
        raise ValueError(f"{name} has unknown key(s) {unknown}; its keys are {names}")
    missing = [f.name for f in fields if f.name not in d and f.default is dataclasses.MISSING]
    if missing:
        raise ValueError(f"{name} lacks the key(s) {missing}")
    out = {}
    for f in fields:
        if f.name not in d:
            continue
        v = d[f.name]
        out[f.name] = None if v is None and f.metadata["nullable"] else f.metadata["json"](v, f"{name}.{f.name}")
    try:
        return cls(**out)
    except ValueError as exc:
        raise ValueError(f"{name}: {exc}") from None


# ---------------------------------------------------------------------------- converters
def integer(minimum: int) -> Convert:
    """An int ``>= minimum`` (a bool is not an int here)."""
    return lambda v, name: int_from_json(v, name, minimum)


def boolean(v, name: str) -> bool:
    """``true`` or ``false``."""
    if not isinstance(v, bool):
        raise ValueError(f"{name} must be true or false, got {v!r:.40}")
    return v


def number(low: float = -np.inf, high: float = np.inf) -> Convert:
    """A float (``"nan"``/``"inf"``/``"-inf"`` as strings); a bounded one in ``[low, high]``, not nan."""
    def convert(v, name):
        x = named_float(v, name)
        if (low > -np.inf or high < np.inf) and not low <= x <= high:
            raise ValueError(f"{name} must be a number in [{low:g}, {high:g}], got {v!r}")
        return x
    return convert


def numbers(ndim: int | None = None) -> Convert:
    """A (nested) list of floats as an ndarray, of ``ndim`` dimensions when given."""
    def convert(v, name):
        a = floats_from_json(v, name)
        if ndim is not None and a.ndim != ndim:
            raise ValueError(f"{name} must be a {'flat ' if ndim == 1 else ''}list of numbers with {ndim} "
                             f"dimension(s), got shape {a.shape}")
        return a
    return convert


def text(choices: Sequence[str] | None = None) -> Convert:
    """A string, one of ``choices`` when given."""
    def convert(v, name):
        if not isinstance(v, str):
            raise ValueError(f"{name} must be a string, got {v!r:.40}")
        if choices is not None and v not in choices:
            raise ValueError(f"{name} must be one of {list(choices)}, got {v!r:.40}")
        return v
    return convert


def list_of(item: Convert) -> Convert:
    """A list, every entry read by ``item`` (named ``name[i]``)."""
    def convert(v, name):
        if not isinstance(v, list):
            raise ValueError(f"{name} must be a list, got {type(v).__name__}")
        return [item(x, f"{name}[{i}]") for i, x in enumerate(v)]
    return convert


def record(cls) -> Convert:
    """A nested record, read by :func:`parse`."""
    return lambda v, name: parse(cls, v, name)


def raw(kind: type) -> Convert:
    """A JSON value of the Python type ``kind`` (e.g. ``dict``), kept as it is for a reader of its own."""
    def convert(v, name):
        if not isinstance(v, kind):
            raise ValueError(f"{name} must be a {kind.__name__}, got {type(v).__name__}")
        return v
    return convert
