r"""``cvxlspi bench control``: do the learned policies balance Cart-Pole, with no hand-tuning?

The protocol, read top to bottom:

1. **Data.** ``n_datasets`` batches of 200 episodes of the uniformly random policy on
   ``cvxlspi/CartPoleBalance-v0`` (time limit 200), collected with seeds
   ``data_seed + i`` (default 90001, …: seeds no test uses), cached per process.
2. **Features.** ``ActionBlocks(Laplace(M=10), n_actions=2)`` (202 features), γ = 0.95,
   ``max_iter = 20``.
3. **Settings.** Each is a set of :class:`~cvxlspi.LSPI` keyword arguments
   (:data:`SETTINGS`): the defaults (ridge, ``lam="auto"``) and ridge with ``lam="cv"``,
   each with the three ``select`` rules, the former default (fixed λ = 1e-6), LASSO with
   ``lam="auto"``, unregularized LSTD-Q, the hyper-parameter-free SPICE-weighted
   square-root LASSO, and the thesis' settings.
4. **Test.** Each learned policy runs ``n_test = 10`` greedy episodes on
   ``gymnasium.make("cvxlspi/CartPoleBalance-v0", max_episode_steps=500)``, reset with
   seeds ``test_seed + k`` (the same for every setting and dataset).
5. **Figures.** Per setting: the share of datasets whose *median* test episode reaches
   500 steps with its Wilson 95 % interval, the median and the 10th percentile of the
   datasets' medians, the share of all test episodes that reach 500, and the data seeds
   (``--data-seed``: choose on some seeds, report on others).

Anchors, on request, on the same data sets (the first ``--anchor-datasets`` of them) and the
same test episodes:

- ``--with-mushroom``: MushroomRL's own ``LSPI`` on the same batches and the same features, in a
  virtualenv of its own (:mod:`cvxlspi_bench.mushroom`; made once under the user cache
  directory): as it ships (``mushroomrl-lspi``) and with the features of terminal next states
  zeroed (``mushroomrl-lspi-zeroed-terminal``, which is our ``"none"`` setting; its iterates are
  compared with ours);
- ``--with-fqi``: fitted Q-iteration with extremely randomized trees (:mod:`cvxlspi_bench.fqi`,
  Ernst et al. 2005; the ``fqi`` extra, scikit-learn).

Without the flag a row says it was not requested, or why it was skipped.

Run ``cvxlspi bench control [--quick] [--out FILE.json] [--n-datasets N] [--settings a,b]
[--data-seed S] [--with-mushroom] [--with-fqi] [--anchor-datasets K]``.
``--quick`` is a smoke run (2 datasets, 3 test episodes of up to 100 steps, 5 iterations).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import time
import warnings

import numpy as np

__all__ = ["SETTINGS", "TIE_RULES", "ControlProtocol", "choose_tie", "control_dataset", "main", "run", "run_fqi",
           "run_mushroom", "run_setting", "run_tie_setting", "test_episodes", "tie_table", "tied_average", "wilson_interval"]

ENV_ID = "cvxlspi/CartPoleBalance-v0"

#: name -> (LSPI keyword arguments beyond basis and gamma, description)
SETTINGS: dict[str, tuple[dict, str]] = {
    "defaults": ({}, "LSPI(basis, gamma): LSTD-Q, ridge, lam='auto' (one run per λ in {0, 1e-9, …, 1e-3} per sample; "
                     "the policy with the best return in a linear model of the batch), select='auto' (a run that "
                     "does not converge returns its iterate with the best return in that model), closed form"),
    "defaults-last": ({"select": "last"}, "defaults, select='last' (the last iterate of a run that does not "
                                          "converge: the default before select='auto')"),
    "defaults-average": ({"select": "average"}, "defaults, select='average' (mean weights of the cycle)"),
    "defaults-joint": ({"select": "joint"}, "defaults, select='joint': the (λ, iterate) pair with the best model "
                                            "return over every iterate of every lam='auto' run (tie-joint's rule, "
                                            "in the library)"),
    "defaults-best-residual": ({"select": "best-residual"},
                               "defaults, select='best-residual' (lowest Bellman optimality residual)"),
    "defaults-model-return": ({"select": "model-return"},
                              "defaults, select='model-return' (the iterate whose policy earns most in the batch model)"),
    "ridge-1e-6": ({"lam": None, "select": "last"},
                   "ridge, fixed λ = 1e-6 per sample, the last iterate (lam=None, select='last': the defaults "
                   "before lam='auto')"),
    "lasso-auto": ({"regularizer": "lasso"}, "LASSO on LSTD-Q, lam='auto' (7 λ from λ_max down to 1e-3·λ_max), cd"),
    "ridge-cv": ({"lam": "cv"}, "ridge, lam='cv': 5-fold CV by episode at every step (projected Bellman error)"),
    "ridge-cv-average": ({"lam": "cv", "select": "average"}, "ridge, lam='cv', select='average'"),
    "ridge-cv-best-residual": ({"lam": "cv", "select": "best-residual"}, "ridge, lam='cv', select='best-residual'"),
    "defaults-tied-average": ({"post": "tied-average"},
                              "defaults, then the mean weights (so the mean Q) of the lam='auto' runs tied with the "
                              "kept one (within one standard error of the best model return), each refitted at its λ"),
    "tie-defaults": ({"tie": "defaults"},
                     "defaults' tie rule re-derived from every (λ, iterate) model score of the lam='auto' runs "
                     "(λ: tied within one paired SE, nearest 1e-6; iterate: latest tied); checked equal to the fit"),
    "tie-argmax": ({"tie": "argmax"}, "defaults without the tie rule: the λ run with the best model return, then its "
                                      "iterate with the best model return (plain argmax at both levels)"),
    "tie-larger-lam": ({"tie": "larger-lam"}, "defaults, ties for λ go to the largest tied λ (iterate: latest tied)"),
    "tie-larger-lam-best-iter": ({"tie": "larger-lam-best-iter"},
                                 "ties for λ go to the largest tied λ; the iterate is the best-scored one (argmax)"),
    "tie-joint-argmax": ({"tie": "joint-argmax"},
                         "the best model return over every iterate of every lam='auto' run (plain argmax)"),
    "tie-joint": ({"tie": "joint"}, "every iterate of every lam='auto' run, tied within one paired SE of the best; "
                                    "kept: the λ nearest 1e-6, then the latest iterate"),
    "defaults-M20": ({"M": 20}, "defaults on ActionBlocks(Laplace(M=20), 2) (802 features): the basis-size choice"),
    "lasso-auto-M20": ({"regularizer": "lasso", "M": 20}, "LASSO, lam='auto', on ActionBlocks(Laplace(M=20), 2)"),
    "none": ({"regularizer": "none", "select": "last"},
             "unregularized LSTD-Q, terminal next states not bootstrapped, the last iterate (MushroomRL's LSPI "
             "with terminal features zeroed computes the same iterates)"),
    "lstdq-wsqrt-lasso": ({"regularizer": "wsqrt-lasso"},
                          "hyper-parameter-free: SPICE-weighted sqrt-LASSO on the LSTD-Q system (former default)"),
    "thesis-lspi-l2": ({"regularizer": "ridge", "lam": 0.01, "scale": "sum", "select": "last"},
                       "thesis: LSPI L2-0.01 on the unnormalised A (scale='sum')"),
    "thesis-brpi-wl1": ({"evaluation": "brm", "regularizer": "wsqrt-lasso", "select": "last"},
                        "thesis: BRPI with the weighted square-root LASSO (SPICE weights, hyper-parameter-free)"),
}


@dataclasses.dataclass(frozen=True)
class ControlProtocol:
    """Budgets of the benchmark (full protocol or ``--quick`` smoke run)."""

    n_datasets: int = 10
    n_episodes: int = 200
    M: int = 10
    gamma: float = 0.95
    max_iter: int = 20
    n_test: int = 10
    test_steps: int = 500
    data_seed: int = 90001
    test_seed: int = 12345

    @classmethod
    def quick(cls) -> ControlProtocol:
        """The smoke-run budgets of ``--quick``."""
        return cls(n_datasets=2, n_episodes=50, max_iter=5, n_test=3, test_steps=100)

    def to_dict(self) -> dict:
        """The budgets as written to the JSON, with the environment and the basis."""
        return dict(dataclasses.asdict(self), env=ENV_ID, basis=f"ActionBlocks(Laplace(M={self.M}), n_actions=2)")


@functools.lru_cache(maxsize=32)
def control_dataset(n_episodes: int, seed: int):
    """``n_episodes`` random-policy episodes of ``cvxlspi/CartPoleBalance-v0`` (cached per process)."""
    import gymnasium as gym

    from cvxlspi.transitions import collect

    return collect(gym.make(ENV_ID), n_episodes=n_episodes, seed=seed)


def make_basis(M: int = 10):
    from cvxlspi import bases

    return bases.ActionBlocks(bases.Laplace(M, action_dim=0), n_actions=2)


def test_episodes(predict, n_test: int, max_steps: int, seed: int) -> np.ndarray:
    """Steps of ``n_test`` greedy episodes (reset seeds ``seed + k``), run in lockstep.

    ``predict`` maps a batch of observations ``(m, 2)`` to actions; it is called once per
    time step for all live episodes.
    """
    import gymnasium as gym

    envs = [gym.make(ENV_ID, max_episode_steps=max_steps) for _ in range(n_test)]
    obs = np.array([env.reset(seed=seed + k)[0] for k, env in enumerate(envs)], dtype=np.float64)
    steps = np.zeros(n_test, dtype=np.int64)
    alive = np.ones(n_test, dtype=bool)
    while alive.any():
        idx = np.flatnonzero(alive)
        acts = np.asarray(predict(obs[idx])).reshape(-1)
        for j, a in zip(idx, acts):
            o, _r, terminated, truncated, _ = envs[j].step(int(a))
            obs[j] = o
            steps[j] += 1
            alive[j] = not (terminated or truncated)
    for env in envs:
        env.close()
    return steps


def wilson_interval(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval of a binomial share ``k/n`` (95 % by default): the share of data sets."""
    if n <= 0:
        return (0.0, 1.0)
    p, z2 = k / n, z * z
    denom = 1.0 + z2 / n
    center = (p + z2 / (2 * n)) / denom
    half = z * np.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / denom
    return (float(max(0.0, center - half)), float(min(1.0, center + half)))


