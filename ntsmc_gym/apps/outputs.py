"""Output files and output sets, written atomically.

* :func:`atomic_write_text` (from :mod:`ntsmc_gym.atomic`) / :func:`atomic_write_json`: one
  file, via a temporary file in the same directory and ``os.replace``.
* :class:`OutputSet`: a whole directory of results, staged in a hidden sibling directory and
  renamed into place at the end, so an interrupted run leaves either the previous complete set
  or the new complete set, never a mix (no stale plots beside a new report). The target is
  checked *before* any work: creatable, writable, not a file; an existing non-empty directory
  is replaced only if it holds a previous output set, recognised by its marker file alone (a
  JSON record this package writes, naming the command), never a directory of other files,
  whatever they are called. Staging directories left by a run that was killed (``kill -9``)
  carry a marker of their own naming their process; the next run into the same target removes
  those whose process is gone.

>>> import tempfile, pathlib
>>> root = pathlib.Path(tempfile.mkdtemp())
>>> with OutputSet(root / "run", command="example") as staging:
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

__all__ = ["MARKER", "STAGING_MARKER", "OutputSet", "atomic_write_json", "atomic_write_text",
           "check_output_path", "is_output_set", "json_safe"]

#: marker file that identifies a directory as an ntsmc-gym output set
MARKER = ".ntsmc-gym-output"
#: marker file inside a staging directory: ``{"pid": N}`` of the process that made it
STAGING_MARKER = ".ntsmc-gym-staging"
#: the marker's text as written before it named the command (sets made then stay replaceable)
_LEGACY_MARKER_TEXT = "an ntsmc-gym output set, replaced whole by each run\n"


def _marker_text(command: str) -> str:
    return json.dumps({"ntsmc_gym_output_set": 1, "command": command}) + "\n"


def is_output_set(directory: str | os.PathLike) -> bool:
    """True if ``directory`` holds this package's output-set marker (and so may be replaced).

    Only the marker counts: a ``results.json`` or any other file name proves nothing.
    """
    marker = Path(directory) / MARKER
    try:
        if not marker.is_file() or marker.stat().st_size > 4096:
            return False
        text = marker.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return False
    if text == _LEGACY_MARKER_TEXT:
        return True
    try:
        data = json.loads(text)
    except ValueError:
        return False
    return (isinstance(data, dict) and data.get("ntsmc_gym_output_set") == 1
            and isinstance(data.get("command"), str))


def _pid_alive(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        return True
    return True


def _remove_stale_staging(out: Path) -> list[Path]:
    """Remove ``.<out>.staging-*`` / ``.<out>.old-*`` siblings that this package made (their
    staging marker) and whose process is gone; returns what was removed."""
    removed = []
    prefixes = (f".{out.name}.staging-", f".{out.name}.old-")
    for d in out.parent.iterdir():
        if not d.name.startswith(prefixes) or not d.is_dir():
            continue
        marker = d / STAGING_MARKER
        try:
            pid = json.loads(marker.read_text(encoding="utf-8"))["pid"]
        except (OSError, ValueError, KeyError, TypeError):
            continue  # not ours: never touched
        if isinstance(pid, int) and not _pid_alive(pid):
            shutil.rmtree(d, ignore_errors=True)
            removed.append(d)
    return removed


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

    ``with OutputSet(out, command="compare") as staging:`` write every file into ``staging``;
    on a normal exit the set replaces ``out`` at once, on an exception (Ctrl-C included) it is
    discarded. ``command`` is recorded in the set's marker.

    The staging directory exists only inside the ``with`` block, so an interrupt before it
    leaves nothing behind.

    Raises (at construction, before any work):
        ValueError: ``out`` is a file, not creatable or writable, or a non-empty directory
            that is not a previous output set.
    """

    def __init__(self, out: str | os.PathLike, *, command: str) -> None:
        if not command:
            raise ValueError("OutputSet needs the name of the command that writes it")
        self.out = check_output_path(out, kind="directory")
        self.command = command
        if self.out.is_dir() and any(self.out.iterdir()) and not is_output_set(self.out):
            raise ValueError(f"output directory {str(out)!r} is not empty and holds no "
                             f"ntsmc-gym output set (no {MARKER} marker): refusing to replace "
                             "it; choose a new or empty directory")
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
        (self.staging / STAGING_MARKER).write_text(json.dumps({"pid": os.getpid()}) + "\n")
        _remove_stale_staging(self.out)
        return self.staging

    def __exit__(self, exc_type, exc, tb) -> None:
        staging = self.staging
        if staging is None:
            return
        self.staging = None
        if exc_type is not None:
            shutil.rmtree(staging, ignore_errors=True)
            return
        (staging / STAGING_MARKER).unlink()
        (staging / MARKER).write_text(_marker_text(self.command))
        old = None
        if self.out.exists():
            if any(self.out.iterdir()) and not is_output_set(self.out):  # changed meanwhile
                shutil.rmtree(staging, ignore_errors=True)
                raise ValueError(f"output directory {str(self.out)!r} was filled with other "
                                 "files during the run: refusing to replace it")
            old = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.old-", dir=self.out.parent))
            (old / STAGING_MARKER).write_text(json.dumps({"pid": os.getpid()}) + "\n")
            os.replace(self.out, old / "set")
        os.replace(staging, self.out)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
