"""Atomic file creation shared by the exporter, the figures, the reports and the sweeps.

A file is written to a temporary file in the target directory, flushed and fsynced, then
moved into place (``os.replace``, or ``os.link`` when an existing file must not be
replaced), and the directory is fsynced: a reader sees the old file or the whole new one,
never a part.  Standard library only.

Permissions: the temporary file is created with ``os.open(..., 0o666)``, so the kernel applies
the process umask exactly as for ``open(path, "w")``: the output gets ``0o666 & ~umask``
(``0o644`` under the usual umask 022), also when it replaces an existing file.

Temporary names: ``.avis-tmp.<host>.<pid>.<token>.<target name>`` next to the target
(``<host>``: 8 hex digits of a hash of the host name, ``<pid>``: the writing process,
``<token>``: 16 random hex digits).  A writer that is killed (SIGKILL, power loss) cannot
remove its temporary file; the next successful write into the same directory removes such
leftovers: names of this pattern from this host whose process no longer exists and whose
modification time is older than the new writer's own temporary file.  A temporary file of a
live process (``os.kill(pid, 0)`` succeeds or is not permitted) is never touched, and neither
is anything written on another host sharing the directory.
"""

from __future__ import annotations

import hashlib
import os
import re
import secrets
import socket
from pathlib import Path
from typing import Any, Callable

__all__ = ["atomic_write", "overwrite_message", "TEMP_PREFIX", "remove_stale_temporaries"]

TEMP_PREFIX = ".avis-tmp."
_NAME_PART_MAX = 100  # bytes of the target name kept in the temporary name (NAME_MAX is 255)
_TEMP_RE = re.compile(r"^\.avis-tmp\.([0-9a-f]{8})\.([0-9]+)\.([0-9a-f]{16})\.")


def _host_tag() -> str:
    return hashlib.sha256(socket.gethostname().encode("utf-8", "replace")).hexdigest()[:8]


def overwrite_message(paths) -> str:
    names = ", ".join(str(p) for p in paths)
    return f"refusing to overwrite existing file(s): {names}; pass force=True (--force on the command line) to replace"


def _temp_name(target: str) -> str:
    part = target.encode("utf-8", "surrogateescape")[:_NAME_PART_MAX].decode("utf-8", "ignore")
    return f"{TEMP_PREFIX}{_host_tag()}.{os.getpid()}.{secrets.token_hex(8)}.{part}"


def _pid_alive(pid: int) -> bool:
    if pid <= 0:
        return True  # not a process id we could have written: leave it alone
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True  # exists (another user's process) or not checkable: keep the file
    return True


def remove_stale_temporaries(directory, *, older_than: float) -> list[Path]:
    """Remove leftover temporary files of dead writers in ``directory`` (see the module docstring).

    Only names matching the temporary-name pattern with this host's tag, whose pid is not a
    live process and whose mtime is below ``older_than`` (seconds since the epoch) are removed.
    Errors (a file already gone, no permission) are ignored.  Returns the removed paths.
    """
    directory = Path(directory)
    host = _host_tag()
    removed = []
    try:
        names = os.listdir(directory)
    except OSError:
        return removed
    for name in names:
        if not name.startswith(TEMP_PREFIX):  # the common case, cheap: a sweep folder holds many files
            continue
        m = _TEMP_RE.match(name)
        if m is None or m.group(1) != host or _pid_alive(int(m.group(2))):
            continue
        p = directory / name
        try:
            st = os.lstat(p)
            if st.st_mtime < older_than:
                os.unlink(p)
                removed.append(p)
        except OSError:
            pass
    return removed


def atomic_write(path, writer: Callable[[Any], None], *, force: bool = False, binary: bool = False) -> Path:
    """Create ``path`` atomically with ``writer(fileobj)``.

    Without ``force`` an existing ``path`` raises ``FileExistsError`` (checked race-free by
    ``os.link``); with ``force`` it is replaced by ``os.replace``.  On any exception the
    temporary file is removed and ``path`` is left as it was.  The new file's mode is
    ``0o666 & ~umask``.  After success, stale temporary files of killed writers in the same
    directory are removed (module docstring).
    """
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    if not force and path.exists():
        raise FileExistsError(overwrite_message([path]))
    tmp = directory / _temp_name(path.name)
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_NOFOLLOW", 0)
    fd = os.open(tmp, flags, 0o666)  # the umask applies, as for any file the user creates
    try:
        born = os.fstat(fd).st_mtime
        try:
            fh = os.fdopen(fd, "wb" if binary else "w", **({} if binary else {"encoding": "utf-8", "newline": "\n"}))
        except BaseException:
            os.close(fd)
            raise
        with fh:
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
        if os.path.lexists(tmp):
            os.unlink(tmp)
    try:  # make the rename durable
        dfd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass
    remove_stale_temporaries(directory, older_than=born)
    return path
