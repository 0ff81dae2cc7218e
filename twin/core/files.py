"""Atomic writes: every output goes to a temporary name beside its path and is renamed
into place, so a reader sees the old file or the whole new one, never a truncated one."""
from __future__ import annotations

import contextlib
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
    with atomic_file(path) as f:
        out = gzip.GzipFile(filename="", mode="wb", fileobj=f, compresslevel=gzip_level, mtime=0) \
            if gzip_level else f
        for chunk in chunks:
            out.write(chunk)
        if out is not f:
            out.close()


@contextlib.contextmanager
def atomic_file(path):
    """A binary file to write, under a temporary name beside ``path``, renamed into place
    when the block ends (removed when it raises)."""
    path = Path(path)
    if path.exists() and not path.is_file():
        raise UsageError(f"{path}: not a regular file; refusing to replace it")
    fd, tmp = temporary_beside(path)
    try:
        with os.fdopen(fd, "wb") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


class BackgroundWriter:
    """Writes in a thread of its own, so that a run's next block simulates while the last is
    formatted, compressed and written (numpy, zlib, pyarrow and MuJoCo let go of the
    interpreter while they work). ``put(work)`` queues ``work``, a callable that writes, in
    order; at most ``depth`` wait, so memory stays a few blocks. A fault in the thread is
    raised by the next ``put`` or by ``finish``; ``finish`` waits for everything written,
    ``stop`` drops what waits and ends the thread."""

    def __init__(self, depth: int = 2):
        import queue
        import threading

        self._fault = None
        self._queue = queue.Queue(maxsize=depth)
        self._thread = threading.Thread(target=self._work, name="twin-writer", daemon=True)
        self._thread.start()

    def _work(self):
        while (work := self._queue.get()) is not None:
            if self._fault is None:
                try:
                    work()
                except BaseException as e:      # raised in the caller's thread
                    self._fault = e

    def _raise_fault(self):
        if self._fault is not None:
            fault, self._fault = self._fault, None
            raise fault

    def put(self, work) -> None:
        self._raise_fault()
        self._queue.put(work)

    def _end(self) -> None:
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()

    def finish(self) -> None:
        """Everything queued written (the thread ended); its fault, if any, raised."""
        self._end()
        self._raise_fault()

    def stop(self) -> None:
        """The thread ended without writing what still waits."""
        self._fault = self._fault or RuntimeError("stopped")
        self._end()
        self._fault = None
