"""``python -m cvxlspi``: the ``cvxlspi`` command line (:mod:`cvxlspi.cli`)."""

import sys

from cvxlspi.cli import main

if __name__ == "__main__":  # pragma: no branch
    sys.exit(main())
