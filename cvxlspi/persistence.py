"""Saving and loading :class:`cvxlspi.LSPI` models as strict JSON (never pickle).

A saved model is ``{"format": "cvxlspi.LSPI", "version": 1, "params": {...}, "fitted": {...}}``:
the constructor parameters (the basis as its description, a callable ``policy0`` or a Solver
instance by ``repr``/name, a callback and a scheduler as None) and, for a fitted model, the fitted basis,
the weights, the history and the λ search. Non-finite floats are the strings ``"nan"``,
``"inf"`` and ``"-inf"`` (:mod:`cvxlspi._json`).

Loading reads the fitted state against declared records, :class:`SavedFit`,
:class:`SavedSearch` and :class:`~cvxlspi.loop.IterationRecord` (:mod:`cvxlspi._schema`), and
the parameters through the estimator's own validation; an error names the field that is wrong.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from cvxlspi import model_selection as _ms
from cvxlspi._json import MAX_DEPTH, check_depth, floats_from_json, json_float, json_floats
from cvxlspi._schema import boolean, integer, json_field, list_of, number, numbers, parse, raw, record, text
from cvxlspi.bases import basis_from_dict, basis_to_dict
from cvxlspi.greedy import _is_quadratic
from cvxlspi.loop import IterationRecord
from cvxlspi.vocabulary import STOP_REASONS

__all__ = ["FORMAT", "FORMAT_VERSION", "MAX_DEPTH", "SavedFit", "SavedSearch", "model_to_dict", "model_from_dict",
           "read_json"]

#: the ``format`` key of a saved model
FORMAT = "cvxlspi.LSPI"
#: format version written by :func:`model_to_dict`
FORMAT_VERSION = 1
#: the value of a field absent from an older file
ABSENT = type("Absent", (), {"__repr__": lambda self: "ABSENT"})()


def read_json(path, what: str = "saved cvxlspi.LSPI model"):
    """Parse the JSON file ``path``; a named ``ValueError`` for a directory, bad text or deep nesting.

    Parameters
    ----------
    path : str or Path
        The file.
    what : str
        What the file should be, for the messages.

    Returns
    -------
    object
        The parsed JSON.
    """
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except IsADirectoryError:
        raise ValueError(f"{what} must be a file, got the directory {str(path)!r}") from None
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError, ValueError) as exc:
        raise ValueError(f"{path} is not a {what} (not JSON: {str(exc)[:200]})") from None


def _search_to_json(search):
    if search is None:
        return None
    return {"lam": json_float(search.lam), "lams": json_floats(search.lams), "scores": json_floats(search.scores),
            "std_errors": json_floats(search.std_errors), "n_iter": [int(k) for k in search.n_iter]}


@dataclass(frozen=True)
class SavedSearch:
    """The saved form of a :class:`~cvxlspi.model_selection.LambdaSearch` (``fitted.lam_search_``)."""

    lam: float = json_field(number())
    lams: np.ndarray = json_field(numbers(ndim=1))
    scores: np.ndarray = json_field(numbers(ndim=1))
    std_errors: np.ndarray = json_field(numbers(ndim=1))
    n_iter: list = json_field(list_of(integer(0)))

    def __post_init__(self):
        shapes = (self.lams.shape, self.scores.shape, self.std_errors.shape, (len(self.n_iter),))
        if len(set(shapes)) != 1:
            raise ValueError(f"lams, scores, std_errors and n_iter must have one length, got shapes {shapes}")
        if self.lam not in self.lams:
            raise ValueError(f"lam={self.lam!r} is not on the saved grid {self.lams.tolist()}")

    def to_search(self) -> _ms.LambdaSearch:
        """The :class:`~cvxlspi.model_selection.LambdaSearch` it saves."""
        return _ms.LambdaSearch(lam=self.lam, lams=self.lams, scores=self.scores, std_errors=self.std_errors,
                                n_iter=np.asarray(self.n_iter, dtype=np.int64))


@dataclass(frozen=True)
class SavedFit:
    """The saved fitted state of a model (``fitted``); the basis is read by :func:`~cvxlspi.bases.basis_from_dict`.

    ``actions_`` is absent in files written before the greedy grid came from the data's action
    range, ``lam_search_`` in files written before ``lam="auto"``.
    """

    basis_: dict = json_field(raw(dict))
    weights_: np.ndarray = json_field(numbers(ndim=1))
    n_iter_: int = json_field(integer(0))
    converged_: bool = json_field(boolean)
    cycle_detected_: bool = json_field(boolean)
    history_: list = json_field(list_of(record(IterationRecord)))
    stop_reason_: str | None = json_field(text(STOP_REASONS), default=None, nullable=True)
    gain_: np.ndarray | None = json_field(numbers(), default=None, nullable=True)
    actions_: object = json_field(numbers(), default=ABSENT, nullable=True)
    lam_search_: SavedSearch | None = json_field(record(SavedSearch), default=None, nullable=True)

    def __post_init__(self):
        history, reason = self.history_, self.stop_reason_
        if not history:
            raise ValueError("history_ must hold at least one record (a fit runs >= 1 iteration)")
        for i, rec in enumerate(history, 1):
            if rec.iteration != i:
                raise ValueError(f"history_[{i - 1}].iteration must be {i} (records in order), got {rec.iteration}")
        if self.n_iter_ != len(history):
            raise ValueError(f"n_iter_ must equal the number of history records ({len(history)}), "
                             f"got {self.n_iter_}")
        if reason is not None and history[-1].stop_reason not in (None, reason):
            raise ValueError(f"stop_reason_={reason!r} does not match the last history record's "
                             f"stop_reason={history[-1].stop_reason!r}")
        if self.converged_ and reason not in (None, "policy-stable", "weights-stable"):
            raise ValueError(f"converged_ is true but stop_reason_={reason!r} "
                             "(converged needs 'policy-stable' or 'weights-stable')")
        if reason == "cycle" and not self.cycle_detected_:
            raise ValueError("stop_reason_='cycle' but cycle_detected_ is false")
        if not np.all(np.isfinite(self.weights_)) and reason != "solver-failure":
            raise ValueError("weights_ must be finite (only a fit stopped by a solver failure saves non-finite "
                             f"weights), got {np.count_nonzero(~np.isfinite(self.weights_))} non-finite")
        if isinstance(self.actions_, np.ndarray) and not np.all(np.isfinite(self.actions_)):
            raise ValueError("actions_ must be finite numbers")

    def check_features(self, n_features: int) -> None:
        """The weights and every record's weights have the saved basis's ``n_features``."""
        if self.weights_.shape != (n_features,):
            raise ValueError(f"fitted.weights_ must have length n_features={n_features} of the saved basis, "
                             f"got shape {self.weights_.shape}")
        for i, rec in enumerate(self.history_):
            if rec.weights.shape != (n_features,):
                raise ValueError(f"fitted.history_[{i}].weights must have length n_features={n_features}, "
                                 f"got shape {rec.weights.shape}")


def _basis_from_saved(d, where: str):
    if not isinstance(d, dict):
        raise ValueError(f"saved model: {where} must be a dict describing a basis, got {type(d).__name__}")
    try:
        return basis_from_dict(d)
    except ValueError as exc:
        raise ValueError(f"saved model: {where} {str(exc).replace('basis description ', '', 1)}") from None


def _param_to_json(k, v):
    if k == "basis":
        return basis_to_dict(v)
    if k == "lam" and hasattr(v, "to_param"):  # a λ selector: the value it stands for
        v = v.to_param()
    if (k == "actions" and not isinstance(v, str)) or (k == "lam" and np.ndim(v) == 1):  # arrays as lists
        return None if v is None else np.asarray(v).tolist()
    if k == "policy0":
        return v if (v is None or isinstance(v, str)) else {"repr": repr(v)}
    if k == "solver":
        return v if isinstance(v, str) else getattr(v, "name", repr(v))
    if k in ("callback", "scheduler"):  # code and a cluster connection are not saved
        return None
    return v


def model_to_dict(model) -> dict:
    """JSON-able description of an :class:`~cvxlspi.LSPI`: parameters and, if fitted, the fitted state.

    Parameters
    ----------
    model : LSPI
        The model.

    Returns
    -------
    dict
        ``format``, ``version``, ``params`` and, for a fitted model, ``fitted``.
    """
    out = {"format": FORMAT, "version": FORMAT_VERSION,
           "params": {k: _param_to_json(k, v) for k, v in model.get_params().items()}}
    if hasattr(model, "weights_"):
        out["fitted"] = {
            "basis_": basis_to_dict(model.basis_),
            "weights_": json_floats(model.weights_),
            "actions_": None if model.actions_ is None else np.asarray(model.actions_).tolist(),  # finite
            "n_iter_": model.n_iter_,
            "converged_": model.converged_,
            "cycle_detected_": model.cycle_detected_,
            "stop_reason_": getattr(model, "stop_reason_", None),
            "gain_": None if model.gain_ is None else json_floats(model.gain_),
            "history_": [r.to_dict() for r in model.history_],
            "lam_search_": _search_to_json(getattr(model, "lam_search_", None)),
        }
    return out


def model_from_dict(estimator_class, d: dict):
    """Rebuild an :class:`~cvxlspi.LSPI` (``estimator_class``) from :func:`model_to_dict`, validating every field.

    Parameters
    ----------
    estimator_class : type
        :class:`~cvxlspi.LSPI` or a subclass.
    d : dict
        The parsed JSON.

    Returns
    -------
    LSPI
        The model, fitted when ``d`` holds a fitted state.

    Raises
    ------
    ValueError
        Not a saved model, an unknown format version, containers nested deeper than
        :data:`~cvxlspi._json.MAX_DEPTH`, a malformed basis, weights or history.
    TypeError, ValueError
        A parameter of the wrong type or value, named as ``saved model: ...``.
    """
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise ValueError(f"not a saved cvxlspi.LSPI model (missing format={FORMAT!r})")
    check_depth(d)
    version = d.get("version")
    if isinstance(version, bool) or version != FORMAT_VERSION:
        raise ValueError(f"saved model: unsupported format version {version!r}; this cvxlspi reads version "
                         f"{FORMAT_VERSION}")
    raw = d.get("params")
    if not isinstance(raw, dict):
        raise ValueError(f"saved model: 'params' must be a dict, got {type(raw).__name__}")
    valid = estimator_class._param_names()
    unknown = sorted(set(raw) - set(valid))
    if unknown:
        raise ValueError(f"saved model: unknown parameter(s) {unknown}; valid parameters: {valid}")
    if "basis" not in raw:
        raise ValueError("saved model: params lacks the required key 'basis'")
    params = dict(raw)
    params["basis"] = _basis_from_saved(params["basis"], "params.basis")
    if isinstance(params.get("policy0"), dict):
        params["policy0"] = None
    actions = params.get("actions")
    if actions is not None and not isinstance(actions, str):
        if not isinstance(actions, list):
            raise ValueError(f"saved model: params.actions must be a list, got {type(actions).__name__}")
        try:
            floats_from_json(actions, "params.actions")  # numbers, not ragged
            params["actions"] = np.asarray(actions)
        except ValueError as exc:
            raise ValueError(f"saved model: {exc}") from None
    model = estimator_class(**params)
    try:
        model._validate(resolve_solver=False)
    except (TypeError, ValueError) as exc:
        raise type(exc)(f"saved model: {exc}") from None
    if "fitted" in d and d["fitted"] is not None:
        _load_fitted(model, d["fitted"])
    return model


def _load_fitted(model, f) -> None:
    if not isinstance(f, dict):
        raise ValueError(f"saved model: 'fitted' must be a dict or null, got {type(f).__name__} {f!r:.40}")
    try:
        fit = parse(SavedFit, f, "fitted")
    except ValueError as exc:
        raise ValueError(f"saved model: {exc}") from None
    basis_ = _basis_from_saved(fit.basis_, "fitted.basis_")
    if type(basis_) is not type(model.basis):
        raise ValueError(f"saved model: fitted.basis_ is a {type(basis_).__name__}, but params.basis is a "
                         f"{type(model.basis).__name__}")
    try:
        fit.check_features(basis_.n_features)
    except ValueError as exc:
        raise ValueError(f"saved model: {exc}") from None
    actions_ = fit.actions_
    if actions_ is ABSENT:
        actions_ = model.actions
        closed = model.greedy == "closed-form" or (model.greedy == "auto" and _is_quadratic(basis_))
        if actions_ is None and not basis_.discrete and not closed:
            actions_ = "thesis"  # the default grid then
    elif actions_ is not None and basis_.discrete:
        if actions_.ndim != 1 or np.any(actions_ != np.round(actions_)):
            raise ValueError(f"saved model: fitted.actions_ must be a list of action indices, got {f['actions_']!r:.80}")
        actions_ = actions_.astype(np.int64)
    model.basis_ = basis_
    model.n_features_ = basis_.n_features
    model.history_ = fit.history_
    model.solutions_ = []
    model.cycle_detected_ = fit.cycle_detected_
    model.stop_reason_ = fit.stop_reason_
    model.lam_search_ = None if fit.lam_search_ is None else fit.lam_search_.to_search()
    model._finish(fit.weights_, fit.n_iter_, fit.converged_, actions_)
