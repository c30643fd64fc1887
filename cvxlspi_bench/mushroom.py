r"""MushroomRL's LSPI as an anchor, run in a virtualenv of its own on our batches and features.

mushroom-rl 1.10 pins ``numpy==1.24.4`` (and ``torch==2.5.1``), which cannot sit next to this
project's numpy 2. On request (``bench control --with-mushroom``, ``bench tasks
--with-mushroom``) :func:`ensure_venv` makes a Python 3.11 virtualenv under the user cache
directory (``<user cache>/cvxlspi/mushroom-1.10.2``; reused when present, see
:func:`venv_dir`), and :func:`run_lspi` runs MushroomRL's own ``LSPI.fit`` there in a
subprocess (``_mushroom_worker.py``). Data go both ways as ``.npz`` files read with
``allow_pickle=False``.

What is installed (:data:`REQUIREMENTS`): ``mushroom-rl==1.10.2`` with ``--no-deps``, then the
pins of its metadata that importing ``mushroom_rl.algorithms.value.LSPI`` needs (numpy 1.24.4,
scipy 1.15.2, scikit-learn 1.6.1, tqdm 4.67.1, joblib 1.4.2, pygame 2.6.1, opencv headless
4.11.0.86 for its ``import cv2``), and torch :data:`TORCH` (``torch==2.13.0`` by default; set
``CVXLSPI_MUSHROOM_TORCH`` to change it). torch is only *imported*: ``mushroom_rl.algorithms.value``
imports its DQN modules and ``mushroom_rl.core`` its environments eagerly, but ``LSPI.fit`` is
numpy alone, so the pinned 2.5.1 (a multi-GB CUDA wheel from PyPI) is not needed; matplotlib and
pytest, also in its metadata, are never imported on this path and are left out.

What MushroomRL's ``LSPI.fit`` computes (``mushroom_rl/algorithms/value/batch_td/lspi.py``):
unregularized LSTD-Q,

.. math::

    A = \Phi^\top (\Phi - \gamma \Phi'_{\pi}), \qquad b = \Phi^\top r, \qquad
    w = A^{-1} b \ (\text{pinv when } A \text{ is rank deficient}),

from w = 0 (the first policy picks action 0, as our ``policy0=None``), with the greedy next
action taken on Q(s', ·) **zeroed at absorbing states** — but Φ'_π itself is *not* zeroed there,
so terminated rows still bootstrap from φ(s', 0). It stops when ``‖w − w_old‖ ≤ epsilon``
(0.01) and has no iteration cap; the worker stops it at ``max_iter`` by counting
``set_weights`` calls. ``zero_terminal_features=True`` runs the same code with ψ(s') = 0 at
absorbing states, which is our ``regularizer="none", terminal="zero"`` LSTD-Q.

Features: the worker builds a MushroomRL ``Features(n_outputs, function)``. For
``ActionBlocks(Laplace(M))`` it re-implements the Laplace eigenfunctions one state at a time
(an independent route); for any other ``ActionBlocks`` basis it looks the state features up in a
table computed here. Either way it returns the Φ that MushroomRL's ``get_action_features``
builds on the batch, and :func:`check_same_features` refuses (:class:`FeatureMismatchError`)
when it differs from ours by more than 1e-12 relative.

Environment variables: ``CVXLSPI_MUSHROOM_VENV`` (the venv directory), ``CVXLSPI_MUSHROOM_BASE_PYTHON``
(the interpreter that creates it; default ``python3.11`` on ``PATH``), ``CVXLSPI_MUSHROOM_TORCH``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["MUSHROOM_VERSION", "REQUIREMENTS", "FeatureMismatchError", "MushroomResult", "MushroomUnavailable",
           "check_same_features", "ensure_venv", "feature_spec", "run_lspi", "venv_dir"]

MUSHROOM_VERSION = "1.10.2"
#: installed with --no-deps, then its metadata's pins that the LSPI import path needs
REQUIREMENTS = ("numpy==1.24.4", "scipy==1.15.2", "scikit-learn==1.6.1", "tqdm==4.67.1", "joblib==1.4.2",
                "pygame==2.6.1", "opencv-python-headless==4.11.0.86")
TORCH = os.environ.get("CVXLSPI_MUSHROOM_TORCH", "torch==2.13.0")
#: relative tolerance of :func:`check_same_features`
FEATURE_RTOL = 1e-12
_READY = "cvxlspi-mushroom.json"  # written last: a venv without it is rebuilt
_WORKER = Path(__file__).with_name("_mushroom_worker.py")


class MushroomUnavailable(RuntimeError):
    """MushroomRL's venv cannot be made or used; ``str(exc)`` is the reason (the row is skipped)."""


class FeatureMismatchError(ValueError):
    """MushroomRL's features on the batch differ from ours: the comparison would mean nothing."""