def _summary(name, description, per_dataset, protocol) -> dict:
    steps = np.array([d["steps"] for d in per_dataset])
    medians = np.median(steps, axis=1)
    at_limit = int(np.sum(medians >= protocol.test_steps))
    return {
        "setting": name,
        "description": description,
        "datasets_at_limit": at_limit,
        "n_datasets": len(per_dataset),
        # robustness over data sets, not one draw: the spread of the medians and an interval on the share
        "median_of_medians": float(np.median(medians)),
        "p10_of_medians": float(np.percentile(medians, 10)),
        "share_datasets_wilson95": list(wilson_interval(at_limit, len(per_dataset))),
        "data_seeds": [protocol.data_seed + i for i in range(len(per_dataset))],
        "share_datasets_at_limit": float(np.mean(medians >= protocol.test_steps)),
        "share_episodes_at_limit": float(np.mean(steps >= protocol.test_steps)),
        "medians": medians.tolist(),
        "runs": per_dataset,
    }


def _fit(kwargs: dict, data, protocol: ControlProtocol, M: int):
    from cvxlspi import LSPI

    model = LSPI(make_basis(M), gamma=protocol.gamma, max_iter=protocol.max_iter, **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # non-convergence is recorded in the run, not printed
        model.fit(data)
    return model


def tied_average(model, data, protocol: ControlProtocol, M: int, kwargs: dict) -> tuple[np.ndarray, list[float]]:
    """Mean weights of the ``lam="auto"`` runs tied with the kept one, each refitted at its fixed λ.

    Tied: model return within one standard error of the best (``lam_search_.std_errors``, the
    rule ``lam="auto"`` itself uses). Q is linear in w, so the mean weights give the mean Q.
    """
    search = model.lam_search_
    if search is None:
        raise ValueError(f"tied-average needs lam='auto' (a lam_search_), got lam={model.lam!r}")
    best = float(np.max(search.scores))
    tied = [float(lam) for lam, sc, se in zip(search.lams, search.scores, search.std_errors) if best - sc <= se]
    W = []
    for lam in tied:
        refit = model.weights_ if lam == search.lam else _fit({**kwargs, "lam": lam}, data, protocol, M).weights_
        W.append(refit)
    return np.mean(W, axis=0), tied


#: the ``tie`` rules of a setting (:func:`choose_tie`)
TIE_RULES = ("defaults", "argmax", "larger-lam", "larger-lam-best-iter", "joint-argmax", "joint")


def _pick(returns: list, key, tie: bool) -> int:
    """Position among ``returns`` (per-start model returns): the best mean, or (``tie``) any within one paired
    standard error of it (:func:`cvxlspi.model_selection.paired_std_errors`); among those, ``min(key)``."""
    from cvxlspi.model_selection import paired_std_errors

    means = np.array([-np.inf if r is None else float(np.mean(r)) for r in returns])
    se = paired_std_errors(returns) if tie else np.zeros(len(returns))
    cands = [j for j in range(len(returns)) if returns[j] is not None and means.max() - means[j] <= se[j]]
    return min(cands, key=key)


def choose_tie(rule: str, returns: list, movable: list, reference: int) -> tuple[int, int]:
    """``(λ position, iterate position)`` kept by a tie rule.

    ``returns[j][k]``: per-start model returns of iterate k of the run of the j-th λ (grid order, decreasing
    λ); ``movable[j]``: run j did not converge (the library then may return an earlier iterate);
    ``reference``: the grid position of the default λ. Exact ties of an argmax go as the tie rule's would
    (λ nearest the reference, the latest iterate).
    """
    if rule not in TIE_RULES:
        raise ValueError(f"tie must be one of {list(TIE_RULES)}, got {rule!r}")
    if rule.startswith("joint"):
        pairs = [(j, k) for j, r in enumerate(returns) for k in range(len(r))]
        p = _pick([returns[j][k] for j, k in pairs], lambda i: (abs(pairs[i][0] - reference), -pairs[i][1]),
                  tie=rule == "joint")
        return pairs[p]
    last = [r[-1] for r in returns]
    if rule in ("larger-lam", "larger-lam-best-iter"):
        j = _pick(last, lambda i: i, tie=True)
    else:
        j = _pick(last, lambda i: (abs(i - reference), i), tie=rule == "defaults")
    if not movable[j]:
        return j, len(returns[j]) - 1
    return j, _pick(returns[j], lambda k: -k, tie=rule in ("defaults", "larger-lam"))


_TIE_TABLES: dict = {}


def tie_table(data_seed: int, protocol: ControlProtocol, M: int) -> dict:
    """The defaults' fit on one data set and the model return of every iterate of every ``lam="auto"`` run.

    Cached per process (every tie setting reads the same fit). Keys: ``lams`` (per sample), ``returns``,
    ``movable``, ``weights``, ``n_iter``, ``reasons``, ``kept`` (the fit's own (λ, iterate) positions),
    ``fit_time`` (the defaults' fit), ``score_time`` (scoring every iterate), ``step``, ``tests`` (a cache).
    """
    from cvxlspi.lam_selection import ModelReturnLambda
    from cvxlspi.model_selection import AUTO_RIDGE_LAMS

    key = (data_seed, dataclasses.astuple(protocol), M)
    if key in _TIE_TABLES:
        return _TIE_TABLES[key]

    @dataclasses.dataclass(frozen=True, eq=False)
    class Recording(ModelReturnLambda):  # lam='auto' itself, keeping every run and the fit's context
        seen: dict = dataclasses.field(default_factory=dict)

        def select(self, run, ctx):
            runs = self.seen.setdefault("runs", [])
            self.seen["ctx"] = ctx

            def recording(lam_at, **kw):
                out = run(lam_at, **kw)
                runs.append(out)
                return out

            return super().select(recording, ctx)

    data = control_dataset(protocol.n_episodes, data_seed)
    rec = Recording()
    t0 = time.perf_counter()
    model = _fit({"lam": rec}, data, protocol, M)
    fit_time = time.perf_counter() - t0
    runs, ctx, search = rec.seen["runs"], rec.seen["ctx"], model.lam_search_
    t0 = time.perf_counter()
    returns = [[np.asarray(ctx.model_returns(h.weights)) for h in r.history] for r in runs]
    score_time = time.perf_counter() - t0
    for j, r in enumerate(returns):  # the λ search scored each run's last iterate: the same draws here
        if not np.isclose(np.mean(r[-1]), search.scores[j], rtol=1e-12, atol=1e-12):
            raise AssertionError(f"data seed {data_seed}: run {j} rescored {np.mean(r[-1])}, the search {search.scores[j]}")
    kept_j = search.index
    table = {"lams": list(AUTO_RIDGE_LAMS[::-1]), "returns": returns,
             "movable": [r.reason in ("cycle", "max_iter") for r in runs],
             "weights": [[h.weights for h in r.history] for r in runs], "n_iter": [len(r.history) for r in runs],
             "reasons": [r.reason for r in runs], "kept": (kept_j, model.selected_iteration_ - 1),
             "reference": AUTO_RIDGE_LAMS[::-1].index(1e-6), "fit_time": fit_time, "score_time": score_time,
             "step": model._step_, "n_samples": len(data), "tests": {}}
    _TIE_TABLES[key] = table
    return table


def run_tie_setting(name: str, rule: str, protocol: ControlProtocol, description: str = "", M: int | None = None) -> dict:
    """One tie rule on every dataset of the protocol, from :func:`tie_table` (the fit shared by the tie settings).

    A run's ``fit_time`` is the defaults' fit, plus the scoring of every iterate for the joint rules.
    """
    M = protocol.M if M is None else M
    per, total = [], 0.0
    for i in range(protocol.n_datasets):
        seed = protocol.data_seed + i
        t = tie_table(seed, protocol, M)
        j, k = choose_tie(rule, t["returns"], t["movable"], t["reference"])
        if rule == "defaults" and (j, k) != tuple(t["kept"]):
            raise AssertionError(f"tie='defaults' kept {(j, k)} on data seed {seed}, the fit kept {t['kept']}")
        t0 = time.perf_counter()
        if (j, k) not in t["tests"]:
            w, step = t["weights"][j][k], t["step"]
            t["tests"][(j, k)] = test_episodes(lambda S, w=w, step=step: step(w, S), protocol.n_test,
                                               protocol.test_steps, protocol.test_seed)
        steps = t["tests"][(j, k)]
        fit_time = t["fit_time"] + (t["score_time"] if rule.startswith("joint") else 0.0)
        total += fit_time + time.perf_counter() - t0
        per.append({"data_seed": seed, "n_samples": t["n_samples"], "steps": steps.tolist(),
                    "median": float(np.median(steps)), "lam": t["lams"][j], "iterate": k + 1,
                    "n_iter": t["n_iter"][j], "stop_reason": t["reasons"][j],
                    "model_return": float(np.mean(t["returns"][j][k])),
                    "same_as_defaults": (j, k) == tuple(t["kept"]), "fit_time": round(fit_time, 3)})
    res = _summary(name, description, per, protocol)
    res["time"] = round(total, 2)
    return res


def _greedy(basis, w):
    return lambda s: np.argmax(basis.q_values(w, s), axis=1)


def run_setting(name: str, kwargs: dict, protocol: ControlProtocol, description: str = "") -> dict:
    """Fit and test one setting on every dataset of the protocol.

    ``kwargs`` are :class:`~cvxlspi.LSPI` keyword arguments, and optionally ``M`` (the Laplace
    resolution, default ``protocol.M``) and ``post="tied-average"`` (:func:`tied_average`).
    """
    kwargs = dict(kwargs)
    M = kwargs.pop("M", protocol.M)
    if "tie" in kwargs:
        return run_tie_setting(name, kwargs.pop("tie"), protocol, description, M)
    post = kwargs.pop("post", None)
    if post not in (None, "tied-average"):
        raise ValueError(f"post must be None or 'tied-average', got {post!r}")
    per = []
    for i in range(protocol.n_datasets):
        data = control_dataset(protocol.n_episodes, protocol.data_seed + i)
        t0 = time.perf_counter()
        model = _fit(kwargs, data, protocol, M)
        extra = {}
        predict = model.predict
        if post == "tied-average":
            w, tied = tied_average(model, data, protocol, M, kwargs)
            predict, extra = _greedy(model.basis_, w), {"tied_lams": tied}
        t_fit = time.perf_counter() - t0
        steps = test_episodes(predict, protocol.n_test, protocol.test_steps, protocol.test_seed)
        lams = [getattr(r, "lam", None) for r in model.history_]
        per.append({"data_seed": protocol.data_seed + i, "n_samples": len(data), "steps": steps.tolist(),
                    "median": float(np.median(steps)), "n_iter": model.n_iter_, "converged": model.converged_,
                    "stop_reason": model.stop_reason_, "selected_iteration": getattr(model, "selected_iteration_", None),
                    "lam": lams if any(v is not None for v in lams) else None, "fit_time": round(t_fit, 3), **extra})
    return _summary(name, description, per, protocol)


def _anchor_protocol(protocol: ControlProtocol, n_datasets: int | None) -> ControlProtocol:
    n = protocol.n_datasets if n_datasets is None else min(int(n_datasets), protocol.n_datasets)
    return dataclasses.replace(protocol, n_datasets=n)


def _fitted_basis(data, M: int):
    """The basis LSPI fits (on states and next states), for the anchors' features."""
    return make_basis(M).fit(np.vstack([data.states, data.next_states]), np.concatenate([data.actions] * 2))


def run_mushroom(protocol: ControlProtocol, requested: bool = True, n_datasets: int | None = None,
                 progress=print) -> list[dict]:
    """MushroomRL's LSPI on the same data, features and test episodes — or ``skipped`` rows saying why.

    Two rows: ``mushroomrl-lspi`` (as it ships: terminal next states bootstrap from φ(s', 0))
    and ``mushroomrl-lspi-zeroed-terminal`` (ψ(s') = 0 at terminal next states: our ``"none"``
    setting, whose iterates each run compares, ``max_rel_diff_to_none``). See
    :mod:`cvxlspi_bench.mushroom`. Its ``epsilon`` stop (‖Δw‖ ≤ 0.01) is kept; the cap is
    ``protocol.max_iter``.
    """
    from cvxlspi_bench import mushroom as mr

    names = ("mushroomrl-lspi", "mushroomrl-lspi-zeroed-terminal")
    if not requested:
        return [{"setting": n, "skipped": "not requested (--with-mushroom makes MushroomRL's own venv once and runs it)"}
                for n in names]
    try:
        python = mr.ensure_venv(create=True, progress=progress)
    except mr.MushroomUnavailable as exc:
        return [{"setting": n, "skipped": str(exc)} for n in names]
    proto = _anchor_protocol(protocol, n_datasets)
    datasets = [control_dataset(proto.n_episodes, proto.data_seed + i) for i in range(proto.n_datasets)]
    bases = [_fitted_basis(d, proto.M) for d in datasets]
    jobs = [(d, b, proto.gamma, proto.max_iter) for d, b in zip(datasets, bases)]
    rows = []
    for name, zero in zip(names, (False, True)):
        t0 = time.perf_counter()
        try:
            results = mr.run_lspi(jobs, python=python, zero_terminal_features=zero)
        except mr.MushroomUnavailable as exc:
            rows.append({"setting": name, "skipped": str(exc)})
            continue
        per = []
        for i, (d, b, r) in enumerate(zip(datasets, bases, results)):
            steps = test_episodes(_greedy(b, r.weights[-1]), proto.n_test, proto.test_steps, proto.test_seed)
            run = {"data_seed": proto.data_seed + i, "n_samples": len(d), "steps": steps.tolist(),
                   "median": float(np.median(steps)), "n_iter": r.n_iter, "stop_reason": r.stop,
                   "fit_time": round(r.fit_time, 3), "feature_rel_diff": r.feature_error}
            if zero:  # the same LSTD-Q as our "none" setting: compare the iterates
                ours = _fit(SETTINGS["none"][0], d, proto, proto.M)
                W = np.array([h.weights for h in ours.history_])
                k = min(len(W), len(r.weights))
                rel = np.linalg.norm(W[:k] - r.weights[:k], axis=1) / np.maximum(np.linalg.norm(W[:k], axis=1), 1e-300)
                ours_steps = test_episodes(ours.predict, proto.n_test, proto.test_steps, proto.test_seed)
                run.update(max_rel_diff_to_none=float(rel.max()), rel_diff_to_none=rel.tolist(),
                           same_test_steps_as_none=bool(np.array_equal(ours_steps, steps)))
            per.append(run)
        desc = ("MushroomRL 1.10.2 LSPI as it ships (unregularized LSTD-Q; next-action Q zeroed at terminal states, "
                "their features not), in its own venv" if not zero else
                "MushroomRL 1.10.2 LSPI with ψ(s') = 0 at terminal next states: the iterates of our 'none' setting")
        res = _summary(name, desc, per, proto)
        res["versions"] = results[0].versions if results else {}
        res["time"] = round(time.perf_counter() - t0, 2)
        rows.append(res)
    return rows


def run_fqi(protocol: ControlProtocol, requested: bool = True, n_datasets: int | None = None, seed: int = 0) -> dict:
    """Tree-based fitted Q-iteration (:class:`cvxlspi_bench.fqi.FQI`) on the same data and test episodes."""
    from cvxlspi_bench.fqi import FQI, sklearn_missing

    name = "fqi-extra-trees"
    if not requested:
        return {"setting": name, "skipped": "not requested (--with-fqi; needs the fqi extra, scikit-learn)"}
    reason = sklearn_missing()
    if reason:
        return {"setting": name, "skipped": reason}
    proto = _anchor_protocol(protocol, n_datasets)
    t0 = time.perf_counter()
    per = []
    for i in range(proto.n_datasets):
        data = control_dataset(proto.n_episodes, proto.data_seed + i)
        model = FQI(proto.gamma, seed=seed).fit(data)
        steps = test_episodes(model.predict, proto.n_test, proto.test_steps, proto.test_seed)
        per.append({"data_seed": proto.data_seed + i, "n_samples": len(data), "steps": steps.tolist(),
                    "median": float(np.median(steps)), "n_iter": model.n_iter, "fit_time": round(model.fit_time_, 3)})
    desc = (f"fitted Q-iteration, ExtraTreesRegressor on (s, a): {FQI(proto.gamma).n_estimators} trees, K = all inputs, "
            f"n_min = 2, N = {FQI(proto.gamma).n_iter} iterations, seed {seed} (Ernst, Geurts & Wehenkel 2005)")
    res = _summary(name, desc, per, proto)
    res["time"] = round(time.perf_counter() - t0, 2)
    return res


def _print_row(res: dict, protocol: ControlProtocol, progress) -> None:
    if not progress:
        return
    if "skipped" in res:
        progress(f"{res['setting']:18s} skipped: {res['skipped']}")
        return
    lo, hi = res["share_datasets_wilson95"]
    progress(f"{res['setting']:18s} datasets at {protocol.test_steps}: {res['datasets_at_limit']}/{res['n_datasets']}"
             f" (95 % {lo:.0%}-{hi:.0%})  episodes at {protocol.test_steps}: {res['share_episodes_at_limit']:.0%}"
             f"  median of medians {res['median_of_medians']:.0f}, 10th pct {res['p10_of_medians']:.0f}"
             f"  ({res.get('time', 0):.0f} s)")


def run(protocol: ControlProtocol, settings=None, mushroom: bool = False, fqi: bool = False,
        anchor_datasets: int | None = None, progress=print) -> dict:
    """Every setting (all of :data:`SETTINGS` by default), then the anchors' rows (skipped unless requested)."""
    names = list(SETTINGS) if settings is None else list(settings)
    unknown = [n for n in names if n not in SETTINGS]
    if unknown:
        raise ValueError(f"unknown setting(s) {unknown}; known: {list(SETTINGS)}")
    out = {"benchmark": "control", "protocol": protocol.to_dict(), "settings": []}
    for name in names:
        kwargs, desc = SETTINGS[name]
        t0 = time.perf_counter()
        res = run_setting(name, kwargs, protocol, desc)
        res.setdefault("time", round(time.perf_counter() - t0, 2))  # a tie setting times its own share of the fit
        out["settings"].append(res)
        _print_row(res, protocol, progress)
    for res in [*run_mushroom(protocol, mushroom, anchor_datasets, progress=progress),
                run_fqi(protocol, fqi, anchor_datasets)]:
        out["settings"].append(res)
        _print_row(res, protocol, progress)
    out.update(targets_and_figures(out["settings"]))
    return out


#: what the defaults should reach on data sets that chose nothing (lower bounds)
TARGETS = {"defaults_share_datasets_at_limit_min": 0.9, "defaults_share_episodes_at_limit_min": 0.9,
           "defaults_p10_of_medians_min": 450.0, "defaults_ahead_of_every_anchor": True}
#: the rows that count as anchors for ``defaults_ahead_of_every_anchor``
ANCHORS = ("mushroomrl-lspi", "fqi-extra-trees")


def targets_and_figures(rows: list[dict]) -> dict:
    """``{"targets": TARGETS, "figures": ...}`` of the ``defaults`` row (empty without one).

    Ahead of an anchor: more data sets at the limit, or as many and a larger share of episodes;
    an anchor that was skipped or ran on fewer data sets does not count.
    """
    by_name = {r["setting"]: r for r in rows if "skipped" not in r}
    d = by_name.get("defaults")
    if d is None:
        return {}
    anchors = [by_name[a] for a in ANCHORS if a in by_name and by_name[a]["n_datasets"] == d["n_datasets"]]
    ahead = all((d["datasets_at_limit"], d["share_episodes_at_limit"]) > (a["datasets_at_limit"],
                                                                         a["share_episodes_at_limit"])
                for a in anchors)
    figures = {"defaults_share_datasets_at_limit_min": d["share_datasets_at_limit"],
               "defaults_share_episodes_at_limit_min": d["share_episodes_at_limit"],
               "defaults_p10_of_medians_min": d["p10_of_medians"],
               "defaults_ahead_of_every_anchor": bool(ahead) if anchors else None}
    return {"targets": dict(TARGETS), "figures": figures}


def main(argv=None) -> int:
    from cvxlspi.cli import bench_parser
    from cvxlspi.fitting import atomic_path, check_output_path

    parser = bench_parser("control", __doc__)
    parser.add_argument("--quick", action="store_true", help="smoke run: 2 datasets, short episodes")
    parser.add_argument("--out", default="bench_control.json", help="JSON output (default: bench_control.json)")
    parser.add_argument("--n-datasets", type=int, default=None, help="number of datasets (default 10; quick 2)")
    parser.add_argument("--settings", default=None, help=f"comma-separated subset of {','.join(SETTINGS)}")
    parser.add_argument("--data-seed", type=int, default=None,
                        help="seed of the first data set (default 90001); choose settings on some seeds, report "
                             "on others")
    parser.add_argument("--with-mushroom", action="store_true",
                        help="also run MushroomRL's LSPI in its own venv (made once under the user cache directory)")
    parser.add_argument("--with-fqi", action="store_true",
                        help="also run fitted Q-iteration with extra trees (needs scikit-learn: the fqi extra)")
    parser.add_argument("--anchor-datasets", type=int, default=None,
                        help="run the anchors on the first K data sets only (default: all)")
    parser.add_argument("--role", default=None,
                        help="what the seeds are for, written to the JSON, e.g. 'choice: ...' or 'held-out: ...' "
                             "(choose settings on some seeds, report on others)")
    args = parser.parse_args(argv)
    if args.anchor_datasets is not None and args.anchor_datasets < 1:
        parser.error(f"--anchor-datasets must be >= 1, got {args.anchor_datasets}")
    protocol = ControlProtocol.quick() if args.quick else ControlProtocol()
    if args.n_datasets is not None:
        if args.n_datasets < 1:
            parser.error(f"--n-datasets must be >= 1, got {args.n_datasets}")
        protocol = dataclasses.replace(protocol, n_datasets=args.n_datasets)
    if args.data_seed is not None:
        if args.data_seed < 0:
            parser.error(f"--data-seed must be >= 0, got {args.data_seed}")
        protocol = dataclasses.replace(protocol, data_seed=args.data_seed)
    names = None if args.settings is None else [s.strip() for s in args.settings.split(",") if s.strip()]
    try:
        check_output_path(args.out, "--out")
    except ValueError as exc:
        parser.error(str(exc))
    try:
        out = run(protocol, names, mushroom=args.with_mushroom, fqi=args.with_fqi, anchor_datasets=args.anchor_datasets)
    except ValueError as exc:
        parser.error(str(exc))
    if args.role is not None:
        out = {"benchmark": out.pop("benchmark"), "role": args.role, **out}
    with atomic_path(args.out) as tmp, open(tmp, "w", encoding="utf-8") as fh:
        json.dump(out, fh, indent=1)
    print(f"wrote {args.out}")
    return 0
