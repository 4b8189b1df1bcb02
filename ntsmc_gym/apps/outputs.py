"""Output files and output sets, written atomically.

* :func:`atomic_write_text` (from :mod:`ntsmc_gym.atomic`) / :func:`atomic_write_json`: one
  file, via a temporary file in the same directory and ``os.replace``.
* :class:`OutputSet`: a whole directory of results, staged in a hidden sibling directory and
  renamed into place at the end, so an interrupted run leaves either the previous complete set
  or the new complete set, never a mix (no stale plots beside a new report). The target is
  checked *before* any work: creatable, writable, not a file; an existing non-empty directory
  is replaced only if it holds a previous output set (its marker file), never a directory of
  other files.

>>> import tempfile, pathlib
>>> root = pathlib.Path(tempfile.mkdtemp())
>>> with OutputSet(root / "run") as staging:
...     _ = atomic_write_text(staging / "a.txt", "hello")
>>> sorted(p.name for p in (root / "run").iterdir())
['.ntsmc-gym-output', 'a.txt']
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from ntsmc_gym.atomic import atomic_write_text

__all__ = ["MARKER", "OutputSet", "atomic_write_json", "atomic_write_text", "check_output_path",
           "json_safe"]

#: marker file that identifies a directory as an ntsmc-gym output set
MARKER = ".ntsmc-gym-output"


def json_safe(value: Any) -> Any:
    """Plain JSON types: numpy scalars/arrays to Python, non-finite floats to ``None``."""
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, np.generic):
        return json_safe(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    return value


def atomic_write_json(path: str | os.PathLike, data: Any) -> Path:
    """Strict JSON (no ``NaN``/``Infinity``: non-finite floats become ``null``), atomically."""
    text = json.dumps(json_safe(data), indent=2, allow_nan=False) + "\n"
    return atomic_write_text(path, text)


def check_output_path(path: str | os.PathLike, *, kind: str = "directory") -> Path:
    """Check, before any work, that ``path`` can receive an output ``kind``
    (``"directory"`` or ``"file"``).

    Raises:
        ValueError: ``path`` is a file where a directory is wanted (or the reverse), its
            nearest existing ancestor is not a writable directory, or it is empty.
    """
    if kind not in ("directory", "file"):
        raise ValueError(f"kind must be 'directory' or 'file', got {kind!r}")
    if not str(path):
        raise ValueError("output path is empty")
    p = Path(path).expanduser().absolute()
    if kind == "directory" and p.exists() and not p.is_dir():
        raise ValueError(f"output directory {str(path)!r} exists and is not a directory")
    if kind == "file" and p.is_dir():
        raise ValueError(f"output file {str(path)!r} is a directory")
    ancestor = p if kind == "directory" and p.is_dir() else p.parent
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise ValueError(f"cannot create {str(path)!r}: {str(ancestor)!r} is not a directory")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise ValueError(f"cannot create {str(path)!r}: {str(ancestor)!r} is not writable")
    return p


class OutputSet:
    """Context manager staging a result directory; see the module docstring.

    ``with OutputSet(out) as staging:`` write every file into ``staging``; on a normal exit
    the set replaces ``out`` at once, on an exception (Ctrl-C included) it is discarded.

    The staging directory exists only inside the ``with`` block, so an interrupt before it
    leaves nothing behind.

    Raises (at construction, before any work):
        ValueError: ``out`` is a file, not creatable or writable, or a non-empty directory
            that is not a previous output set.
    """

    def __init__(self, out: str | os.PathLike) -> None:
        self.out = check_output_path(out, kind="directory")
        previous_set = (self.out / MARKER).exists() or (self.out / "results.json").exists()
        if self.out.is_dir() and any(self.out.iterdir()) and not previous_set:
            raise ValueError(f"output directory {str(out)!r} is not empty and holds no previous "
                             "ntsmc-gym output set: refusing to replace it; choose a new or "
                             "empty directory")
        self.staging: Path | None = None
        try:  # prove the directory can be created here: make and remove a probe
            self.out.parent.mkdir(parents=True, exist_ok=True)
            os.rmdir(tempfile.mkdtemp(prefix=f".{self.out.name}.probe-", dir=self.out.parent))
        except OSError as exc:
            raise ValueError(f"cannot create output directory {str(out)!r}: {exc}") from None

    def __enter__(self) -> Path:
        if self.staging is not None:
            raise RuntimeError("OutputSet is not reentrant")
        self.staging = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.staging-",
                                             dir=self.out.parent))
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(self.staging, 0o777 & ~mask)  # mkdtemp makes 0700; give the usual mode
        return self.staging

    def __exit__(self, exc_type, exc, tb) -> None:
        staging = self.staging
        if staging is None:
            return
        self.staging = None
        if exc_type is not None:
            shutil.rmtree(staging, ignore_errors=True)
            return
        (staging / MARKER).write_text("an ntsmc-gym output set, replaced whole by each run\n")
        old = None
        if self.out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.old-", dir=self.out.parent))
            os.replace(self.out, old / "set")
        os.replace(staging, self.out)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
