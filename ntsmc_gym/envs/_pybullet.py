"""``pybullet``, imported without its banner.

Importing ``pybullet`` prints ``pybullet build time: ...`` from C (to standard error with
this build, to standard output with others), which would land in every command's output and
in every worker's. The module is imported here once with file descriptors 1 and 2 pointed at
a temporary file (C's buffers flushed before they are restored); whatever else the import
printed is written back, only the banner line is dropped. Every module of the package
imports ``pb`` from here.
"""

from __future__ import annotations

import ctypes
import os
import sys
import tempfile

__all__ = ["pb"]

BANNER = b"pybullet build time:"


def _flush_all() -> None:
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (AttributeError, OSError, ValueError):  # no usable Python-level stream
            pass
    try:  # C's stdout is block-buffered on a pipe or file
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError, TypeError):  # pragma: no cover - no C library handle
        pass


def _import_quietly():
    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    try:
        saved = {fd: os.dup(fd) for fd in (1, 2)}
    except OSError:  # a standard descriptor is closed: nothing would be shown anyway
        import pybullet

        return pybullet
    _flush_all()
    with tempfile.TemporaryFile() as sink:
        try:
            for fd in saved:
                os.dup2(sink.fileno(), fd)
            import pybullet
        finally:
            _flush_all()
            for fd, copy in saved.items():
                os.dup2(copy, fd)
                os.close(copy)
            sink.seek(0)
            rest = b"".join(line for line in sink if not line.startswith(BANNER))
            if rest:
                os.write(2, rest)
    return pybullet


pb = _import_quietly()
