"""SHA-256 manifest of shipped checkpoints: a tampered shipped file is refused before it is read.

A baselines directory (``ntsmc_gym/baselines``) holds one sub-directory per agent and a
``MANIFEST.json``::

    {"format": "ntsmc-gym/baseline-manifest", "version": 1,
     "files": {"sac-residual/model.pt": "<sha256 hex>", ...}}

:func:`check_shipped` is called by every loader (:func:`~.checkpoints.load_model`,
:func:`~.obs_stats.load_obs_stats`, :func:`~.agent.load_agent_spec`) on the file it is about
to read: a file of the package's baselines directory must be listed and match; a file of
another directory with a ``MANIFEST.json`` two levels up that lists it must match too.
:func:`update_manifest` (called by ``export-baseline``) records a directory's files.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from ntsmc_gym import PACKAGE_DIR
from ntsmc_gym.apps.outputs import atomic_write_json

__all__ = ["MANIFEST", "PACKAGE_BASELINES", "check_shipped", "read_checked_json", "sha256",
           "update_manifest"]

MANIFEST = "MANIFEST.json"
FORMAT = "ntsmc-gym/baseline-manifest"
PACKAGE_BASELINES = PACKAGE_DIR / "baselines"


def sha256(path: str | os.PathLike) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _read(manifest: Path) -> dict[str, str]:
    try:
        data = json.loads(manifest.read_text(encoding="utf-8"))
        if data.get("format") != FORMAT or not isinstance(data.get("files"), dict):
            raise ValueError("not a baseline manifest")
        return {str(k): str(v) for k, v in data["files"].items()}
    except (OSError, ValueError, AttributeError) as exc:
        raise ValueError(f"checkpoint manifest {str(manifest)!r} is unreadable ({exc})") \
            from None


def _inside(path: Path, root: Path) -> bool:
    try:
        path.relative_to(root)
        return True
    except ValueError:
        return False


def check_shipped(path: str | os.PathLike) -> None:
    """Refuse ``path`` if it is a shipped checkpoint file that does not match its manifest.

    Raises:
        ValueError: the file is in the package's baselines directory but not in its manifest,
            or its SHA-256 differs from the manifest's (the message says so).
    """
    p = Path(os.path.realpath(path))
    root = p.parent.parent
    manifest = root / MANIFEST
    packaged = _inside(p, Path(os.path.realpath(PACKAGE_BASELINES)))
    if not manifest.is_file():
        if packaged:
            raise ValueError(f"shipped checkpoint file {str(p)!r}: the manifest "
                             f"{str(manifest)!r} is missing")
        return
    files = _read(manifest)
    key = p.relative_to(root).as_posix()
    if key not in files:
        if packaged:
            raise ValueError(f"shipped checkpoint file {key!r} is not in {str(manifest)!r}: "
                             "refusing an unlisted file")
        return
    if sha256(p) != files[key]:
        raise ValueError(f"shipped checkpoint file {key!r} does not match its SHA-256 in "
                         f"{str(manifest)!r}: it was modified after export; refusing to load it")


def read_checked_json(path: str | os.PathLike, what: str, verb: str = "is") -> object:
    """Parse the JSON file ``path`` (``what`` names it in errors, e.g. ``"agent record"``),
    after :func:`check_shipped` if it exists. Only ``json.loads``: no code runs.

    Raises:
        FileNotFoundError: no such file. ValueError: a tampered shipped file, or not JSON.
    """
    p = Path(path)
    if p.is_file():
        check_shipped(p)
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise FileNotFoundError(f"{what} {str(p)!r} {'does' if verb == 'is' else 'do'} "
                                "not exist") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{what} {str(p)!r} {verb} not JSON ({exc})") from None


def update_manifest(directory: str | os.PathLike) -> Path:
    """Record the SHA-256 of every file of ``directory`` in ``<its parent>/MANIFEST.json``
    (entries of other directories are kept, stale entries of this one dropped)."""
    d = Path(directory)
    manifest = d.parent / MANIFEST
    files = _read(manifest) if manifest.is_file() else {}
    files = {k: v for k, v in files.items() if not k.startswith(d.name + "/")}
    for f in sorted(d.iterdir()):
        if f.is_file() and not f.name.startswith("."):
            files[f"{d.name}/{f.name}"] = sha256(f)
    return atomic_write_json(manifest, {"format": FORMAT, "version": 1,
                                        "files": dict(sorted(files.items()))})
