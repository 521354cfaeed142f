"""Files written whole or not at all, and no litter when a writer dies.

Every output Lightspeed writes - renders, display images, shaders, the bake
layer - is written beside its destination under a temporary name, flushed
to disk and renamed onto it: a reader sees the old file or the new one,
never half of either, and a writer killed at any instant leaves the old
file intact.

What a kill does leave is the temporary file.  Its name says whose it is -
``.<name>.<host>-<pid>.<random>.tmp<ext>`` - so the next writer of the same
destination removes the ones whose process is gone (on this host; another
host's are left to it).  A full disk or a missing folder is one
`LightspeedError` naming the destination and the reason ("no space left on
device"), never a traceback.
"""
from __future__ import annotations

import contextlib
import errno
import os
import re
import socket
import tempfile
from typing import Callable

from lightspeed.specialize.diagnostics import LightspeedError

_HOST = re.sub(r"[^0-9A-Za-z_-]+", "_", socket.gethostname() or "host")


def atomic_write(path: str, write: Callable[[str], None], *, what: str = "output") -> None:
    """Call ``write(temp_path)`` and rename the finished file onto ``path``.

    ``what`` names the file in errors ("the bake layer", "the render")."""
    path = os.path.abspath(os.fspath(path))
    directory = os.path.dirname(path)
    if os.path.isdir(path):
        raise LightspeedError(f"cannot write {what}: it is a directory", where=path)
    try:
        os.makedirs(directory, exist_ok=True)
    except OSError as exc:
        raise _write_error(exc, path, what) from None
    sweep_orphans(path)
    suffix = os.path.splitext(path)[1]
    try:
        fd, temp = tempfile.mkstemp(prefix=f"{_prefix(path)}{_HOST}-{os.getpid()}.",
                                    suffix=f".tmp{suffix}", dir=directory)
    except OSError as exc:
        raise _write_error(exc, path, what) from None
    os.close(fd)
    try:
        # mkstemp's private 0600 would hide the file from everyone else.
        os.chmod(temp, 0o666 & ~current_umask())
        write(temp)
        fsync_file(temp)
        os.replace(temp, path)
        fsync_dir(directory)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(temp)
        if isinstance(exc, OSError):
            raise _write_error(exc, path, what) from None
        if isinstance(exc, RuntimeError) and disk_full(directory):
            # A library's own I/O error (OpenEXR's) on a full disk.
            raise LightspeedError(f"cannot write {what}: no space left on device",
                                  where=path) from None
        raise


def sweep_orphans(path: str) -> list[str]:
    """Remove the temporary files of ``path``'s writers that were killed
    (this host's, whose process no longer exists); returns what it removed."""
    directory = os.path.dirname(os.path.abspath(path))
    pattern = re.compile(re.escape(_prefix(path)) + r"(?P<host>[0-9A-Za-z_-]+)-(?P<pid>\d+)\."
                         r".+\.tmp" + re.escape(os.path.splitext(path)[1]) + "$")
    removed = []
    try:
        entries = os.listdir(directory)
    except OSError:
        return removed
    for entry in entries:
        match = pattern.match(entry)
        if match and match["host"] == _HOST and not _alive(int(match["pid"])):
            with contextlib.suppress(OSError):
                os.unlink(os.path.join(directory, entry))
                removed.append(entry)
    return removed


def disk_full(directory: str) -> bool:
    """Whether the file system holding ``directory`` has no room left."""
    with contextlib.suppress(OSError):
        stats = os.statvfs(directory)
        return stats.f_bavail * stats.f_frsize < 64 * 1024
    return False


def fsync_dir(path: str) -> None:
    """Make a rename in ``path`` durable (where folders can be opened)."""
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _write_error(exc: OSError, path: str, what: str) -> LightspeedError:
    reason = "no space left on device" if exc.errno in (errno.ENOSPC, errno.EDQUOT) \
        else (exc.strerror or str(exc)).lower()
    return LightspeedError(f"cannot write {what}: {reason}", where=path)


def _prefix(path: str) -> str:
    return f".{os.path.basename(path)}."


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's, and running
        return True
    return True


def current_umask() -> int:
    """The process's umask (read without changing it for long)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def fsync_file(path: str) -> None:
    with open(path, "rb+") as f:
        os.fsync(f.fileno())


def write_bytes(path: str, data: bytes) -> None:
    with open(path, "wb") as f:
        f.write(data)
