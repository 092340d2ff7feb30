"""File utilities every layer uses: atomic writes, ``pkg://`` paths inside installed packages and a
natural sort order for numbered names. Host-side only."""

from __future__ import annotations

import os
import re
import tempfile
from contextlib import contextmanager
from importlib import resources
from pathlib import Path

from jaxhybrid.errors import InvalidInputError

PACKAGE_PREFIX = "pkg://"


def natural_key(name: str) -> list:
    """Sort key that orders embedded integers numerically (``demo_2`` before ``demo_10``)."""
    return [(0, int(tok), "") if tok.isdigit() else (1, 0, tok.lower()) for tok in re.split(r"(\d+)", str(name))]


def resolve_path(path) -> Path:
    """Resolve ``pkg://package.name/relative/file`` to a file inside an installed package.

    Any other string or path is returned unchanged (as a :class:`~pathlib.Path`, user ``~``
    expanded).

    Examples:
        >>> resolve_path("pkg://jaxhybrid.data.sawyer_pouring/sawyer_pouring.hdf5").name
        'sawyer_pouring.hdf5'
    """
    text = str(path)
    if not text.startswith(PACKAGE_PREFIX):
        return Path(text).expanduser()
    package, _, rel = text[len(PACKAGE_PREFIX):].partition("/")
    try:
        root = resources.files(package)
    except (ModuleNotFoundError, TypeError, ValueError) as exc:
        raise InvalidInputError("path", f"{text}: no installed package {package!r} ({exc})") from None
    return Path(str(root.joinpath(rel))) if rel else Path(str(root))


@contextmanager
def atomic_write(path):
    """Yield a temporary path beside ``path``; on success it replaces ``path`` (``os.replace``).

    On an exception the temporary file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        with open(tmp, "rb+") as fh:  # on disk before the rename
            os.fsync(fh.fileno())
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)  # mkstemp makes 0600 files
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
