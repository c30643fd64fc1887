"""Writing outputs so that no half-written file ever looks complete."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

__all__ = ["atomic_path"]


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path``; rename it over ``path`` when the block completes.

    An interrupted or failing block removes the temporary file and leaves ``path`` as it was,
    so no half-written output ever looks complete.

    Parameters
    ----------
    path : str or os.PathLike
        The final output file.

    Yields
    ------
    pathlib.Path
        Where to write (same directory and suffix as ``path``).
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".partial{path.suffix}", dir=path.parent or ".")
    os.close(fd)
    tmp = Path(tmp)
    try:
        yield tmp
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)  # mkstemp makes 0o600; the output gets the usual mode
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
