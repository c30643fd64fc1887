"""The ``cvxlspi`` command line.

::

    cvxlspi reproduce [lqr|cartpole|all] [--quick] [--out DIR] [--n-jobs N]
                      [--backend loky|dask] [--scheduler ADDRESS] [--seed S]
    cvxlspi run --env lqr --evaluation lstdq --basis quadratic --regularizer none --solver closed-form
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


#: ``cvxlspi bench WHAT``: the module whose ``main(argv)`` runs each benchmark (one line per benchmark)
BENCHMARKS = {
    "solvers": "solvers.bench",          # cd vs Clarabel/OSQP/Gram floor
    "pi": "cvxlspi.bench",               # LSPI/BRPI fit times, separable greedy step
}


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cvxlspi",
        description="Regularized least-squares policy iteration: reproduce the thesis, run one configuration, benchmark.",
    )
    parser.add_argument("--version", action="version", version=f"cvxlspi {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="{reproduce,run,bench}")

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

    run = sub.add_parser("run", help="fit one configuration and print a summary")
    run.add_argument("--env", default="lqr", help="lqr | cartpole (the thesis' experiments; default: lqr)")
    run.add_argument("--evaluation", default="lstdq", help="lstdq | brm | brm-double (default: lstdq)")
    run.add_argument("--basis", default="quadratic", help="e.g. quadratic, rbf:100, laplace:10 (default: quadratic)")
    run.add_argument("--regularizer", default="none", help="none | ridge | lasso | sqrt-lasso | wsqrt-lasso")
    run.add_argument("--lam", type=float, default=None, help="regularization weight (ridge, lasso, sqrt-lasso)")
    run.add_argument("--solver", default=None, help="solver name (default: the fastest exact one for the kind)")
    run.add_argument("--gamma", type=float, default=None, help="discount (default: 0.99 LQR, 0.95 CartPole)")
    run.add_argument(
        "--terminal", default=None,
        help="zero | bootstrap: next-state features at termination (default: the experiment's, bootstrap for cartpole)",
    )
    run.add_argument("--max-iter", type=int, default=20, help="policy-iteration cap (default: 20)")
    run.add_argument("--seed", type=_seed, default=0, help="seed of data collection and evaluation, >= 0 (default: 0)")
    run.add_argument("--save", default=None, help="write the fitted model and history as JSON to this path")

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
                   scheduler=args.scheduler, seed=args.seed)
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


def _bench(args, parser) -> int:
    import importlib

    bench_main = importlib.import_module(BENCHMARKS[args.what]).main
    result = bench_main(list(args.options))
    return int(result) if isinstance(result, int) else 0


def _cli_names(message: str) -> str:
    """Name the options as the user typed them (``n_jobs`` -> ``--n-jobs``)."""
    for name in ("n_jobs", "scheduler", "backend", "seed", "out", "save", "basis", "max_iter"):
        if message.startswith(name + " "):
            return "--" + name.replace("_", "-") + message[len(name):]
    return message


#: sub-command -> handler(args, its parser) returning the exit code
COMMANDS = {
    "reproduce": _reproduce,
    "run": _run,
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
