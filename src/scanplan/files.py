"""Atomic file writes: a reader never sees a half-written output.

The data go to a temporary file in the target's folder, are flushed to disk,
and the temporary file is renamed over the target (``os.replace``, atomic on
POSIX and Windows). On any failure the temporary file is removed and the target
is left as it was. The file gets the permissions of the file it replaces, or
for a new file those the process's umask gives a newly created file
(``0o666 & ~umask``), as ``open(path, "w")`` would; the temporary file's own
``0o600`` is not kept.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable

from scanplan.errors import ScanplanError

__all__ = ["write_atomic"]


def write_atomic(path: str | os.PathLike, data: str | bytes | Iterable[bytes]) -> None:
    """Write text (UTF-8), bytes or a sequence of byte chunks to ``path`` atomically.

    Raises
    ------
    ScanplanError
        The folder cannot be written (names the path and the reason).
    """
    target = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(target))
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(target)}.", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise ScanplanError(f"{target}: cannot write into {folder}: {exc.strerror or exc}") from None
    done = False
    try:
        os.chmod(tmp, _mode_for(target))
        with os.fdopen(fd, "wb") as out:
            if isinstance(data, str):
                out.write(data.encode("utf-8"))
            elif isinstance(data, (bytes, bytearray, memoryview)):
                out.write(data)
            else:
                for chunk in data:
                    out.write(chunk)
            out.flush()
            os.fsync(out.fileno())
        os.replace(tmp, target)
        done = True
    except OSError as exc:
        raise ScanplanError(f"{target}: cannot write the file: {exc.strerror or exc}") from None
    finally:
        if not done:
            try:
                os.unlink(tmp)
            except OSError:
                pass


def _mode_for(target: str) -> int:
    """The permission bits the written file should have: the target's, or the umask's for a new file."""
    try:
        return os.stat(target).st_mode & 0o7777
    except OSError:
        mask = os.umask(0)
        os.umask(mask)
        return 0o666 & ~mask
