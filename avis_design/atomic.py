"""Atomic file creation shared by the exporter, the figures and the on-disk cache.

A file is written to a temporary file in the target directory, flushed and fsynced, then
moved into place (``os.replace``, or ``os.link`` when an existing file must not be
replaced), and the directory is fsynced: a reader sees the old file or the whole new one,
never a part.  Standard library only (the cache imports it on its warm path).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any, Callable

__all__ = ["atomic_write", "overwrite_message"]


def overwrite_message(paths) -> str:
    names = ", ".join(str(p) for p in paths)
    return f"refusing to overwrite existing file(s): {names}; pass force=True (--force on the command line) to replace"


def atomic_write(path, writer: Callable[[Any], None], *, force: bool = False, binary: bool = False) -> Path:
    """Create ``path`` atomically with ``writer(fileobj)``.

    Without ``force`` an existing ``path`` raises ``FileExistsError`` (checked race-free by
    ``os.link``); with ``force`` it is replaced by ``os.replace``.  On any exception the
    temporary file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    if not force and path.exists():
        raise FileExistsError(overwrite_message([path]))
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    try:
        with os.fdopen(fd, "wb" if binary else "w", **({} if binary else {"encoding": "utf-8", "newline": "\n"})) as fh:
            writer(fh)
            fh.flush()
            os.fsync(fh.fileno())
        if force:
            os.replace(tmp, path)
        else:
            try:
                os.link(tmp, path)
            except FileExistsError:
                raise FileExistsError(overwrite_message([path])) from None
            except OSError:  # file system without hard links: best effort
                if path.exists():
                    raise FileExistsError(overwrite_message([path])) from None
                os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    try:  # make the rename durable
        dfd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass
    return path
