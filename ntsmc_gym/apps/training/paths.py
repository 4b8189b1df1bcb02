"""File names of a training run and of the files stored beside every model.

A model ``X.zip`` is accompanied by::

    X_obs_stats.json       observation (and return) normalization statistics, plain JSON
    X_replay_buffer.npz    SAC/TD3 checkpoints: the replay buffer, plain arrays

Paths written into records (``train_config.json``) go through :func:`portable_path`, so no
record names a directory of the machine it was made on.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

__all__ = [
    "BEST_MODEL",
    "CHECKPOINT_DIR",
    "EVALUATIONS",
    "FINAL_MODEL",
    "TRAIN_CONFIG",
    "checkpoint_path",
    "obs_stats_path",
    "portable_path",
    "replay_buffer_path",
]

FINAL_MODEL = "model.zip"
BEST_MODEL = "best_model.zip"
CHECKPOINT_DIR = "checkpoints"
EVALUATIONS = "evaluations.json"
TRAIN_CONFIG = "train_config.json"


def _stem(model_path: str | os.PathLike) -> tuple[Path, str]:
    p = Path(model_path)
    return p, (p.name[:-4] if p.name.endswith(".zip") else p.name)


def obs_stats_path(model_path: str | os.PathLike) -> Path:
    """``X.zip`` -> ``X_obs_stats.json`` (normalization statistics, plain JSON)."""
    p, stem = _stem(model_path)
    return p.with_name(stem + "_obs_stats.json")


def replay_buffer_path(model_path: str | os.PathLike) -> Path:
    """``X.zip`` -> ``X_replay_buffer.npz`` (SAC/TD3 replay buffer, plain arrays)."""
    p, stem = _stem(model_path)
    return p.with_name(stem + "_replay_buffer.npz")


def checkpoint_path(out: str | os.PathLike, timesteps: int) -> Path:
    """``out/checkpoints/step_<timesteps>.zip``."""
    return Path(out) / CHECKPOINT_DIR / f"step_{int(timesteps)}.zip"


def portable_path(path: str | os.PathLike | None,
                  anchors: Sequence[str | os.PathLike] = ()) -> str | None:
    """``path`` as it may be recorded in a shipped file: relative to the working directory
    when it lies inside it, else relative to the first of ``anchors`` containing it, else
    only its last component. Relative paths are kept (normalized); ``None`` stays ``None``.

    >>> portable_path("runs//sac/")
    'runs/sac'
    """
    if path is None:
        return None
    p = Path(path)
    if not p.is_absolute():
        return Path(os.path.normpath(p)).as_posix()
    p = Path(os.path.normpath(p))
    for base in (Path.cwd(), *(Path(a).absolute() for a in anchors)):
        try:
            rel = p.relative_to(Path(os.path.normpath(base)))
        except ValueError:
            continue
        return rel.as_posix() or "."
    return p.name
