"""The ``cvxlspi`` command line.

::

    cvxlspi reproduce [lqr|cartpole|all] [--quick] [--out DIR] [--n-jobs N] [--scale both|mean|sum]
                      [--backend loky|dask] [--scheduler ADDRESS] [--seed S]
    cvxlspi run --env lqr --evaluation lstdq --basis quadratic --regularizer none --solver closed-form
                [--scale mean|sum] [--select last|average|best-residual]
    cvxlspi fit --data batch.npz|minari:DATASET_ID --basis fourier:3 --regularizer ridge --lam 1e-3 --out model.json
    cvxlspi evaluate model.json --env CartPole-v1 --episodes 20 --seed 0
    cvxlspi bench solvers|pi [--quick] [--out FILE]
    cvxlspi --version
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time


def _version() -> str:
    from . import __version__

    return __version__


def _seed(text: str) -> int:
    """argparse type of ``--seed``: a non-negative int (numpy seeds cannot be negative)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a non-negative int, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative int, got {value}")
    return value


def _lam(text: str):
    """argparse type of ``--lam``: a non-negative float or ``cv``."""
    if text.strip().lower() == "cv":
        return "cv"
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number >= 0 or 'cv', got {text!r}") from None
    if not (value >= 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0 or 'cv', got {text!r}")
    return value


def _fit_lam(text: str):
    """argparse type of ``fit --lam``: a non-negative float, ``auto`` or ``cv``."""
    if text.strip().lower() == "auto":
        return "auto"
    try:
        return _lam(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, 'auto' or 'cv', got {text!r}") from None


#: ``cvxlspi bench WHAT``: the module whose ``main(argv)`` runs each benchmark (one line per benchmark)
BENCHMARKS = {
    "solvers": "solvers.bench",          # cd vs Clarabel/OSQP/Gram floor
    "pi": "cvxlspi.bench",               # LSPI/BRPI fit times, separable greedy step
    "tasks": "cvxlspi.bench_tasks",      # CartPole-v1, MountainCar-v0, Acrobot-v1 (vs MushroomRL if installed)
    "control": "cvxlspi.bench_control",  # Cart-Pole protocol: datasets/episodes balanced 500 steps
}


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cvxlspi",
        description="Regularized least-squares policy iteration: reproduce the thesis, run one configuration, benchmark.",
    )
    parser.add_argument("--version", action="version", version=f"cvxlspi {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="{reproduce,run,fit,evaluate,bench}")

    rep = sub.add_parser("reproduce", help="regenerate the figures and tables of thesis chapter 6")
    rep.add_argument("which", nargs="?", default="all", choices=["lqr", "cartpole", "all"])
    rep.add_argument("--quick", action="store_true", help="reduced budgets (same outputs, well under a minute)")
    rep.add_argument("--out", default="results", help="output directory (default: results/)")
    rep.add_argument("--n-jobs", type=int, default=1,
                     help="parallel workers for the sweeps, at most the CPU count; -1 = all CPUs (default: 1)")
    rep.add_argument("--backend", default="loky", choices=["loky", "dask"], help="joblib backend (default: loky)")
    rep.add_argument("--scheduler", default=None, help="dask scheduler address, e.g. tcp://127.0.0.1:8786")
    rep.add_argument("--seed", type=_seed, default=0, help="base seed, >= 0 (default: 0)")
    rep.add_argument("--no-progress", action="store_true", help="hide progress bars")
    rep.add_argument("--scale", default=None, choices=["both", "mean", "sum"],
                     help="λ scale of the Cart-Pole Table 6.1 / Fig 6.6 grids: mean (per-sample, ours), sum (the "
                          "thesis' unnormalised A) or both (default; comparison.md says which agrees better). "
                          "The LQR part runs at mean")

    run = sub.add_parser("run", help="fit one configuration and print a summary")
    run.add_argument("--env", default="lqr", help="lqr | cartpole (the thesis' experiments; default: lqr)")
    run.add_argument("--evaluation", default="lstdq", help="lstdq | brm | brm-double (default: lstdq)")
    run.add_argument("--basis", default="quadratic", help="e.g. quadratic, rbf:100, laplace:10 (default: quadratic)")
    run.add_argument("--regularizer", default="none", help="none | ridge | lasso | sqrt-lasso | wsqrt-lasso")
    run.add_argument("--lam", type=_lam, default=None,
                     help="regularization weight (ridge, lasso, sqrt-lasso), or 'cv' to cross-validate it")
    run.add_argument("--scale", default=None,
                     help="mean | sum: λ acts on per-sample means (default) or on the thesis' unnormalised sums")
    run.add_argument("--select", default=None,
                     help="last | average | best-residual: the iterate returned without convergence (default: last)")
    run.add_argument("--solver", default=None, help="solver name (default: the fastest exact one for the kind)")
    run.add_argument("--gamma", type=float, default=None, help="discount (default: 0.99 LQR, 0.95 CartPole)")
    run.add_argument(
        "--terminal", default=None,
        help="zero | bootstrap: next-state features at termination (default: the experiment's, bootstrap for cartpole)",
    )
    run.add_argument("--max-iter", type=int, default=20, help="policy-iteration cap (default: 20)")
    run.add_argument("--seed", type=_seed, default=0, help="seed of data collection and evaluation, >= 0 (default: 0)")
    run.add_argument("--save", default=None, help="write the fitted model and history as JSON to this path")

    fit = sub.add_parser("fit", help="fit LSPI/BRPI on your own batch (.npz or a Minari dataset)")
    fit.add_argument("--data", required=True, help="batch.npz (Transitions.save) or minari:DATASET_ID")
    fit.add_argument("--basis", default="fourier:3",
                     help="laplace:M | rbf:N | fourier:ORDER[:K] | quadratic (default: fourier:3)")
    fit.add_argument("--evaluation", default="lstdq", help="lstdq | brm | brm-double (default: lstdq)")
    fit.add_argument("--regularizer", default="ridge",
                     help="none | ridge | lasso | sqrt-lasso | wsqrt-lasso (default: ridge)")
    fit.add_argument("--lam", default="auto", type=_fit_lam,
                     help="regularization weight; 'auto' (default): chosen by the learned policy's return in a model "
                          "of the batch; 'cv': cross-validated at every evaluation step")
    fit.add_argument("--gamma", type=float, default=0.99, help="discount (default: 0.99)")
    fit.add_argument("--solver", default=None, help="solver name (default: closed form for none/ridge, cd otherwise)")
    fit.add_argument("--terminal", default="zero", help="zero | bootstrap: next-state features at termination")
    fit.add_argument("--max-iter", type=int, default=20, help="policy-iteration cap (default: 20)")
    fit.add_argument("--seed", type=_seed, default=0, help="seed of the RBF centers (default: 0)")
    fit.add_argument("--out", default="model.json", help="model JSON; the history plot goes next to it (.png)")
    fit.add_argument("--no-progress", action="store_true", help="hide the progress bar")

    ev = sub.add_parser("evaluate", help="roll a saved policy out in a gymnasium environment")
    ev.add_argument("model", help="model JSON written by `cvxlspi fit` (or LSPI.save)")
    ev.add_argument("--env", required=True, help="gymnasium id, e.g. CartPole-v1 or cvxlspi/CartPoleBalance-v0")
    ev.add_argument("--episodes", type=int, default=10, help="test episodes (default: 10)")
    ev.add_argument("--seed", type=_seed, default=0, help="seed of the first episode (default: 0)")
    ev.add_argument("--max-steps", type=int, default=None, help="cap per episode (needed for envs without a limit)")
    ev.add_argument("--json", default=None, help="also write the result to this JSON file")

    bench = sub.add_parser("bench", help="benchmarks (JSON output, ratios measured side by side)")
    bench.add_argument("what", choices=sorted(BENCHMARKS), help="which benchmark: " + ", ".join(sorted(BENCHMARKS)))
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
    from .experiments.reproduce import check_reproduce_options, reproduce

    options = dict(which=args.which, quick=args.quick, out=args.out, n_jobs=args.n_jobs, backend=args.backend,
                   scheduler=args.scheduler, seed=args.seed, scale=args.scale)
    try:  # usage errors before anything runs: exit 2 with the named message
        check_reproduce_options(**options)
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


def _run(args, parser) -> int:
    from .experiments.reproduce import run_one

    options = {k: v for k, v in vars(args).items() if k not in ("command", "save")}
    try:
        summary = run_one(options, save=args.save)
    except (TypeError, ValueError) as exc:
        parser.error(_cli_names(str(exc)))
    print(json.dumps(summary, indent=2, default=str))
    return 0


def _fit(args, parser) -> int:
    from .experiments.reproduce import check_save_path
    from .fitting import fit_batch, plot_history, save_model
    from .io import load_batch

    lam = args.lam
    try:
        out = check_save_path(args.out, "out")
        if args.max_iter < 1:
            raise ValueError(f"max_iter must be >= 1, got {args.max_iter}")
        batch = load_batch(args.data)
    except (TypeError, ValueError, ImportError, OSError) as exc:
        parser.error(_cli_names(str(exc)))
    try:
        model, summary = fit_batch(batch, args.basis, evaluation=args.evaluation, regularizer=args.regularizer,
                                   lam=lam, gamma=args.gamma, solver=args.solver, max_iter=args.max_iter,
                                   terminal=args.terminal, seed=args.seed, progress=not args.no_progress)
    except (TypeError, ValueError) as exc:  # bad options, or a basis that does not match the data
        parser.error(_cli_names(str(exc)))
    summary["data"] = args.data
    save_model(model, out, summary)
    png = plot_history(model, out.with_suffix(".png"))
    t = summary["time_s"]
    state = "converged" if summary["converged"] else ("policy cycle" if summary["cycle"] else summary["stop_reason"])
    print(f"cvxlspi fit: {summary['n_transitions']} transitions, {summary['n_features']} features "
          f"({args.basis}), {args.evaluation} + {args.regularizer}: {summary['iterations']} iterations, {state}; "
          f"time {t['total']:.2f} s (features {t['features']:.2f}, solve {t['solve']:.2f}, "
          f"greedy {t['greedy']:.2f})")
    print(f"  model: {out}\n  history plot: {png}")
    return 0


def _evaluate(args, parser) -> int:
    from .fitting import evaluate_model, load_model

    try:
        model = load_model(args.model)
        result = evaluate_model(model, args.env, episodes=args.episodes, seed=args.seed, max_steps=args.max_steps)
        if args.json is not None:
            from .experiments.reproduce import check_save_path

            check_save_path(args.json, "json")
    except (TypeError, ValueError) as exc:
        parser.error(_cli_names(str(exc)))
    if args.json is not None:
        pathlib.Path(args.json).write_text(json.dumps(result, indent=1), encoding="utf-8")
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
                 "episodes", "max_steps", "model", "json", "scale", "select", "lam"):
        if message.startswith(name + " "):
            return "--" + name.replace("_", "-") + message[len(name):]
    return message


#: sub-command -> handler(args, its parser) returning the exit code
COMMANDS = {
    "reproduce": _reproduce,
    "run": _run,
    "fit": _fit,
    "evaluate": _evaluate,
    "bench": _bench,
}


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``cvxlspi`` console script; returns the exit code."""
    parser = _parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    return COMMANDS[args.command](args, _subparser(parser, args.command))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
