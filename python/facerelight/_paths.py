"""Checks on the paths users give: a file where a file is expected."""

from __future__ import annotations

import errno
import os
from pathlib import Path

from .errors import InputError

__all__ = ["require_file"]


def require_file(path: str | os.PathLike[str], what: str) -> Path:
    """``path`` as a Path when it names an existing regular file.

    A missing path is a :class:`FileNotFoundError`; a folder, a loop of
    symbolic links (or any other thing that is not a file) an
    :class:`InputError`; both name ``what``.
    """
    p = Path(path)
    if p.is_dir():
        raise InputError(f"{what}: {p} is a folder; expected a file")
    if not p.exists():
        try:
            p.stat()
        except OSError as e:
            # exists() is False on a loop too: it is said as such.
            if e.errno == errno.ELOOP:
                raise InputError(
                    f"{what}: {p} is a loop of symbolic links (each leads to another, "
                    "never to a file)"
                ) from None
        raise FileNotFoundError(f"{what}: no such file: {p}")
    if not p.is_file():
        raise InputError(f"{what}: {p} is not a regular file")
    return p
