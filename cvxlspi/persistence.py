"""Saving and loading :class:`cvxlspi.LSPI` models as strict JSON (never pickle).

A saved model is ``{"format": "cvxlspi.LSPI", "version": 1, "params": {...}, "fitted": {...}}``:
the constructor parameters (the basis as its description, a callable ``policy0`` or a Solver
instance by ``repr``/name, a callback and a scheduler as None) and, for a fitted model, the fitted basis,
the weights, the history and the λ search. Non-finite floats are the strings ``"nan"``,
``"inf"`` and ``"-inf"`` (:mod:`cvxlspi._json`). Loading validates every field and names the
one that is wrong.
"""

from __future__ import annotations

import json

import numpy as np

from cvxlspi import model_selection as _ms
from cvxlspi._json import MAX_DEPTH, check_depth, float_from_json, floats_from_json, json_float, json_floats
from cvxlspi.bases import basis_from_dict, basis_to_dict
from cvxlspi.greedy import _is_quadratic
from cvxlspi.loop import IterationRecord
from cvxlspi.vocabulary import STOP_REASONS

__all__ = ["FORMAT", "FORMAT_VERSION", "MAX_DEPTH", "model_to_dict", "model_from_dict", "read_json"]

#: the ``format`` key of a saved model
FORMAT = "cvxlspi.LSPI"
#: format version written by :func:`model_to_dict`
FORMAT_VERSION = 1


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