def venv_dir() -> Path:
    """``$CVXLSPI_MUSHROOM_VENV``, else ``<user cache dir>/cvxlspi/mushroom-<version>``."""
    if os.environ.get("CVXLSPI_MUSHROOM_VENV"):
        return Path(os.environ["CVXLSPI_MUSHROOM_VENV"])
    try:
        from platformdirs import user_cache_dir

        cache = Path(user_cache_dir("cvxlspi"))
    except ImportError:  # platformdirs is not a dependency: XDG's default
        cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "cvxlspi"
    return cache / f"mushroom-{MUSHROOM_VERSION}"


def _python(venv: Path) -> Path:
    return venv / ("Scripts/python.exe" if sys.platform == "win32" else "bin/python")


def _run(cmd, log, timeout):
    log.write(f"$ {' '.join(map(str, cmd))}\n")
    log.flush()
    proc = subprocess.run(list(map(str, cmd)), stdout=log, stderr=subprocess.STDOUT, timeout=timeout, check=False)
    if proc.returncode != 0:
        raise MushroomUnavailable(f"`{' '.join(map(str, cmd[:4]))} ...` exited with {proc.returncode}")


def ensure_venv(create: bool = True, progress=print, timeout: float = 1800.0) -> Path:
    """The python of MushroomRL's venv, made first if absent (and ``create``).

    Raises
    ------
    MushroomUnavailable
        When the base interpreter is missing, an install step fails (the reason names it and the
        log file) or the venv is absent and ``create`` is False.
    """
    venv = venv_dir()
    python = _python(venv)
    if (venv / _READY).is_file() and python.is_file():
        return python
    if not create:
        raise MushroomUnavailable(f"no MushroomRL venv at {venv} (make it with --with-mushroom)")
    base = os.environ.get("CVXLSPI_MUSHROOM_BASE_PYTHON") or shutil.which("python3.11")
    if not base or not Path(base).is_file():
        raise MushroomUnavailable(f"mushroom-rl {MUSHROOM_VERSION} needs Python 3.8-3.11 (numpy 1.24.4) to make its venv; "
                                  f"no such interpreter: CVXLSPI_MUSHROOM_BASE_PYTHON={base!r} (set it to a python3.11)")
    try:
        venv.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise MushroomUnavailable(f"cannot make the venv directory {venv}: {exc}") from None
    log_path = venv.parent / f"{venv.name}-install.log"
    if progress:
        progress(f"making MushroomRL's venv at {venv} (once; a few minutes, about 1 GB with torch); log: {log_path}")
    try:
        with open(log_path, "w", encoding="utf-8") as log:
            _run([base, "-m", "venv", "--clear", venv], log, timeout)
            pip = [python, "-m", "pip", "install", "--quiet"]
            _run([*pip, TORCH], log, timeout)  # first: a torch already there satisfies nothing more
            _run([*pip, "--no-deps", f"mushroom-rl=={MUSHROOM_VERSION}"], log, timeout)
            _run([*pip, *REQUIREMENTS], log, timeout)
            _run([python, "-c", "from mushroom_rl.algorithms.value import LSPI"], log, timeout)
            freeze = subprocess.run([str(python), "-m", "pip", "freeze"], capture_output=True, text=True, check=False).stdout
    except (MushroomUnavailable, OSError, subprocess.TimeoutExpired) as exc:
        raise MushroomUnavailable(f"making MushroomRL's venv failed: {exc}; see {log_path}") from None
    (venv / _READY).write_text(json.dumps({"mushroom_rl": MUSHROOM_VERSION, "torch": TORCH,
                                           "packages": freeze.split()}, indent=1), encoding="utf-8")
    return python


def feature_spec(basis) -> dict:
    """How the worker builds the state features of a fitted ``ActionBlocks`` basis.

    ``{"features": "laplace", "M", "bounds", "constant"}`` for ``ActionBlocks(Laplace)``, else
    ``{"features": "table"}`` (the worker then looks up ψ computed here).
    """
    from cvxlspi.bases import ActionBlocks, Laplace

    if not isinstance(basis, ActionBlocks):
        raise TypeError(f"basis must be an ActionBlocks basis (MushroomRL's LSPI has discrete actions), "
                        f"got {type(basis).__name__}")
    sb = basis.state_basis
    if isinstance(sb, Laplace):
        return {"features": "laplace", "M": sb.M, "bounds": np.asarray(sb._L(), dtype=np.float64),
                "constant": bool(sb.constant)}
    return {"features": "table"}


