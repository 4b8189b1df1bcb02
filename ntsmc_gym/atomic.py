"""Atomic file writes: the one helper every writer in the package uses.

:func:`atomic_path` hands out a temporary path beside the target (same directory, so the
final ``os.replace`` is atomic on POSIX); the target appears only when the writer finished,
and the temporary file is removed if it failed or was interrupted. The file gets the usual
permissions (``0666 & ~umask``), not ``mkstemp``'s private ``0600``.

>>> import tempfile, pathlib
>>> target = pathlib.Path(tempfile.mkdtemp()) / "a.txt"
>>> _ = atomic_write_text(target, "hello")
>>> target.read_text()
'hello'
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["atomic_path", "atomic_write_text"]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """``with atomic_path(target) as tmp:`` write ``tmp``; it replaces ``target`` on success.

    Args:
        path: the target file; its parent directories are created.
        suffix: the temporary file's suffix (default: the target's, so writers that pick a
            format from it, e.g. matplotlib or PIL, still do).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.",
                                suffix=path.suffix if suffix is None else suffix,
                                dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; returns ``path``."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)
