"""Checks on the paths users give: a file where a file is expected."""

from __future__ import annotations

import os
from pathlib import Path

from .errors import InputError

__all__ = ["require_file"]


def require_file(path: str | os.PathLike[str], what: str) -> Path:
    """``path`` as a Path when it names an existing regular file.

    A missing path is a :class:`FileNotFoundError`; a folder (or any other
    thing that is not a file) an :class:`InputError`; both name ``what``.
    """
    p = Path(path)
    if p.is_dir():
        raise InputError(f"{what}: {p} is a folder; expected a file")
    if not p.exists():
        raise FileNotFoundError(f"{what}: no such file: {p}")
    if not p.is_file():
        raise InputError(f"{what}: {p} is not a regular file")
    return p
