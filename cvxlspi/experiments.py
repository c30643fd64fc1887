"""Deprecated alias of :mod:`cvxlspi_reproduction`, where the thesis' reproduction now lives.

The library does not import its experiments; this module only keeps
``from cvxlspi.experiments import reproduce`` working for one release.
"""

import warnings

from cvxlspi_reproduction import *  # noqa: F403
from cvxlspi_reproduction import __all__  # noqa: F401

warnings.warn("cvxlspi.experiments is deprecated: import cvxlspi_reproduction instead", DeprecationWarning,
              stacklevel=2)
