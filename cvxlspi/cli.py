"""The ``cvxlspi`` command line (also ``python -m cvxlspi``).

::

    cvxlspi reproduce [lqr|cartpole|all] [--quick] [--out DIR] [--n-jobs N] [--scale both|mean|sum]
                      [--backend loky|dask] [--scheduler ADDRESS] [--seed S]
    cvxlspi run --env lqr --evaluation lstdq --basis quadratic --regularizer none --solver closed-form
                [--scale mean|sum] [--select auto|last|average|best-residual|model-return|joint]
    cvxlspi run --env CartPole-v1                      # any gymnasium id: collect, fit, evaluate
    cvxlspi collect --env CartPole-v1 --episodes 200 [--exploring-starts] [--seed S] --out batch.npz
    cvxlspi fit --data batch.npz|minari:DATASET_ID [--basis fourier:3] [--regularizer ridge] [--lam 1e-3]
                [--out model.json]
    cvxlspi fit --env CartPole-v1 [--steps 30000] ...  # collect, then fit
    cvxlspi evaluate model.json --env CartPole-v1 --episodes 20 --seed 0
    cvxlspi bench solvers|pi|tasks|control [--quick] [--out FILE]
    cvxlspi --version

Usage errors exit with status 2 and one line on stderr; Ctrl-C exits with 130 and one line.
Every output file is checked before the work starts (a temporary file is created where it
will go) and written atomically (beside the target, then renamed), so an interrupted command
leaves no partial output that looks complete.
"""

from __future__ import annotations

import argparse
import difflib
import json
import pathlib
import re
import sys
import time

from cvxlspi import vocabulary as _vocab
from cvxlspi.transitions import EXPLORING_HORIZONS as ENV_HORIZONS
from cvxlspi.vocabulary import SCHEDULER_TIMEOUT


def _version() -> str:
    from . import __version__

    return __version__


#: the names accepted by ``--evaluation``, ``--regularizer``, ``--terminal``, ``--scale``, ``--select``
_VOCABULARY = {"evaluation": _vocab.EVALUATIONS, "regularizer": _vocab.REGULARIZERS, "terminal": _vocab.TERMINALS,
               "scale": _vocab.SCALES, "select": _vocab.SELECT}
#: the thesis' experiments of ``run --env`` (any other value is a gymnasium id)
THESIS_ENVS = ("lqr", "cartpole")
#: defaults of ``run``/``fit --env ID`` on a gymnasium task
ENV_DEFAULTS = {"steps": 30000, "horizon": 1, "test_episodes": 20, "test_seed_offset": 1000, "regularizer": "none"}


class ArgumentParser(argparse.ArgumentParser):
    """argparse with one-line usage errors: ``PROG: error: MESSAGE (see 'PROG --help')``, exit 2."""

    def error(self, message):  # noqa: D102 - argparse's hook
        message = " ".join(str(message).split())
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def plain_text(doc: str) -> str:
    """Docstring text without reStructuredText markup (``code``, :role:`~a.b`, **bold**), for help texts."""
    doc = re.sub(r":[a-z]+:`~?(?:[\w.]*\.)?([^`]+)`", r"\1", doc)
    doc = doc.replace("``", "").replace("**", "")
    return re.sub(r"(?<![\w`])`([^`]+)`", r"\1", doc)


def bench_parser(name: str, doc: str) -> ArgumentParser:
    """The parser of ``cvxlspi bench NAME``: that prog, and the module docstring's first paragraph as plain text."""
    first = doc.strip().split("\n\n")[0]
    return ArgumentParser(prog=f"cvxlspi bench {name}", description=" ".join(plain_text(first).split()))


def _choice(name: str, choices=None):
    """argparse type of a vocabulary option: the name, or a message with the close match."""
    choices = tuple(choices if choices is not None else _VOCABULARY[name])

    def parse(text: str) -> str:
        value = text.strip()
        if value in choices:
            return value
        close = difflib.get_close_matches(value, choices, n=1, cutoff=0.6)
        raise argparse.ArgumentTypeError(f"must be one of {', '.join(choices)}, got {text!r}"
                                         + (f"; did you mean {close[0]!r}?" if close else ""))

    parse.__name__ = name  # argparse names the type in some messages
    return parse


