"""File names of a training run and of the files stored beside every model.

A model is named by its weights file ``X.pt`` (the policy's ``state_dict``, tensors only)
and is accompanied by::

    X.json                 how to rebuild the SB3 model: algorithm, spaces, hyper-parameters,
                           network (:mod:`.checkpoints`), plain JSON
    X_obs_stats.json       observation (and return) normalization statistics, plain JSON
    X_agent.json           the agent's wrappers and what it was trained on (:mod:`.agent`)
    X_train_state.pt       training checkpoints: optimizer states (tensors and numbers only)
    X_replay_buffer.npz    SAC/TD3 checkpoints: the replay buffer, plain arrays

A legacy SB3 ``X.zip`` (earlier versions) takes the same ``X_*`` names beside it.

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
    "LEGACY_SUFFIX",
    "MODEL_SUFFIX",
    "checkpoint_path",
    "model_record_path",
    "model_stem",
    "obs_stats_path",
    "portable_path",
    "replay_buffer_path",
    "train_state_path",
]

#: a model's weights file (the path that names the model)
MODEL_SUFFIX = ".pt"
#: an SB3 ``.zip`` of earlier versions (loaded by :mod:`.legacy`)
LEGACY_SUFFIX = ".zip"
FINAL_MODEL = "model.pt"
BEST_MODEL = "best_model.pt"
CHECKPOINT_DIR = "checkpoints"
EVALUATIONS = "evaluations.json"
TRAIN_CONFIG = "train_config.json"


def model_stem(model_path: str | os.PathLike) -> str:
    """The name shared by a model's files: ``run/best_model.pt`` -> ``best_model``.

    >>> model_stem("run/best_model.pt"), model_stem("old/model.zip")
    ('best_model', 'model')
    """
    name = Path(model_path).name
    for suffix in (MODEL_SUFFIX, LEGACY_SUFFIX):
        if name.endswith(suffix):
            return name[:-len(suffix)]
    return name


def _stem(model_path: str | os.PathLike) -> tuple[Path, str]:
    return Path(model_path), model_stem(model_path)


def model_record_path(model_path: str | os.PathLike) -> Path:
    """``X.pt`` -> ``X.json`` (how to rebuild the SB3 model, plain JSON).

    >>> model_record_path("run/best_model.pt").as_posix()
    'run/best_model.json'
    """
    p, stem = _stem(model_path)
    return p.with_name(stem + ".json")


def obs_stats_path(model_path: str | os.PathLike) -> Path:
    """``X.pt`` -> ``X_obs_stats.json`` (normalization statistics, plain JSON)."""
    p, stem = _stem(model_path)
    return p.with_name(stem + "_obs_stats.json")


def replay_buffer_path(model_path: str | os.PathLike) -> Path:
    """``X.pt`` -> ``X_replay_buffer.npz`` (SAC/TD3 replay buffer, plain arrays)."""
    p, stem = _stem(model_path)
    return p.with_name(stem + "_replay_buffer.npz")


def train_state_path(model_path: str | os.PathLike) -> Path:
    """``X.pt`` -> ``X_train_state.pt`` (optimizer states, for resuming; tensors only)."""
    p, stem = _stem(model_path)
    return p.with_name(stem + "_train_state.pt")


def checkpoint_path(out: str | os.PathLike, timesteps: int) -> Path:
    """``out/checkpoints/step_<timesteps>.pt``."""
    return Path(out) / CHECKPOINT_DIR / f"step_{int(timesteps)}{MODEL_SUFFIX}"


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
