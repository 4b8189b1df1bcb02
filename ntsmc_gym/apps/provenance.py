"""What produced an output set: the package, the libraries under it, Python, the source revision.

:func:`provenance` is what every writer of ``results.json`` and of a report records (key
``"provenance"``; the report's "Software" line is :func:`provenance_text`)::

    {"package": "ntsmc-gym", "version": "0.1.0", "python": "3.11.7",
     "libraries": {"gymnasium": "1.4.0", "pybullet": "3.2.7", "pinocchio": "4.1.0",
                   "torch": "2.13.0+cpu", "stable-baselines3": "2.9.2", "numpy": "2.4.6"},
     "git_revision": "<40 hex digits>" or None, "git_dirty": True/False or None}

The git revision is recorded only when the running package *is* the package directory of a
git checkout of this project (:func:`source_checkout`: a clone run from its source tree or
installed editable). An installed wheel has no revision, also when its ``site-packages``
lies inside somebody else's git repository (a project's ``.venv``, a ``pip --target`` dir):
asking git from there would name that repository's commit. ``git_dirty``: the checkout has
uncommitted (or untracked, not ignored) changes under ``ntsmc_gym/``.

The package version is ``ntsmc_gym.__version__``, which is also the distribution's version
(``pyproject.toml`` reads it from there), so ``importlib.metadata.version("ntsmc-gym")``
agrees for any installed build.

This module sits at the bottom of the apps: it imports nothing from ``ntsmc_gym.apps``.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import os
import platform
import re
import subprocess
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import ntsmc_gym

__all__ = ["DISTRIBUTION", "LIBRARIES", "library_versions", "provenance", "provenance_text",
           "revision_text", "source_checkout", "source_revision"]

#: the distribution name of this package (``pip install ntsmc-gym``)
DISTRIBUTION = "ntsmc-gym"

#: recorded name -> (import name, distribution names to try in order); Pinocchio's PyPI wheel
#: is the distribution ``pin``, other builds may call it ``pinocchio``
LIBRARIES: dict[str, tuple[str, tuple[str, ...]]] = {
    "gymnasium": ("gymnasium", ("gymnasium",)),
    "pybullet": ("pybullet", ("pybullet",)),
    "pinocchio": ("pinocchio", ("pin", "pinocchio")),
    "torch": ("torch", ("torch",)),
    "stable-baselines3": ("stable_baselines3", ("stable-baselines3",)),
    "numpy": ("numpy", ("numpy",)),
}

_PROJECT_NAME = re.compile(r"""(?m)^\s*name\s*=\s*["']ntsmc[-_.]gym["']\s*(?:#.*)?$""")


def library_versions() -> dict[str, str | None]:
    """Installed version of each of :data:`LIBRARIES` (``None``: not installed). Read from the
    distribution's metadata; a build without metadata falls back on the module's
    ``__version__``."""
    out: dict[str, str | None] = {}
    for name, (module, dists) in LIBRARIES.items():
        version = None
        for dist in dists:
            try:
                version = importlib.metadata.version(dist)
                break
            except importlib.metadata.PackageNotFoundError:
                continue
        if version is None:
            try:
                version = getattr(importlib.import_module(module), "__version__", None)
            except ImportError:
                version = None
        out[name] = None if version is None else str(version)
    return out


def _git(root: Path, *args: str) -> str | None:
    """``git -C root ARGS`` stdout (stripped), ``None`` on any failure. The ``GIT_*``
    variables of the caller (``GIT_DIR`` in a hook, say) would point git elsewhere: dropped."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("GIT_")}
    try:
        res = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True,
                             timeout=10, env=env, stdin=subprocess.DEVNULL)
    except (OSError, subprocess.SubprocessError):
        return None
    return res.stdout.strip() if res.returncode == 0 else None


def _names_this_project(pyproject: Path) -> bool:
    try:
        return bool(_PROJECT_NAME.search(pyproject.read_text(encoding="utf-8")))
    except (OSError, UnicodeDecodeError):
        return False


def source_checkout(package_dir: str | os.PathLike | None = None) -> Path | None:
    """Root of the git checkout of this project whose package directory is ``package_dir``
    (default: the running ``ntsmc_gym``), or ``None``: the directory above the package holds
    a ``.git`` and a ``pyproject.toml`` naming ntsmc-gym, git (run in that directory) finds
    the repository's top there, and that repository tracks the package's ``__init__.py``."""
    pkg = Path(ntsmc_gym.__file__ if package_dir is None else package_dir).resolve()
    if pkg.is_file():
        pkg = pkg.parent
    root = pkg.parent
    if not (root / ".git").exists() or not _names_this_project(root / "pyproject.toml"):
        return None
    top = _git(root, "rev-parse", "--show-toplevel")
    if top is None or Path(top).resolve() != root:
        return None
    if _git(root, "ls-files", "--error-unmatch", "--", f"{pkg.name}/__init__.py") is None:
        return None
    return root


def source_revision(package_dir: str | os.PathLike | None = None
                    ) -> tuple[str, bool] | None:
    """``(HEAD commit, uncommitted changes under the package)`` of :func:`source_checkout`,
    or ``None`` when the package is not run from its own checkout."""
    pkg = Path(ntsmc_gym.__file__ if package_dir is None else package_dir).resolve()
    if pkg.is_file():
        pkg = pkg.parent
    root = source_checkout(pkg)
    if root is None:
        return None
    rev = _git(root, "rev-parse", "--verify", "HEAD")
    if rev is None:
        return None
    status = _git(root, "status", "--porcelain", "--", pkg.name)
    return rev, bool(status)


def provenance() -> dict[str, Any]:
    """Package version, Python, library versions and source revision (module docstring)."""
    rev = source_revision()
    return {
        "package": DISTRIBUTION,
        "version": ntsmc_gym.__version__,
        "python": platform.python_version(),
        "libraries": library_versions(),
        "git_revision": None if rev is None else rev[0],
        "git_dirty": None if rev is None else rev[1],
    }


def revision_text(prov: Mapping[str, Any]) -> str:
    """``commit 1a2b3c4d5e6f`` (``, with uncommitted changes in ntsmc_gym/``), or a note that
    the package is an installed build without a source revision."""
    rev = prov.get("git_revision")
    if not rev:
        return "installed package (no source revision)"
    return f"commit {rev[:12]}" + (", with uncommitted changes in ntsmc_gym/"
                                   if prov.get("git_dirty") else "")


def provenance_text(prov: Mapping[str, Any]) -> str:
    """One line for a report: ``ntsmc-gym 0.1.0 (commit ...), gymnasium 1.4.0, ..., Python
    3.11.7``."""
    libs = ", ".join(f"{k} {v if v is not None else 'not installed'}"
                     for k, v in dict(prov.get("libraries") or {}).items())
    return (f"{prov.get('package', DISTRIBUTION)} {prov.get('version')} ({revision_text(prov)})"
            + (f", {libs}" if libs else "") + f", Python {prov.get('python')}")
