"""Atomic file replacement: a reader, or the next start after a crash, sees the old file or
the new one, whole, never a part.

The usual POSIX recipe (SQLite's and git's lock-file writes do the same): write a temporary
file in the same directory (so the rename cannot cross file systems), fsync it,
``os.replace`` it over the target, then fsync the directory so that the rename itself is
durable. On any error the temporary file is removed and the old file is left as it was.

The temporary file is ``.<name>.tmp`` beside the target, one name per target: a write a
crash interrupted leaves at most that one file, which the next write replaces (a random name
would leave a new one per crash). So one writer per target at a time, which every caller
here is (the FC's state files, a tool's output file).
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["temp_path", "write_atomic"]


def temp_path(path: str | os.PathLike[str]) -> Path:
    """The temporary file :func:`write_atomic` writes before renaming it to ``path``."""
    target = Path(path)
    return target.with_name(f".{target.name}.tmp")


def write_atomic(path: str | os.PathLike[str], data: str | bytes, *,
                 mode: int | None = None) -> None:
    """Replace ``path`` with ``data`` (a ``str`` is written as UTF-8, line ends as given).

    ``mode`` (``0o600`` for a key) is set on a newly created temporary file before any byte
    is written, so the data is never readable with wider permissions, nor written into a
    file that existed before (a stale temporary file is removed first). Without ``mode`` the
    file gets what a plain ``open(path, "w")`` gives (0o666 less the umask). The directory
    must exist. Raises OSError (ENOSPC, EIO, EACCES, ...) with the old file unchanged and no
    temporary file left behind."""
    target = Path(path)
    payload = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    tmp = temp_path(target)
    try:
        if mode is None:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666)
        else:
            tmp.unlink(missing_ok=True)
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, mode)
        with os.fdopen(fd, "wb") as f:
            if mode is not None:
                os.fchmod(f.fileno(), mode)  # exactly ``mode``, whatever the umask
            f.write(payload)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        # A full disk (ENOSPC), an I/O error, an interrupt: the old file stays as it was,
        # and no half-written temporary file is left to fill the disk further.
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(target.parent)


def _fsync_dir(directory: Path) -> None:
    # Makes the rename durable. Not possible everywhere (some file systems), and the new
    # file is in place by now either way, so a failure here is not the write's failure.
    try:
        dfd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(dfd)
    except OSError:
        pass
    finally:
        os.close(dfd)