def check_same_features(ours, theirs, rtol: float = FEATURE_RTOL) -> float:
    """The largest entry of ``|theirs − ours|`` relative to ``max |ours|``; raises above ``rtol``.

    Raises
    ------
    FeatureMismatchError
        Different shapes, or a relative difference above ``rtol``.
    """
    ours, theirs = np.asarray(ours, dtype=np.float64), np.asarray(theirs, dtype=np.float64)
    if ours.shape != theirs.shape:
        raise FeatureMismatchError(f"MushroomRL's features have shape {theirs.shape}, ours {ours.shape}: "
                                   "not the same features")
    scale = float(np.max(np.abs(ours))) if ours.size else 0.0
    err = float(np.max(np.abs(theirs - ours))) / (scale if scale > 0 else 1.0) if ours.size else 0.0
    if not err <= rtol:
        i, j = np.unravel_index(int(np.argmax(np.abs(theirs - ours))), ours.shape)
        raise FeatureMismatchError(f"MushroomRL's features differ from ours by {err:.3g} relative (expected <= {rtol:g}); "
                                   f"largest at row {i}, feature {j}: {theirs[i, j]!r} vs {ours[i, j]!r}. "
                                   "The runner refuses to compare different features")
    return err


@dataclasses.dataclass(frozen=True)
class MushroomResult:
    """One MushroomRL LSPI fit: its iterates (``weights[-1]`` is the policy), stop and the feature check."""

    weights: np.ndarray  # (n_iter, p), MushroomRL's get_weights() order = ActionBlocks' order
    n_iter: int
    stop: str  # "epsilon" (‖Δw‖ <= 0.01) or "max_iter"
    fit_time: float
    feature_error: float
    versions: dict


def _job(batch, basis, gamma, max_iter, zero_terminal_features, epsilon) -> dict:
    actions = np.asarray(batch.actions).reshape(-1)
    spec = feature_spec(basis)
    arrays = {"states": batch.states, "actions": actions.astype(np.int64), "rewards": batch.rewards,
              "next_states": batch.next_states, "absorbing": np.asarray(batch.terminated, dtype=bool),
              "last": np.asarray(batch.terminated, dtype=bool) | np.asarray(batch.truncated, dtype=bool),
              "gamma": float(gamma), "max_iter": int(max_iter), "n_actions": int(basis.n_actions),
              "epsilon": float(epsilon), "zero_terminal_features": bool(zero_terminal_features), **spec}
    if spec["features"] == "table":
        arrays["table"] = basis.state_features(np.vstack([batch.states, batch.next_states]))
    return arrays


def run_lspi(jobs, *, python=None, zero_terminal_features: bool = False, epsilon: float = 0.01,
             timeout: float = 3600.0) -> list[MushroomResult]:
    """MushroomRL's LSPI on each ``(batch, fitted ActionBlocks basis, gamma, max_iter)`` of ``jobs``.

    All jobs run in one subprocess of the venv's python (``python``, default :func:`ensure_venv`
    without creating). Each result's features were checked against ``basis(states, actions)``.

    Raises
    ------
    MushroomUnavailable
        The venv is absent or the worker failed (its stderr is in the message).
    FeatureMismatchError
        MushroomRL's Φ on a batch differs from ours (:func:`check_same_features`).
    """
    jobs = list(jobs)
    python = Path(python) if python is not None else ensure_venv(create=False)
    with tempfile.TemporaryDirectory(prefix="cvxlspi-mushroom-") as tmp:
        paths = []
        for k, (batch, basis, gamma, max_iter) in enumerate(jobs):
            src, dst = Path(tmp) / f"in{k}.npz", Path(tmp) / f"out{k}.npz"
            np.savez(src, **_job(batch, basis, gamma, max_iter, zero_terminal_features, epsilon))
            paths += [src, dst]
        try:
            proc = subprocess.run([str(python), str(_WORKER), *map(str, paths)], capture_output=True, text=True,
                                  timeout=timeout, check=False)
        except (OSError, subprocess.TimeoutExpired) as exc:
            raise MushroomUnavailable(f"MushroomRL's worker could not run with {python}: {exc}") from None
        if proc.returncode != 0:
            tail = " | ".join(proc.stderr.strip().splitlines()[-3:])
            raise MushroomUnavailable(f"MushroomRL's worker exited with {proc.returncode}: {tail}")
        out = []
        for (batch, basis, _, _), dst in zip(jobs, paths[1::2]):
            with np.load(dst, allow_pickle=False) as f:
                r = {k: f[k] for k in f.files}
            err = check_same_features(basis(batch.states, np.asarray(batch.actions).reshape(-1)), r["phi"])
            out.append(MushroomResult(weights=r["weights"], n_iter=int(r["n_iter"]), stop=str(r["stop"]),
                                      fit_time=float(r["fit_time"]), feature_error=err,
                                      versions={k: str(r[k]) for k in ("mushroom_rl", "numpy", "python")}))
    return out
