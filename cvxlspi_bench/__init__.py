"""Benchmarks of cvxlspi, beside the library: ``cvxlspi bench solvers | pi | control | tasks``.

Each module has a ``main(argv)`` that measures side by side in one run, writes JSON and
prints ratios. Nothing in :mod:`cvxlspi` or :mod:`solvers` imports this package; the CLI
dispatches to it by name.

- :mod:`cvxlspi_bench.solve` — cd against Clarabel (stated and compressed), OSQP, the Gram floor;
- :mod:`cvxlspi_bench.pi` — policy-iteration fit times, incremental statistics, memory, greedy step;
- :mod:`cvxlspi_bench.control` — the Cart-Pole protocol: data sets balanced for 500 steps;
- :mod:`cvxlspi_bench.tasks` — gymnasium's standard tasks as they ship.
"""