def _solver(text: str) -> str:
    """argparse type of ``--solver``: a registered solver, ``auto`` or ``cvxpy:NAME``, with the close match."""
    value = text.strip()
    if value.startswith("cvxpy:"):
        return value
    import solvers

    return _choice("solver", ["auto", *solvers.available_solvers()])(value)


def _int_type(minimum: int, expected: str):
    """An argparse type: an int >= ``minimum``, else the error ``must be EXPECTED, got ...``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {expected}, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be {expected}, got {value}")
        return value

    return parse


#: counts (``--episodes``, ``--steps``, ``--max-iter``)
_positive = _int_type(1, "an int >= 1")
#: ``--seed`` (numpy seeds cannot be negative)
_seed = _int_type(0, "a non-negative int")


#: argparse type of the seeds of the benchmarks (``--seed``): an int >= 0
seed_type = _seed


def _fit_lam(text: str):
    """argparse type of ``--lam``: a finite number >= 0, ``auto`` or ``cv``."""
    word = text.strip().lower()
    if word in ("auto", "cv"):
        return word
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (value >= 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, 'auto' or 'cv', got {text!r}")
    return value


#: ``cvxlspi bench WHAT``: the module whose ``main(argv)`` runs each benchmark (one line per benchmark)
BENCHMARKS = {
    "solvers": "cvxlspi_bench.solve",          # cd vs Clarabel/OSQP/Gram floor
    "pi": "cvxlspi_bench.pi",               # LSPI/BRPI fit times, separable greedy step
    "tasks": "cvxlspi_bench.tasks",      # CartPole-v1, MountainCar-v0, Acrobot-v1 (vs MushroomRL if installed)
    "control": "cvxlspi_bench.control",  # Cart-Pole protocol: datasets/episodes balanced 500 steps
}


def _add_collect_options(p, *, required: bool) -> None:
    """The data options of ``collect``, and of ``fit``/``run`` with a gymnasium ``--env``."""
    g = p.add_argument_group("data collection" + ("" if required else " (with a gymnasium --env)"))
    size = g.add_mutually_exclusive_group(required=required)
    size.add_argument("--episodes", type=_positive, default=None, help="number of episodes to record")
    size.add_argument("--steps", type=_positive, default=None,
                      help="number of transitions to record" + ("" if required else
                                                              f" (default: {ENV_DEFAULTS['steps']})"))
    g.add_argument("--exploring-starts", action=argparse.BooleanOptionalAction, default=None,
                   help="start every episode from a state drawn uniformly over the state space (classic-control "
                        "tasks and envs whose state is their bounded observation)"
                        + ("" if required else "; default: on where the env supports it"))
    g.add_argument("--horizon", type=_positive, default=None,
                   help="steps per exploring start (1: one-step samples); default: until the episode ends"
                        + ("" if required else f", or {ENV_DEFAULTS['horizon']} with the default exploring starts "
                                               f"({', '.join(f'{k}: {v}' for k, v in ENV_HORIZONS.items())})"))


def _add_fit_options(p, *, thesis: bool) -> None:
    """The fit options shared by ``fit`` and ``run`` (``thesis``: run's defaults depend on the env)."""
    p.add_argument("--evaluation", type=_choice("evaluation"), default="lstdq",
                   help="lstdq | brm | brm-double (default: lstdq)")
    p.add_argument("--basis", default=None,
                   help="laplace:M | rbf:N | fourier:ORDER[:K] | quadratic | auto (default: "
                        + ("quadratic for lqr, laplace:10 for cartpole, auto for a gymnasium id)" if thesis else
                           "auto: a Fourier basis chosen from the observation dimension)"))
    p.add_argument("--regularizer", type=_choice("regularizer"), default=None,
                   help="none | ridge | lasso | sqrt-lasso | wsqrt-lasso (default: "
                        + ("none" if thesis else "ridge with --data, none with --env (a batch collected here, as "
                                                 "cvxlspi bench tasks)") + ")")
    p.add_argument("--lam", type=_fit_lam, default=None,
                   help="regularization weight; 'auto': chosen by the learned policy's return in a model of the "
                        "batch (the default of ridge/lasso/sqrt-lasso); 'cv': cross-validated at every step")
    p.add_argument("--solver", type=_solver, default=None,
                   help="solver name or cvxpy:NAME (default: closed form for none/ridge, cd otherwise)")
    p.add_argument("--gamma", type=float, default=None,
                   help="discount (default: " + ("0.99 LQR, 0.95 CartPole, 0.99 a gymnasium id)" if thesis else
                                                 "0.99)"))
    p.add_argument("--terminal", type=_choice("terminal"), default="zero",
                   help="zero | bootstrap: next-state features at termination (default: zero, terminated "
                        "transitions do not bootstrap, as in LSPI)")
    p.add_argument("--max-iter", type=_positive, default=20, help="policy-iteration cap (default: 20)")


def _parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(
        prog="cvxlspi",
        description="Regularized least-squares policy iteration: reproduce the thesis, collect a batch from any "
                    "gymnasium task, fit it, evaluate the policy, benchmark.",
    )
    parser.add_argument("--version", action="version", version=f"cvxlspi {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="{reproduce,run,collect,fit,evaluate,bench}")

    rep = sub.add_parser("reproduce", help="regenerate the figures and tables of thesis chapter 6")
    rep.add_argument("which", nargs="?", default="all", choices=["lqr", "cartpole", "all"])
    rep.add_argument("--quick", action="store_true", help="reduced budgets (same outputs)")
    rep.add_argument("--out", default="results", help="output directory (default: results/)")
    rep.add_argument("--n-jobs", type=int, default=1,
                     help="parallel workers for the sweeps, at most the CPU count; -1 = all CPUs (default: 1)")
    rep.add_argument("--backend", default="loky", choices=["loky", "dask"], help="joblib backend (default: loky)")
    rep.add_argument("--scheduler", default=None,
                     help=f"dask scheduler address, e.g. tcp://127.0.0.1:8786 (must answer within "
                          f"{SCHEDULER_TIMEOUT:g} s)")
    rep.add_argument("--seed", type=_seed, default=0, help="base seed, >= 0 (default: 0)")
    rep.add_argument("--no-progress", action="store_true", help="hide progress bars")
    rep.add_argument("--scale", default=None, choices=["both", "mean", "sum"],
                     help="λ scale of the Cart-Pole Table 6.1 / Fig 6.6 grids: mean (per-sample, ours), sum (the "
                          "thesis' unnormalised A) or both (default; comparison.md says which agrees better). "
                          "The LQR part runs at mean")

    run = sub.add_parser("run", help="fit one configuration and print a summary (the thesis' lqr/cartpole, or any "
                                     "gymnasium id: collect, fit, evaluate)")
    run.add_argument("--env", default="lqr",
                     help="lqr | cartpole (the thesis' experiments) or a registered gymnasium id such as "
                          "CartPole-v1 (default: lqr)")
    _add_fit_options(run, thesis=True)
    run.add_argument("--scale", type=_choice("scale"), default=None,
                     help="mean | sum: λ acts on per-sample means (default) or on the thesis' unnormalised sums")
    run.add_argument("--select", type=_choice("select"), default=None,
                     help="auto | last | average | best-residual | model-return | joint: the iterate returned without "
                          "convergence (default: last, as in the thesis)")
    run.add_argument("--seed", type=_seed, default=0, help="seed of data collection and evaluation, >= 0 (default: 0)")
    run.add_argument("--save", default=None, help="write the fitted model and summary as JSON to this path")
    _add_collect_options(run, required=False)
    ev_group = run.add_argument_group("evaluation (with a gymnasium --env)")
    ev_group.add_argument("--test-episodes", type=_positive, default=None,
                          help=f"test episodes (default: {ENV_DEFAULTS['test_episodes']}), reset with seeds "
                               f"seed + {ENV_DEFAULTS['test_seed_offset']} + k")
    ev_group.add_argument("--max-steps", type=_positive, default=None,
                          help="cap per test episode (needed for envs without a time limit)")

    col = sub.add_parser("collect", help="record random-action transitions of a gymnasium task as a batch (.npz)")
    col.add_argument("--env", required=True, help="gymnasium id, e.g. CartPole-v1 or Pendulum-v1")
    _add_collect_options(col, required=True)
    col.add_argument("--seed", type=_seed, default=0, help="seed of the env, the actions and the starts (default: 0)")
    col.add_argument("--out", default="batch.npz", help="output batch (default: batch.npz)")

    fit = sub.add_parser("fit", help="fit LSPI/BRPI on a batch (.npz or a Minari dataset) or on a gymnasium task")
    source = fit.add_mutually_exclusive_group(required=True)
    source.add_argument("--data", help="batch.npz (Transitions.save, cvxlspi collect) or minari:DATASET_ID")
    source.add_argument("--env", help="a gymnasium id: collect a batch (see the collection options), then fit")
    _add_fit_options(fit, thesis=False)
    fit.add_argument("--seed", type=_seed, default=0, help="seed of the RBF centers and of the collection (default: 0)")
    fit.add_argument("--out", default="model.json", help="model JSON; the history plot goes next to it (.png)")
    fit.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    _add_collect_options(fit, required=False)

    ev = sub.add_parser("evaluate", help="roll a saved policy out in a gymnasium environment")
    ev.add_argument("model", help="model JSON written by `cvxlspi fit` (or LSPI.save)")
    ev.add_argument("--env", required=True, help="gymnasium id, e.g. CartPole-v1 or cvxlspi/CartPoleBalance-v0")
    ev.add_argument("--episodes", type=_positive, default=10, help="test episodes (default: 10)")
    ev.add_argument("--seed", type=_seed, default=0, help="seed of the first episode (default: 0)")
    ev.add_argument("--max-steps", type=_positive, default=None,
                    help="cap per episode (needed for envs without a limit)")
    ev.add_argument("--json", default=None, help="also write the result to this JSON file")

    bench = sub.add_parser("bench", help="benchmarks (JSON output, ratios measured side by side)")
    bench.add_argument("what", type=_choice("benchmark", sorted(BENCHMARKS)),
                       help="which benchmark: " + ", ".join(sorted(BENCHMARKS)))
    bench.add_argument(
        "options", nargs=argparse.REMAINDER,
        help="forwarded to the benchmark, e.g. --quick, --out FILE.json (see `cvxlspi bench solvers --help`)",
    )
    return parser


def _subparser(parser: argparse.ArgumentParser, name: str) -> argparse.ArgumentParser:
    """The parser of one sub-command (its ``error`` prints that command's usage)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action.choices[name]
    raise KeyError(name)  # pragma: no cover


def _reproduce(args, parser) -> int:
    from cvxlspi_reproduction.reproduce import check_reproduce_options, reproduce

    options = dict(which=args.which, quick=args.quick, out=args.out, n_jobs=args.n_jobs, backend=args.backend,
                   scheduler=args.scheduler, seed=args.seed, scale=args.scale)
    try:  # usage errors before anything runs: exit 2 with the named message
        check_reproduce_options(**options, scheduler_timeout=SCHEDULER_TIMEOUT)
    except (TypeError, ValueError, ImportError) as exc:
        parser.error(_cli_names(str(exc)))
    t0 = time.perf_counter()
    result = reproduce(**options, progress=not args.no_progress)
    print(
        f"cvxlspi reproduce {args.which}{' --quick' if args.quick else ''}: wrote {len(result['files'])} files "
        f"to {result['out']} in {time.perf_counter() - t0:.1f} s; thesis vs ours: "
        f"{pathlib.Path(result['out']) / 'comparison.md'}"
    )
    return 0


#: ``run`` options that only apply to a gymnasium ``--env`` (collection and test episodes)
_ENV_ONLY = ("episodes", "steps", "exploring_starts", "horizon", "test_episodes", "max_steps")


def _run(args, parser) -> int:
    if args.env not in THESIS_ENVS:
        return _run_env(args, parser)
    from cvxlspi_reproduction.reproduce import run_one

    given = [k for k in _ENV_ONLY if getattr(args, k) is not None]
    if given:
        parser.error(f"--{given[0].replace('_', '-')} applies to a gymnasium --env id; --env {args.env} is the "
                     f"thesis' experiment with its own data protocol")
    options = {k: v for k, v in vars(args).items() if k not in ("command", "save", *_ENV_ONLY)}
    if options["basis"] is None:
        options["basis"] = "quadratic" if args.env == "lqr" else "laplace:10"
    try:
        if args.save is not None:
            from .fitting import check_output_path

            check_output_path(args.save, "save")
        summary = run_one(options, save=args.save)
    except (TypeError, ValueError) as exc:
        parser.error(_cli_names(str(exc)))
    print(json.dumps(summary, indent=2, default=str))
    return 0


def _env_and_batch(args, parser):
    """``--env ID`` of collect/fit/run: check the id and the options, then record the batch.

    Returns ``(env, info, collect keyword arguments, collect)``; ``info`` says how the batch is collected.
    """
    import numpy as np
    from gymnasium import spaces

    from .fitting import check_env_id
    from .transitions import collect, exploring_box

    try:
        env = check_env_id(args.env)
    except ValueError as exc:
        parser.error(_cli_names(str(exc)))
    explicit = args.command == "collect"
    episodes, steps = args.episodes, args.steps
    if not explicit and episodes is None and steps is None:
        steps = ENV_DEFAULTS["steps"]
    starts = args.exploring_starts
    if starts is None and not explicit:  # on where the env supports it
        env.reset(seed=0)
        try:
            exploring_box(env)
            starts = True
        except ValueError:
            starts = False
    starts = bool(starts)
    horizon = args.horizon
    if horizon is None and starts and not explicit and args.exploring_starts is None:
        horizon = ENV_HORIZONS.get(args.env, ENV_DEFAULTS["horizon"])
    if horizon is not None and not starts:
        parser.error(f"--horizon {horizon} is the length of an exploring start's segment; it needs --exploring-starts")
    if starts:
        env.reset(seed=0)
        try:
            exploring_box(env)
        except ValueError as exc:
            parser.error(f"--exploring-starts: {exc}")
    act = env.action_space
    bounded = isinstance(act, spaces.Box) and bool(np.all(np.isfinite(act.low)) and np.all(np.isfinite(act.high)))
    noise = "uniform" if bounded else "normal"
    info = {"env": args.env, "episodes": episodes, "steps": steps, "exploring_starts": starts, "horizon": horizon,
            "actions": "uniform in the Box bounds" if bounded else (
                "uniform" if isinstance(act, spaces.Discrete) else "N(0, I) clipped to the Box"),
            "seed": args.seed}
    return env, info, dict(n_steps=steps, n_episodes=episodes, seed=args.seed, exploring_starts=starts,
                           horizon=horizon, action_noise=noise), collect


def _collect_batch(args, parser):
    env, info, kwargs, collect = _env_and_batch(args, parser)
    t0 = time.perf_counter()
    try:
        batch = collect(env, **kwargs)
    except (TypeError, ValueError) as exc:
        parser.error(_cli_names(str(exc)))
    finally:
        env.close()
    info["n_transitions"] = len(batch)
    info["time_s"] = round(time.perf_counter() - t0, 3)
    return batch, info


def _collect(args, parser) -> int:
    from .fitting import check_output_path

    out = args.out if str(args.out).endswith(".npz") else str(args.out) + ".npz"
    try:
        check_output_path(out, "out")
    except (TypeError, ValueError) as exc:
        parser.error(_cli_names(str(exc)))
    batch, info = _collect_batch(args, parser)
    path = batch.save(out)
    starts = ""
    if info["exploring_starts"]:
        starts = ", exploring starts" + ("" if info["horizon"] is None else f" of {info['horizon']} step(s)")
    print(f"cvxlspi collect: {len(batch)} transitions of {args.env} in {info['time_s']:.1f} s "
          f"(actions {info['actions']}{starts})")
    print(batch.summary())
    print(f"  batch: {path}")
    return 0


def _fit_options(args, env=None) -> dict:
    """The keyword arguments of :func:`cvxlspi.fitting.fit_batch` from the parsed fit options.

    The regularizer defaults to LSPI's ridge with ``lam="auto"`` on a given batch, and to none on
    a batch collected here from ``--env`` (as ``cvxlspi bench tasks``: 30000 exploring samples over
    at most a few hundred features need no penalty, and the λ search costs several fits).
    """
    from .fitting import env_action_grid

    regularizer = args.regularizer or ("ridge" if env is None else ENV_DEFAULTS["regularizer"])
    return dict(basis=args.basis or "auto", evaluation=args.evaluation, regularizer=regularizer,
                lam="auto" if args.lam is None else args.lam, gamma=0.99 if args.gamma is None else args.gamma,
                solver=args.solver, max_iter=args.max_iter, terminal=args.terminal,
                actions=None if env is None else env_action_grid(env.action_space))


def _fit(args, parser) -> int:
    from .fitting import check_output_path, fit_batch, plot_history, save_model
    from .io import load_batch

    try:
        out = check_output_path(args.out, "out")
        check_output_path(out.with_suffix(".png"), "out")
        if args.data is not None:
            given = [k for k in ("episodes", "steps", "exploring_starts", "horizon") if getattr(args, k) is not None]
            if given:
                raise ValueError(f"--{given[0].replace('_', '-')} is a collection option: it applies with --env, "
                                 f"not with --data")
            batch = load_batch(args.data)
    except (TypeError, ValueError, ImportError, OSError) as exc:
        parser.error(_cli_names(str(exc)))
    env, info = None, None
    if args.env is not None:
        import gymnasium as gym

        batch, info = _collect_batch(args, parser)
        env = gym.make(args.env)
    try:
        options = _fit_options(args, env)
        model, summary = fit_batch(batch, **options, seed=args.seed, progress=not args.no_progress)
    except (TypeError, ValueError) as exc:  # bad options, or a basis that does not match the data
        parser.error(_cli_names(str(exc)))
    summary["data"] = args.data if info is None else {"collected": info}
    save_model(model, out, summary)
    png = plot_history(model, out.with_suffix(".png"))
    t = summary["time_s"]
    state = "converged" if summary["converged"] else ("policy cycle" if summary["cycle"] else summary["stop_reason"])
    print(f"cvxlspi fit: {summary['n_transitions']} transitions, {summary['n_features']} features "
          f"({summary['basis']}), {options['evaluation']} + {options['regularizer']}: {summary['iterations']} "
          f"iterations, {state}; time {t['total']:.2f} s (features {t['features']:.2f}, solve {t['solve']:.2f}, "
          f"greedy {t['greedy']:.2f})")
    print(f"  model: {out}\n  history plot: {png}")
    return 0


def _run_env(args, parser) -> int:
    """``run --env ID`` for a gymnasium id: collect, fit and evaluate with the defaults of ENV_DEFAULTS."""
    from .fitting import check_output_path, evaluate_model, fit_batch, save_model

    for name in ("scale", "select"):
        if getattr(args, name) is not None:
            parser.error(f"--{name} is an option of the thesis' experiments (--env lqr|cartpole); "
                         f"with a gymnasium id use the defaults")
    try:
        if args.save is not None:
            check_output_path(args.save, "save")
    except (TypeError, ValueError) as exc:
        parser.error(_cli_names(str(exc)))
    from .fitting import check_env_id

    try:
        env = check_env_id(args.env)
    except ValueError as exc:
        parser.error(_cli_names(str(exc)))
    limit = getattr(env.spec, "max_episode_steps", None)
    if limit is None and args.max_steps is None:  # before the work, not after it
        parser.error(f"--env {args.env!r} has no time limit, so test episodes could run for ever; pass --max-steps")
    batch, info = _collect_batch(args, parser)
    try:
        options = _fit_options(args, env)
        model, summary = fit_batch(batch, **options, seed=args.seed)
    except (TypeError, ValueError) as exc:
        parser.error(_cli_names(str(exc)))
    episodes = args.test_episodes or ENV_DEFAULTS["test_episodes"]
    test_seed = args.seed + ENV_DEFAULTS["test_seed_offset"]
    t0 = time.perf_counter()
    result = evaluate_model(model, args.env, episodes=episodes, seed=test_seed, max_steps=args.max_steps)
    result["time_s"] = round(time.perf_counter() - t0, 3)
    summary["data"] = {"collected": info}
    out = {"env": args.env, "data": info,
           "fit": {k: v for k, v in summary.items() if k != "data"},
           "test": {k: v for k, v in result.items() if k not in ("lengths", "returns")}}
    if args.save is not None:
        save_model(model, args.save, {**summary, "test": out["test"]})
        out["saved"] = str(args.save)
    print(json.dumps(out, indent=2, default=str))
    return 0


def _evaluate(args, parser) -> int:
    from .fitting import atomic_path, check_output_path, evaluate_model, load_model

    try:
        if args.json is not None:  # before the roll-outs, so that they are not lost
            check_output_path(args.json, "json")
        model = load_model(args.model)
        result = evaluate_model(model, args.env, episodes=args.episodes, seed=args.seed, max_steps=args.max_steps)
    except (TypeError, ValueError) as exc:
        parser.error(_cli_names(str(exc)))
    if args.json is not None:
        with atomic_path(args.json) as tmp:
            tmp.write_text(json.dumps(result, indent=1), encoding="utf-8")
    short = {k: v for k, v in result.items() if k not in ("lengths", "returns")}
    print(json.dumps(short))
    print(f"{'':12}{'mean':>10}{'median':>10}{'min':>10}{'max':>10}")
    L = result["lengths"]
    print(f"{'steps':12}{result['mean_steps']:10.1f}{result['median_steps']:10.1f}{min(L):10d}{max(L):10d}")
    R = result["returns"]
    print(f"{'return':12}{result['mean_return']:10.4g}{result['median_return']:10.4g}{min(R):10.4g}{max(R):10.4g}")
    print(f"{result['episodes']} episodes of {result['env']} (seed {result['seed']}), "
          f"{result['terminated']} terminated")
    return 0


def _bench(args, parser) -> int:
    import importlib

    bench_main = importlib.import_module(BENCHMARKS[args.what]).main
    result = bench_main(list(args.options))
    return int(result) if isinstance(result, int) else 0


def _cli_names(message: str) -> str:
    """Name the options as the user typed them (``n_jobs`` -> ``--n-jobs``)."""
    for name in ("n_jobs", "scheduler", "backend", "seed", "out", "save", "basis", "max_iter", "data", "env",
                 "episodes", "max_steps", "json", "scale", "select", "lam", "steps", "horizon", "evaluation",
                 "regularizer", "terminal", "solver", "gamma"):
        if message.startswith(name + " "):
            return "--" + name.replace("_", "-") + message[len(name):]
    return message


#: sub-command -> handler(args, its parser) returning the exit code
COMMANDS = {
    "reproduce": _reproduce,
    "run": _run,
    "collect": _collect,
    "fit": _fit,
    "evaluate": _evaluate,
    "bench": _bench,
}


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``cvxlspi`` console script; returns the exit code.

    Usage errors exit with 2 (one line on stderr); Ctrl-C exits with 130 (one line, no
    traceback; outputs are written atomically, so nothing unfinished is left behind).
    """
    try:
        parser = _parser()
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help()
            return 0
        return COMMANDS[args.command](args, _subparser(parser, args.command))
    except KeyboardInterrupt:
        print("cvxlspi: interrupted (Ctrl-C); unfinished outputs were not written", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
