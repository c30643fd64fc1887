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
    rep.add_argument("--n-jobs", type=int, default=1, help="parallel workers for the sweeps (default: 1)")
    rep.add_argument("--backend", default="loky", choices=["loky", "dask"], help="joblib backend (default: loky)")
    rep.add_argument("--scheduler", default=None, help="dask scheduler address, e.g. tcp://127.0.0.1:8786")
    rep.add_argument("--seed", type=int, default=0, help="base seed (default: 0)")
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
    run.add_argument("--seed", type=int, default=0, help="seed of data collection and evaluation (default: 0)")
    run.add_argument("--save", default=None, help="write the fitted model and history as JSON to this path")

    bench = sub.add_parser("bench", help="benchmarks (JSON output, ratios measured side by side)")
    bench.add_argument("what", choices=["solvers", "pi"], help="solvers: cd vs Clarabel/OSQP/Gram floor; pi: fit times")
    bench.add_argument(
        "options", nargs=argparse.REMAINDER,
        help="forwarded to the benchmark, e.g. --quick, --out FILE.json (see `cvxlspi bench solvers --help`)",
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``cvxlspi`` console script; returns the exit code."""
    parser = _parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    if args.command == "reproduce":
        from .experiments.reproduce import reproduce

        if args.n_jobs < 1 and args.n_jobs != -1:
            parser.error(f"--n-jobs must be >= 1 or -1, got {args.n_jobs}")
        t0 = time.perf_counter()
        result = reproduce(
            which=args.which,
            quick=args.quick,
            out=args.out,
            n_jobs=args.n_jobs,
            backend=args.backend,
            scheduler=args.scheduler,
            seed=args.seed,
            progress=not args.no_progress,
        )
        print(
            f"cvxlspi reproduce {args.which}{' --quick' if args.quick else ''}: wrote {len(result['files'])} files "
            f"to {result['out']} in {time.perf_counter() - t0:.1f} s; thesis vs ours: "
            f"{pathlib.Path(result['out']) / 'comparison.md'}"
        )
        return 0
    if args.command == "run":
        from .experiments.reproduce import run_one

        options = {k: v for k, v in vars(args).items() if k not in ("command", "save")}
        try:
            summary = run_one(options, save=args.save)
        except (TypeError, ValueError) as exc:
            parser.error(str(exc))
        print(json.dumps(summary, indent=2, default=str))
        return 0
    if args.command == "bench":
        forwarded = list(args.options)
        if args.what == "solvers":
            from solvers.bench import main as bench_main
        else:
            from .bench import main as bench_main
        result = bench_main(forwarded)
        return int(result) if isinstance(result, int) else 0
    parser.error(f"unknown command {args.command!r}")  # pragma: no cover
    return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
