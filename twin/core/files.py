"""Atomic writes: every output goes to a temporary name beside its path and is renamed
into place, so a reader sees the old file or the whole new one, never a truncated one."""
from __future__ import annotations

import gzip
import os
import tempfile
from pathlib import Path

from twin.core.errors import UsageError


def temporary_beside(path) -> tuple[int, str]:
    """A new temporary file beside ``path`` (same folder, so a rename is atomic), with the
    permissions a plain new file would get: (fd, name)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    return fd, tmp


def atomic_write_bytes(path, data: bytes) -> None:
    """Write to a temporary name beside ``path`` and rename into place."""
    atomic_write(path, [data])


def atomic_write(path, chunks, gzip_level: int | None = None) -> None:
    """Write the byte chunks (gzip-compressed if ``gzip_level``) to a temporary name beside
    ``path`` and rename into place: readers see the old file or the whole new one."""
    path = Path(path)
    if path.exists() and not path.is_file():
        raise UsageError(f"{path}: not a regular file; refusing to replace it")
    fd, tmp = temporary_beside(path)
    try:
        with os.fdopen(fd, "wb") as f:
            out = gzip.GzipFile(filename="", mode="wb", fileobj=f, compresslevel=gzip_level, mtime=0) \
                if gzip_level else f
            for chunk in chunks:
                out.write(chunk)
            if out is not f:
                out.close()
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