def _search_from_json(d):
    """A saved :class:`~cvxlspi.model_selection.LambdaSearch`, validated (None stays None)."""
    if d is None:
        return None
    name = "saved model: fitted.lam_search_"
    if not isinstance(d, dict) or set(d) != {"lam", "lams", "scores", "std_errors", "n_iter"}:
        raise ValueError(f"{name} must be a dict with keys lam, lams, scores, std_errors, n_iter, got {d!r:.80}")
    lams = floats_from_json(d["lams"], f"{name}.lams")
    scores = floats_from_json(d["scores"], f"{name}.scores")
    std_errors = floats_from_json(d["std_errors"], f"{name}.std_errors")
    n_iter = d["n_iter"]
    if not (isinstance(n_iter, list) and all(isinstance(k, int) and not isinstance(k, bool) and k >= 0
                                             for k in n_iter)):
        raise ValueError(f"{name}.n_iter must be a list of ints >= 0, got {n_iter!r:.80}")
    if not (lams.ndim == 1 and lams.shape == scores.shape == std_errors.shape == (len(n_iter),)):
        raise ValueError(f"{name}: lams, scores, std_errors and n_iter must be 1-D lists of one length, got "
                         f"shapes {lams.shape}, {scores.shape}, {std_errors.shape}, {len(n_iter)}")
    try:
        lam = float_from_json(d["lam"])
    except ValueError as exc:
        raise ValueError(f"{name}.lam: {exc}") from None
    if lam not in lams:
        raise ValueError(f"{name}.lam={lam!r} is not on the saved grid {lams.tolist()}")
    return _ms.LambdaSearch(lam=lam, lams=lams, scores=scores, std_errors=std_errors,
                            n_iter=np.asarray(n_iter, dtype=np.int64))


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
    need = ["basis_", "weights_", "n_iter_", "converged_", "cycle_detected_", "history_"]
    missing = [k for k in need if k not in f]
    if missing:
        raise ValueError(f"saved model: 'fitted' lacks the key(s) {missing}")
    basis_ = _basis_from_saved(f["basis_"], "fitted.basis_")
    if type(basis_) is not type(model.basis):
        raise ValueError(f"saved model: fitted.basis_ is a {type(basis_).__name__}, but params.basis is a "
                         f"{type(model.basis).__name__}")
    n_features = basis_.n_features
    w = floats_from_json(f["weights_"], "fitted.weights_")
    if w.shape != (n_features,):
        raise ValueError(f"saved model: fitted.weights_ must have length n_features={n_features} "
                         f"of the saved basis, got shape {w.shape}")
    if not np.all(np.isfinite(w)) and f.get("stop_reason_") != "solver-failure":
        raise ValueError("saved model: fitted.weights_ must be finite (only a fit stopped by a solver failure "
                         f"saves non-finite weights), got {np.count_nonzero(~np.isfinite(w))} non-finite")
    if not isinstance(f["history_"], list):
        raise ValueError(f"saved model: fitted.history_ must be a list, got {type(f['history_']).__name__}")
    for key in ("converged_", "cycle_detected_"):
        if not isinstance(f[key], bool):
            raise ValueError(f"saved model: fitted.{key} must be true or false, got {f[key]!r}")
    history = [IterationRecord.from_dict(r) for r in f["history_"]]
    if not history:
        raise ValueError("saved model: fitted.history_ must hold at least one record (a fit runs >= 1 iteration)")
    for i, rec in enumerate(history, 1):
        if rec.iteration != i:
            raise ValueError(f"saved model: fitted.history_[{i - 1}].iteration must be {i} (records in order), "
                             f"got {rec.iteration}")
        if rec.weights.shape != (n_features,):
            raise ValueError(f"saved model: fitted.history_[{i - 1}].weights must have length "
                             f"n_features={n_features}, got shape {rec.weights.shape}")
    reason = f.get("stop_reason_")
    if reason is not None and reason not in STOP_REASONS:
        raise ValueError(f"saved model: fitted.stop_reason_ must be one of {list(STOP_REASONS)}, got {reason!r}")
    n_iter = f["n_iter_"]
    if isinstance(n_iter, bool) or not isinstance(n_iter, int) or n_iter < 0:
        raise ValueError(f"saved model: fitted.n_iter_ must be an int >= 0, got {n_iter!r:.40}")
    if n_iter != len(history):
        raise ValueError(f"saved model: fitted.n_iter_ must equal the number of history records "
                         f"({len(history)}), got {n_iter}")
    if reason is not None and history[-1].stop_reason not in (None, reason):
        raise ValueError(f"saved model: fitted.stop_reason_={reason!r} does not match the last history record's "
                         f"stop_reason={history[-1].stop_reason!r}")
    if f["converged_"] and reason not in (None, "policy-stable", "weights-stable"):
        raise ValueError(f"saved model: fitted.converged_ is true but fitted.stop_reason_={reason!r} "
                         "(converged needs 'policy-stable' or 'weights-stable')")
    if reason == "cycle" and not f["cycle_detected_"]:
        raise ValueError("saved model: fitted.stop_reason_='cycle' but fitted.cycle_detected_ is false")
    if "actions_" in f:  # absent in models saved before the data's action range was the default
        actions_ = None if f["actions_"] is None else floats_from_json(f["actions_"], "fitted.actions_")
        if actions_ is not None and not np.all(np.isfinite(actions_)):
            raise ValueError("saved model: fitted.actions_ must be finite numbers")
        if actions_ is not None and basis_.discrete:
            if actions_.ndim != 1 or np.any(actions_ != np.round(actions_)):
                raise ValueError(f"saved model: fitted.actions_ must be a list of action indices, got {f['actions_']!r:.80}")
            actions_ = actions_.astype(np.int64)
    else:
        actions_ = model.actions
        closed = model.greedy == "closed-form" or (model.greedy == "auto" and _is_quadratic(basis_))
        if actions_ is None and not basis_.discrete and not closed:
            actions_ = "thesis"  # the default grid then
    model.basis_ = basis_
    model.n_features_ = n_features
    model.history_ = history
    model.solutions_ = []
    model.cycle_detected_ = f["cycle_detected_"]
    model.stop_reason_ = reason
    model.lam_search_ = _search_from_json(f.get("lam_search_"))  # absent in models saved before lam="auto"
    model._finish(w, n_iter, f["converged_"], actions_)
