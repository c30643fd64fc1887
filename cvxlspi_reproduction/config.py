r"""Frozen configurations of the thesis' experiments (chapter 6), one object per learning run.

A configuration says *what* is learned (environment, evaluation method, basis, regularizer,
solver, budgets); *which data* is a separate choice, the dataset index of a sweep task
(:mod:`cvxlspi_reproduction.sweep`). Every field has the value used by ``cvxlspi reproduce``
unless a grid overrides it, so a reader can follow one run from the defaults below.

Labels follow the thesis' figures and Table 6.1: ``None``, ``WL1`` (weighted square-root
LASSO, no parameter, docs/errata.md item 8), ``L1-λ`` (square-root LASSO (4.7), docs/errata.md item 26) and ``L2-λ``
(ridge), then the basis and its size.

References
----------
Thesis §6.1 (LQR), §6.2 (Cart-Pole), Table 6.1; docs/errata.md items 17, 23–26.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
from dataclasses import dataclass

from cvxlspi._validation import check_choice, check_int, check_real
from cvxlspi.model_selection import SELECT
from cvxlspi.vocabulary import EVALUATIONS, NEEDS_LAM, REGULARIZERS, SCALES, default_solver

__all__ = [
    "LQRConfig",
    "CartPoleConfig",
    "REGULARIZERS",
    "EVALUATIONS",
    "SCALES",
    "SCALE_FREE",
    "SELECT",
    "regularizer_label",
    "default_solver",
    "config_to_dict",
    "config_from_dict",
]

_METHOD = {"lstdq": "LSPI", "brm": "BRPI", "brm-double": "BRPI-DS"}
_REG_LABEL = {"none": "None", "wsqrt-lasso": "WL1", "sqrt-lasso": "L1", "ridge": "L2", "lasso": "Lasso"}


#: regularizers whose solution does not depend on ``scale`` (no λ; SPICE weights scale with the data)
SCALE_FREE = tuple(r for r in REGULARIZERS if r not in NEEDS_LAM)


def regularizer_label(regularizer: str, lam: float | str | None) -> str:
    """Thesis-style label: ``None``, ``WL1``, ``L1-0.01``, ``L2-0.1``, ``L2-cv``."""
    base = _REG_LABEL.get(regularizer, regularizer)
    if lam is None:
        return base
    return f"{base}-{lam}" if isinstance(lam, str) else f"{base}-{lam:g}"


#: the budget ``cd_sweeps="auto"`` gives ``cd`` at the thesis' λ scale (``scale="sum"``)
AUTO_SUM_CD_SWEEPS = 500


def resolved_cd_sweeps(cfg) -> int | None:
    """``cfg.cd_sweeps`` with ``"auto"`` resolved: :data:`AUTO_SUM_CD_SWEEPS` at ``scale="sum"``,
    no cap (``None``) at ``"mean"``."""
    if cfg.cd_sweeps == "auto":
        return AUTO_SUM_CD_SWEEPS if cfg.scale == "sum" else None
    return cfg.cd_sweeps


def _solver_options(cfg) -> dict | None:
    """Options passed to ``solvers.solve`` by every evaluation step of a configuration."""
    sweeps = resolved_cd_sweeps(cfg)
    if cfg.resolved_solver == "cd" and sweeps is not None:
        return {"max_iter": int(sweeps)}
    return None


def _check_options(options) -> None:
    """``lspi_options``: a tuple of ``(name, value)`` pairs, names of LSPI parameters no field sets."""
    from cvxlspi.policy_iteration import LSPI

    if not isinstance(options, tuple):
        raise TypeError(f"lspi_options must be a tuple of (name, value) pairs, got {type(options).__name__} "
                        f"{options!r}")
    allowed = sorted(set(inspect.signature(LSPI).parameters) - _LSPI_FIELDS)
    for pair in options:
        if not (isinstance(pair, tuple) and len(pair) == 2 and isinstance(pair[0], str)):
            raise TypeError(f"lspi_options must be a tuple of (name, value) pairs, got the item {pair!r}")
        if pair[0] not in allowed:
            raise ValueError(f"lspi_options names must be LSPI parameters that no field of the configuration "
                             f"sets, one of {allowed}, got {pair[0]!r}")
    names = [k for k, _ in options]
    if len(set(names)) != len(names):
        raise ValueError(f"lspi_options must name each parameter once, got {names}")


def _check_common(cfg) -> None:
    check_choice(cfg.evaluation, "evaluation", EVALUATIONS)
    check_choice(cfg.regularizer, "regularizer", REGULARIZERS)
    if cfg.regularizer not in NEEDS_LAM:
        if cfg.lam is not None:
            raise ValueError(f"lam must be None for regularizer={cfg.regularizer!r} (it has no parameter), got {cfg.lam!r}")
    elif cfg.lam is None:
        raise ValueError(f"lam is required for regularizer={cfg.regularizer!r} (a number > 0, 'auto' or 'cv'), got None")
    elif isinstance(cfg.lam, str):
        if cfg.lam not in ("auto", "cv"):
            raise ValueError(f"lam must be a number > 0, 'auto' (chosen by the policy's model return) or 'cv' "
                             f"(cross-validated at every step), got {cfg.lam!r}")
    else:
        check_real(cfg.lam, "lam", low=0.0, low_open=True)
    check_choice(cfg.scale, "scale", SCALES)
    check_choice(cfg.select, "select", SELECT)
    _check_options(cfg.lspi_options)
    if not isinstance(cfg.solver, str):
        raise TypeError(f"solver must be a str, got {type(cfg.solver).__name__}")
    check_real(cfg.gamma, "gamma", low=0.0, high=1.0, high_open=True)
    check_int(cfg.max_iter, "max_iter", minimum=1)
    if cfg.cd_sweeps is not None and not (isinstance(cfg.cd_sweeps, str) and cfg.cd_sweeps == "auto"):
        if isinstance(cfg.cd_sweeps, str):
            raise ValueError(f"cd_sweeps must be an int >= 1, None or 'auto', got {cfg.cd_sweeps!r}")
        check_int(cfg.cd_sweeps, "cd_sweeps", minimum=1)


#: LSPI parameters set by fields of the configurations (or by the task: basis, actions, seed)
_LSPI_FIELDS = {"basis", "gamma", "evaluation", "regularizer", "lam", "solver", "max_iter", "terminal",
                "solver_options", "scale", "select", "actions", "seed"}


class _ConfigIdentity:
    """Names shared by the run configurations: method, thesis-style label, solver, key."""

    @property
    def method(self) -> str:
        return _METHOD[self.evaluation]

    @property
    def label(self) -> str:
        """Thesis-style label, e.g. ``LSPI L2-0.01-RBF500`` or ``BRPI L1-0.01-Laplace802``.

        A ``select`` other than ``"last"`` and extra ``lspi_options`` are appended in brackets;
        ``scale`` is not part of the label (tables say which scale they show).
        """
        extra = ([] if self.select == "last" else [self.select]) + [f"{k}={v}" for k, v in self.lspi_options]
        tail = f" [{', '.join(extra)}]" if extra else ""
        return f"{self.method} {regularizer_label(self.regularizer, self.lam)}-{self.basis_label}{tail}"

    def lspi_kwargs(self) -> dict:
        """The keyword arguments of :class:`cvxlspi.LSPI` this configuration sets (all but basis)."""
        return dict(gamma=self.gamma, evaluation=self.evaluation, regularizer=self.regularizer, lam=self.lam,
                    solver=self.resolved_solver, max_iter=self.max_iter, solver_options=self.solver_options(),
                    scale=self.scale, select=self.select, **dict(self.lspi_options))

    @property
    def resolved_solver(self) -> str:
        return default_solver(self.regularizer) if self.solver == "auto" else self.solver

    def solver_options(self) -> dict | None:
        return _solver_options(self)

    @property
    def key(self) -> str:
        """Canonical identity (every field), used for seeds and for result tables."""
        return f"{self.env}:" + ",".join(f"{k}={v}" for k, v in config_to_dict(self).items() if k != "env")


@dataclass(frozen=True)
class LQRConfig(_ConfigIdentity):
    r"""One learning run on the 1-D LQR of thesis §6.1.

    :math:`s' = 0.9s + a + w`, :math:`\operatorname{Var} w = 0.01`, :math:`r = -(s^2 + a^2)`,
    :math:`\gamma = 0.99`; data: one trajectory of ``n_samples`` steps from :math:`s_0 = 0`
    with random actions :math:`a_t \sim \mathcal N(0, 1)` (docs/errata.md item 23).

    Parameters
    ----------
    evaluation : {"lstdq", "brm", "brm-double"}
        LSPI (LSTD-Q), BRPI (Bellman residual) or double-sampled BRM (docs/errata.md item 5).
    basis : {"quadratic", "rbf", "laplace"}
        Exact basis (1, s², a², sa) (eq. 6.3), Gaussian RBFs on [s, a] or Laplace functions.
    size : int
        RBF: number of centers (thesis 100/200/500; no constant feature, so the count is the
        label); Laplace: M (M² + 1 features: 26/101/401/901); ignored for "quadratic".
    regularizer, lam :
        ``"none"``/``"wsqrt-lasso"`` take ``lam=None``; ``"ridge"``/``"sqrt-lasso"``/``"lasso"`` a λ > 0
        or ``"cv"`` (chosen at every evaluation step by cross-validation by episode).
    solver : str
        ``"auto"`` = :func:`default_solver` (closed form for none/ridge, coordinate descent for
        the square-root LASSO family); any name of :func:`solvers.available_solvers`.
    gamma : float, default 0.99
    n_samples : int, default 2000
    max_iter : int, default 20
        Cap on policy-iteration steps (non-convergence is reported, not hidden).
    n_actions : int, default 201
        Greedy step over a uniform grid of ``n_actions`` in ``[action_low, action_high]``
        (thesis §6.1.2: 201 points in [−3, 3]); the quadratic basis uses its closed form.
    rbf_low, rbf_high : tuple
        Box of the uniform RBF centers over (s, a) (thesis: [−8, 8] × [−4, 4]).
    rbf_width_factor : float, default 1.0
        RBF width per dimension = factor × (box side) / n_centers^{1/2}, the typical spacing of
        the centers (the thesis gives no width; ``GaussianRBF.uniform``'s default at factor 1).
    cd_sweeps : int, None or "auto", default None
        Budget of work units (sweeps, active-set steps) per evaluation step for solver "cd"
        (its ``max_iter``); ``None``: the solver's own budget, within which every LQR step of
        the reproduction certifies; ``"auto"``: 500 at ``scale="sum"``, none at ``"mean"``.
        Steps that hit a budget keep status ``max_iter`` and are counted in the tables
        (``inexact``).
    scale : {"mean", "sum"}, default "mean"
        What λ acts on: the per-sample means (A = ΦᵀC/N, our default) or the thesis' unnormalised
        sums (A = ΦᵀC). A λ at ``"sum"`` is the same penalty as
        :func:`cvxlspi.model_selection.lam_factor` ⁻¹ × λ at ``"mean"``: λ/N² (LSTD-Q) or λ/N (BRM)
        for ridge/lasso, λ/N or λ/√N for the square-root LASSO, so the thesis' L2-0.01 is a far
        weaker penalty than ours at ``"mean"``. ``"none"`` and ``"wsqrt-lasso"`` do
        not depend on it (:data:`SCALE_FREE`).
    select : {"last", "average", "best-residual"}, default "last"
        The iterate returned when policy iteration cycles or stops at ``max_iter``
        (:class:`cvxlspi.LSPI`'s ``select``).
    lspi_options : tuple of (str, object) pairs, default ()
        Further :class:`cvxlspi.LSPI` keyword arguments (names no field sets), so a new
        estimator option is one configuration entry; part of the key and of the label.
    """

    evaluation: str = "lstdq"
    basis: str = "quadratic"
    size: int = 0
    regularizer: str = "none"
    lam: float | str | None = None
    solver: str = "auto"
    gamma: float = 0.99
    n_samples: int = 2000
    max_iter: int = 20
    n_actions: int = 201
    action_low: float = -3.0
    action_high: float = 3.0
    rbf_low: tuple = (-8.0, -4.0)
    rbf_high: tuple = (8.0, 4.0)
    rbf_width_factor: float = 1.0
    cd_sweeps: int | str | None = None
    scale: str = "mean"
    select: str = "last"
    lspi_options: tuple = ()

    env = "lqr"

    def __post_init__(self):
        _check_common(self)
        check_choice(self.basis, "basis", ("quadratic", "rbf", "laplace"))
        if self.basis != "quadratic":
            check_int(self.size, "size", minimum=1)
        check_int(self.n_samples, "n_samples", minimum=2)
        check_int(self.n_actions, "n_actions", minimum=2)
        check_real(self.rbf_width_factor, "rbf_width_factor", low=0.0, low_open=True)
        if not self.action_low < self.action_high:
            raise ValueError(f"action_low must be < action_high, got {self.action_low} and {self.action_high}")

    @property
    def n_features(self) -> int:
        if self.basis == "quadratic":
            return 4
        if self.basis == "rbf":
            return self.size
        return self.size**2 + 1

    @property
    def basis_label(self) -> str:
        return {"quadratic": "quadratic", "rbf": f"RBF{self.size}", "laplace": f"Laplace{self.n_features}"}[self.basis]



@dataclass(frozen=True)
class CartPoleConfig(_ConfigIdentity):
    r"""One learning run on Cart-Pole balancing (thesis §6.2, docs/errata.md item 25).

    ``cvxlspi/CartPoleBalance-v0``: state :math:`s = [\theta, \dot\theta]`, two actions,
    reward :math:`-\theta^2`; data: ``n_episodes`` episodes of the uniformly random policy.

    Parameters
    ----------
    evaluation, regularizer, lam, solver, max_iter :
        As in :class:`LQRConfig`.
    basis : {"rbf", "laplace"}
        State basis inside :class:`~cvxlspi.bases.ActionBlocks` (one block per action).
    size : int
        Number of **features** as in Table 6.1: RBF 200/400/800 (= 2 × 100/200/400 centers,
        no constant), Laplace 202/802 (= 2 × (M² + 1), M = 10/20; docs/errata.md item 17).
    gamma : float, default 0.95
        Not given by the thesis (docs/errata.md item 26); 0.95 as in Lagoudakis & Parr's pendulum.
    terminal : {"bootstrap", "zero"}, default "bootstrap"
        ``"zero"``: the standard Q(terminal) = 0 (terminated rows of Φ' are zero).
        ``"bootstrap"``: treat terminations like time limits (bootstrap from the post-failure
        state). With r = −θ² ≤ 0, zeroing makes failing early attractive (docs/errata.md item 26).
        The choice decides the thesis' BRPI WL1-Laplace802: bootstrapped it falls in about 10 steps,
        with ``"zero"`` it balances (``cartpole.READINGS``; docs/comparison.md).
    n_episodes : int, default 200
    n_test : int, default 10
        Greedy test episodes per learned policy (seeded, the same for every configuration).
    test_steps : int, default 500
        Episode limit of the test (CartPole-v1's); success at 200 (thesis) and 500 reported.
    rbf_width_factor : float, default 1.0
        Centers uniform in the box 1.1 × max|s| of the batch (as the Laplace bounds), width
        per dimension = factor × box side / n_centers^{1/2}.
    cd_sweeps : int, None or "auto", default "auto"
        As in :class:`LQRConfig`: no cap at ``scale="mean"``, 500 at ``"sum"``. Measured
        on Laplace802 with the sqrt-LASSO at λ = 0.001 (the active set compiled): at
        ``scale="mean"`` a cap would only cost exactness — uncapped, BRPI certifies every step
        (2.8–3.5 s a fit, two data sets; capped at 500: 2 ``max_iter`` steps each) and LSTD-Q keeps 2
        ``optimal_inaccurate`` steps at the certificate's rounding floor (1.3–2.4 s; capped: 4
        inexact, 1.9 s). At ``scale="sum"`` the steps are nearly interpolating and
        rank-deficient (λ/λmax ≈ 5e-5, ‖r*‖/‖b‖ ≈ 1e-4, rank of AᵀA ≈ 690 of 802): uncapped,
        BRPI ends every step ``optimal_inaccurate`` (6.6 s a fit) and LSTD-Q every step
        ``max_iter`` after 99 s a fit (capped: 2.7 and 3.1 s), where Clarabel reports
        ``optimal_inaccurate`` too. On the whole ``reproduce cartpole --scale mean``, no cap
        leaves no ``cd`` step at ``max_iter`` (16 ``optimal_inaccurate`` at the floor; 39 inexact
        steps capped at 500) for 2% more time. ``None`` removes the cap at both scales.
    scale, select, lspi_options :
        As in :class:`LQRConfig`.
    """

    evaluation: str = "brm"
    basis: str = "laplace"
    size: int = 202
    regularizer: str = "none"
    lam: float | str | None = None
    solver: str = "auto"
    gamma: float = 0.95
    terminal: str = "bootstrap"
    n_episodes: int = 200
    max_iter: int = 20
    n_test: int = 10
    test_steps: int = 500
    rbf_width_factor: float = 1.0
    cd_sweeps: int | str | None = "auto"
    scale: str = "mean"
    select: str = "last"
    lspi_options: tuple = ()

    env = "cartpole"

    def __post_init__(self):
        _check_common(self)
        check_choice(self.basis, "basis", ("rbf", "laplace"))
        check_choice(self.terminal, "terminal", ("bootstrap", "zero"))
        check_int(self.size, "size", minimum=2)
        if self.basis == "laplace":
            M = math.isqrt(self.size // 2 - 1) if self.size >= 4 else 0
            if self.size % 2 or M < 1 or 2 * (M * M + 1) != self.size:
                raise ValueError(f"size must be 2*(M**2 + 1) for a Laplace basis (e.g. 202, 802), got {self.size}")
        elif self.size % 2:
            raise ValueError(f"size must be even for an RBF basis (2 actions × centers), got {self.size}")
        check_int(self.n_episodes, "n_episodes", minimum=1)
        check_int(self.n_test, "n_test", minimum=1)
        check_int(self.test_steps, "test_steps", minimum=1)
        check_real(self.rbf_width_factor, "rbf_width_factor", low=0.0, low_open=True)

    @property
    def M(self) -> int:
        """Laplace resolution: size = 2 (M² + 1)."""
        return math.isqrt(self.size // 2 - 1)

    @property
    def n_centers(self) -> int:
        """RBF centers per action block."""
        return self.size // 2

    @property
    def n_features(self) -> int:
        return self.size

    @property
    def basis_label(self) -> str:
        return f"{'RBF' if self.basis == 'rbf' else 'Laplace'}{self.size}"



_CONFIGS = {"lqr": LQRConfig, "cartpole": CartPoleConfig}


def config_to_dict(cfg) -> dict:
    """JSON-able dict of a configuration, with ``env`` first."""
    d = {"env": cfg.env}
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        d[f.name] = [list(x) if isinstance(x, tuple) else x for x in v] if isinstance(v, tuple) else v
    return d


def config_from_dict(d: dict):
    """Inverse of :func:`config_to_dict` (validates through the dataclass)."""
    if not isinstance(d, dict):
        raise TypeError(f"config must be a dict, got {type(d).__name__}")
    d = dict(d)
    env = d.pop("env", None)
    if env not in _CONFIGS:
        raise ValueError(f"config['env'] must be one of {tuple(_CONFIGS)}, got {env!r}")
    cls = _CONFIGS[env]
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise ValueError(f"unknown fields for env={env!r}: {unknown}; expected a subset of {sorted(names)}")
    for k in ("rbf_low", "rbf_high"):
        if k in d and isinstance(d[k], list):
            d[k] = tuple(d[k])
    if isinstance(d.get("lspi_options"), list):
        d["lspi_options"] = tuple(tuple(x) if isinstance(x, list) else x for x in d["lspi_options"])
    return cls(**d)
