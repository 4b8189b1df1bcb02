"""Saving and loading SB3 models as plain parts: the weights as tensors, the rest as JSON.

A model is two files named by its weights file ``X.pt`` (:mod:`.paths`)::

    X.pt      the policy's ``state_dict``: ``torch.save`` of tensors only, read back with
              ``torch.load(weights_only=True)``, which refuses any pickled object
    X.json    how to rebuild the SB3 model around it (plain JSON, below)

with, beside them, the normalization statistics ``X_obs_stats.json`` (:mod:`.obs_stats`),
the agent record ``X_agent.json`` (:mod:`.agent`) and, in training checkpoints, the
optimizer states ``X_train_state.pt`` (tensors and numbers only, ``weights_only`` too) and
the replay buffer ``X_replay_buffer.npz`` (plain arrays, ``allow_pickle=False``).

:func:`load_model` builds a fresh model with SB3's public constructor,
``PPO("MlpPolicy", env, **hyperparams)``, on a stand-in env that only carries the recorded
spaces (or on the env to continue training on), and loads the weights into its policy with
``load_state_dict(strict=True)``. Nothing is unpickled, and nothing depends on how SB3
serializes its own attributes. ``X.json``::

    {"format": "ntsmc-gym/sb3-model", "version": 1, "algo": "sac", "policy": "MlpPolicy",
     "observation_space": {"type": "Box", "shape": [60], "dtype": "float32",
                           "low": "-inf", "high": "inf"},
     "action_space": {"type": "Box", "shape": [6], "dtype": "float32",
                      "low": -1.0, "high": 1.0},
     "hyperparams": {"learning_rate": 0.00073, "buffer_size": 200000, "train_freq": 4, ...},
     "policy_kwargs": {"net_arch": [64, 64], "activation_fn": "ReLU", ...},
     "action_noise": null | {"type": "normal", "mean": [...], "sigma": [...]},
     "seed": 0,
     "state": {"num_timesteps": 60000, "n_updates": 14498, "episode_num": 309},
     "weights_sha256": "<hex>", "train_state_sha256": "<hex>" | null,
     "versions": {"stable_baselines3": "2.9.2", "torch": "2.13.0"}}

Hyper-parameters are the constructor's keyword arguments, read back from the model's
attributes of the same name when it is saved; a schedule is written as its value (and
refused unless it is constant), ``train_freq`` as its number of steps (``[n, "episode"]``
otherwise), activations by their ``torch.nn`` name; a value that is no plain number, string
or list (a custom class, a callable) is refused when saving, not guessed. A bound of a Box
is one value for all elements or the flat list, each a number or ``"inf"``/``"-inf"``. The
weights' SHA-256 binds the two files:
weights that are not the ones the record was written with are refused. Shipped files are
also checked against the manifest (:mod:`.manifest`) before they are read.

The record is written and checked by :mod:`.model_record`. SB3 ``.zip`` files of earlier
versions are still read, by the frozen :mod:`.legacy` loader
(no unpickling; ``--trust-checkpoint`` lets SB3 unpickle what it does not rebuild);
``scripts/convert_sb3_zip.py`` converts them to these files.
"""

from __future__ import annotations

import inspect
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

from ntsmc_gym.apps.outputs import atomic_write_json
from ntsmc_gym.atomic import atomic_path

from .agent import agent_path, save_agent_spec
from .algorithms import ALGOS, algo_class
from .legacy import detect_legacy_algo, load_legacy_model
from .legacy import read_model_data as _read_legacy_data
from .manifest import check_shipped, read_checked_json, sha256
from .model_record import MODEL_FORMAT, Record, model_record, parse_record
from .obs_stats import ObsStats, load_obs_stats, save_obs_stats
from .paths import (
    LEGACY_SUFFIX,
    MODEL_SUFFIX,
    model_record_path,
    obs_stats_path,
    replay_buffer_path,
    train_state_path,
)

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm

__all__ = ["MODEL_FORMAT", "CheckpointInfo", "SpacesOnly", "build_model", "checkpoint_info",
           "load_model", "load_replay_buffer", "model_record", "model_stats",
           "read_model_data", "read_model_record", "save_model", "save_replay_buffer",
           "write_model_files"]

_LOAD_KWARGS = ("tensorboard_log", "verbose")


# ------------------------------------------------------------------ replay buffers
def save_replay_buffer(buffer: Any, path: str | os.PathLike) -> Path:
    """Write an SB3 ``ReplayBuffer``'s arrays and position to ``path`` (npz), atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {k: getattr(buffer, k) for k in ("observations", "actions", "rewards", "dones",
                                              "timeouts")}
    if getattr(buffer, "next_observations", None) is not None and \
            not getattr(buffer, "optimize_memory_usage", False):
        arrays["next_observations"] = buffer.next_observations
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, pos=np.int64(buffer.pos), full=np.bool_(buffer.full), **arrays)
    return path


def load_replay_buffer(model: Any, path: str | os.PathLike) -> None:
    """Fill ``model.replay_buffer`` from :func:`save_replay_buffer`'s file (shapes checked)."""
    buffer = model.replay_buffer
    with np.load(path, allow_pickle=False) as data:
        for key in data.files:
            if key in ("pos", "full"):
                continue
            current = getattr(buffer, key, None)
            if current is None or current.shape != data[key].shape:
                raise ValueError(f"replay buffer {str(path)!r}: {key} has shape "
                                 f"{data[key].shape}, the model's buffer "
                                 f"{None if current is None else current.shape}")
            current[...] = data[key]
        buffer.pos = int(data["pos"])
        buffer.full = bool(data["full"])


def read_model_record(path: str | os.PathLike) -> dict[str, Any]:
    """The record ``X.json`` of model ``X.pt`` (checked: format, spaces, hyper-parameter
    names, hashes; a shipped file against its manifest), as JSON."""
    p = model_record_path(path)
    data = read_checked_json(p, "model record")
    parse_record(data, p, strict=False)
    return data  # type: ignore[return-value]


# ------------------------------------------------------------------ building and loading
class SpacesOnly(gym.Env):
    """A stand-in env carrying the spaces a model was trained with, for building a model to
    predict with (SB3's constructor takes an env); it cannot be reset or stepped."""

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, observation_space: Any, action_space: Any) -> None:
        self.observation_space = observation_space
        self.action_space = action_space

    def reset(self, *, seed: int | None = None, options: Any = None) -> Any:
        raise RuntimeError("a model loaded for prediction has no environment")

    def step(self, action: Any) -> Any:
        raise RuntimeError("a model loaded for prediction has no environment")


def _same_box(a: Any, b: Any) -> bool:
    return (a.shape == b.shape and a.dtype == b.dtype and np.array_equal(a.low, b.low)
            and np.array_equal(a.high, b.high))


def build_model(record: Mapping[str, Any], env: Any = None, path: str | os.PathLike = "",
                **kwargs: Any) -> BaseAlgorithm:
    """A fresh SB3 model (untrained weights) from a record: ``cls("MlpPolicy", env, ...)``.

    Args:
        record: :func:`model_record`'s JSON (or a read ``X.json``).
        env: the (Vec)Env to train on; ``None``: a stand-in carrying the recorded spaces.
        path: where the record came from (for messages).
        kwargs: ``tensorboard_log``, ``verbose``.
    """
    from stable_baselines3.common.noise import NormalActionNoise

    unknown = set(kwargs) - set(_LOAD_KWARGS)
    if unknown:
        raise TypeError(f"build_model takes no {sorted(unknown)}")
    rec = parse_record({"weights_sha256": "0" * 64, **record}, Path(path),
                       strict=env is not None)
    if env is None:
        env = SpacesOnly(rec.observation_space, rec.action_space)
    else:
        for name in ("observation_space", "action_space"):
            if not _same_box(getattr(env, name), getattr(rec, name)):
                raise ValueError(f"model {str(path)!r} was trained with {name} "
                                 f"{getattr(rec, name)}, the env has {getattr(env, name)}")
    noise = None if rec.noise is None else NormalActionNoise(np.array(rec.noise[0]),
                                                             np.array(rec.noise[1]))
    extra = {"action_noise": noise} if "action_noise" in inspect.signature(
        algo_class(rec.algo).__init__).parameters else {}
    try:
        model = algo_class(rec.algo)("MlpPolicy", env, policy_kwargs=dict(rec.policy_kwargs),
                                     seed=rec.seed, device="cpu",
                                     **{"verbose": 0, **kwargs}, **extra, **rec.hyperparams)
    except (TypeError, ValueError, AssertionError, KeyError) as exc:
        raise ValueError(f"model record {str(path)!r}: SB3 cannot build a {rec.algo} model "
                         f"from it ({type(exc).__name__}: {exc})") from None
    model.num_timesteps = rec.state["num_timesteps"]
    model._n_updates = rec.state["n_updates"]
    model._episode_num = rec.state["episode_num"]
    return model


def _load_tensors(path: Path, what: str, rec: Record, expected: str | None) -> Any:
    """``torch.load(path, weights_only=True)`` (tensors, numbers and containers only), after
    the manifest (a shipped file) and the record's SHA-256 of the file."""
    import torch

    if not path.is_file():
        raise FileNotFoundError(f"{what} {str(path)!r} does not exist")
    check_shipped(path)
    if expected is not None and sha256(path) != expected:
        raise ValueError(f"{what} {str(path)!r} is not the file its record {str(rec.path)!r} "
                         "was written with (SHA-256 differs): refusing the pair")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise FileNotFoundError(f"{what} {str(path)!r} does not exist") from None
    except Exception as exc:  # noqa: BLE001 - torch raises many kinds for a bad file
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ValueError(f"{what} {str(path)!r} is not a tensors-only file: "
                         f"torch.load(weights_only=True) refused it ({first[:200]})") from None


def _load_weights(model: Any, rec: Record, weights: Path) -> None:
    import torch

    state = _load_tensors(weights, "weights", rec, rec.weights_sha256)
    if not isinstance(state, dict) or not all(
            isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items()):
        raise ValueError(f"weights {str(weights)!r} are not a state_dict of tensors")
    try:
        model.policy.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        raise ValueError(f"weights {str(weights)!r} do not fit the {rec.algo} network of "
                         f"{str(rec.path)!r} ({str(exc).splitlines()[0]})") from None


def _load_train_state(model: Any, rec: Record, path: Path) -> None:
    """Optimizer states (and SAC's entropy coefficient) of a training checkpoint."""
    import torch

    data = _load_tensors(path, "training state", rec, rec.train_state_sha256)
    expected = set(model.get_parameters()) - {"policy"}
    optimizers = data.get("optimizers") if isinstance(data, dict) else None
    variables = data.get("variables", {}) if isinstance(data, dict) else None
    if not isinstance(optimizers, dict) or set(optimizers) != expected or \
            not isinstance(variables, dict) or not set(variables) <= {"log_ent_coef"}:
        raise ValueError(f"training state {str(path)!r} holds "
                         f"{sorted(optimizers) if isinstance(optimizers, dict) else optimizers}"
                         f", the {rec.algo} model's optimizers are {sorted(expected)}")
    for name, state in optimizers.items():
        target = model
        for part in name.split("."):
            target = getattr(target, part)
        try:
            target.load_state_dict(state)
        except (ValueError, KeyError, TypeError, RuntimeError) as exc:
            raise ValueError(f"training state {str(path)!r}: {name} does not fit "
                             f"({type(exc).__name__}: {exc})") from None
    if "log_ent_coef" in variables:
        current = getattr(model, "log_ent_coef", None)
        value = variables["log_ent_coef"]
        if not isinstance(current, torch.Tensor) or not isinstance(value, torch.Tensor) or \
                value.shape != current.shape:
            raise ValueError(f"training state {str(path)!r}: log_ent_coef does not fit")
        with torch.no_grad():
            current.copy_(value)


def load_model(path: str | os.PathLike, algo: str | None = None, *, env: Any = None,
               hyperparams: Mapping[str, Any] | None = None, trust: bool = False,
               **kwargs: Any) -> BaseAlgorithm:
    """The SB3 model ``X.pt`` (with ``X.json``), built fresh and given its weights.

    Args:
        path: the weights ``X.pt``; a legacy SB3 ``X.zip`` goes to :mod:`.legacy`.
        algo: ``"ppo"``, ``"sac"`` or ``"td3"`` if the caller expects one (checked against
            the record); ``None`` takes the record's.
        env: the (Vec)Env to continue training on (its spaces must be the record's; the
            optimizer states ``X_train_state.pt`` are restored if present); ``None`` for
            prediction only.
        hyperparams: unused for ``.pt`` models (the record holds them); for a legacy zip,
            the run's (:func:`~.legacy.load_legacy_model`).
        trust: only for a legacy zip (``--trust-checkpoint``): lets SB3 unpickle what the
            legacy loader does not rebuild. A ``.pt`` model never needs it.
        kwargs: ``tensorboard_log``, ``verbose``.

    Raises:
        ValueError: a record or weights file that is unreadable, not tensors only, of
            another algorithm, or that do not belong together; a shipped file that does not
            match its manifest. FileNotFoundError: a missing file.
    """
    p = Path(path)
    if algo is not None and algo not in ALGOS:
        raise ValueError(f"unknown algo {algo!r}: expected one of {list(ALGOS)}")
    if p.name.endswith(LEGACY_SUFFIX):
        if algo is None:
            algo = detect_legacy_algo(_read_legacy_data(p))
            if algo is None:
                raise ValueError(f"{str(p)!r} is not a PPO, SAC or TD3 model")
        return load_legacy_model(p, algo, env=env, hyperparams=hyperparams, trust=trust,
                                 **kwargs)
    if not p.name.endswith(MODEL_SUFFIX):
        raise ValueError(f"model {str(p)!r}: expected the weights file X{MODEL_SUFFIX} (with "
                         f"X.json beside it), or a legacy SB3 X{LEGACY_SUFFIX}")
    if not p.is_file():
        raise FileNotFoundError(f"model weights {str(p)!r} do not exist")
    rp = model_record_path(p)
    data = read_checked_json(rp, "model record")
    rec = parse_record(data, rp, strict=env is not None)
    if algo is not None and rec.algo != algo:
        raise ValueError(f"model {str(p)!r} is a {rec.algo} model, not {algo}")
    model = build_model(data, env, rp, **kwargs)  # type: ignore[arg-type]
    _load_weights(model, rec, p)
    ts = train_state_path(p)
    if env is not None and rec.train_state_sha256 is not None:
        if not ts.is_file():
            raise FileNotFoundError(f"model {str(p)!r}: its record names optimizer states "
                                    f"{str(ts)!r}, which do not exist (needed to continue "
                                    "training)")
        _load_train_state(model, rec, ts)
    return model


@dataclass(frozen=True)
class CheckpointInfo:
    """What a model file says about itself without building it."""

    algo: str | None
    obs_shape: tuple[int, ...]
    num_timesteps: int


def checkpoint_info(path: str | os.PathLike, *, strict: bool = False) -> CheckpointInfo:
    """Algorithm, observation shape and steps of model ``path`` (``.pt`` or a legacy zip);
    ``strict``: its record must build a model to continue training (``parse_record``)."""
    p = Path(path)
    if p.name.endswith(LEGACY_SUFFIX):
        data = _read_legacy_data(p)
        return CheckpointInfo(detect_legacy_algo(data),
                              tuple(int(s) for s in (data.get("observation_space") or {})
                                    .get("_shape", ())),
                              int(data.get("num_timesteps", 0)))
    rp = model_record_path(p)
    rec = parse_record(read_checked_json(rp, "model record"), rp, strict=strict)
    return CheckpointInfo(rec.algo, tuple(rec.observation_space.shape),
                          rec.state["num_timesteps"])


def read_model_data(path: str | os.PathLike) -> dict[str, Any]:
    """The ``data`` entry of a legacy SB3 ``.zip`` as JSON (:func:`.legacy.read_model_data`)."""
    return _read_legacy_data(path)


# ------------------------------------------------------------------ saving
def _save_tensors(obj: Any, path: Path) -> str:
    """``torch.save(obj)`` atomically; returns the file's SHA-256."""
    import torch

    with atomic_path(path) as tmp:
        torch.save(obj, tmp)
        digest = sha256(tmp)
    return digest


def _train_state(model: Any) -> dict[str, Any]:
    import torch

    optimizers = {k: v for k, v in model.get_parameters().items() if k != "policy"}
    variables = {}
    log_ent_coef = getattr(model, "log_ent_coef", None)
    if isinstance(log_ent_coef, torch.Tensor):
        variables["log_ent_coef"] = log_ent_coef.detach().clone()
    return {"optimizers": optimizers, "variables": variables}


def write_model_files(model: Any, path: str | os.PathLike, *, train_state: bool = True) -> Path:
    """Write ``model`` as ``X.pt`` (policy weights) and ``X.json`` (its record), and with
    ``train_state`` its optimizer states ``X_train_state.pt`` (else any such file is
    removed). The record is written last and names the other files' SHA-256."""
    p = Path(path)
    if not p.name.endswith(MODEL_SUFFIX):
        raise ValueError(f"model path {str(p)!r} must end with {MODEL_SUFFIX}")
    record = model_record(model)  # refuses a model it cannot describe before any write
    p.parent.mkdir(parents=True, exist_ok=True)
    ts = train_state_path(p)
    if train_state:
        record["train_state_sha256"] = _save_tensors(_train_state(model), ts)
    else:
        ts.unlink(missing_ok=True)
        record["train_state_sha256"] = None
    record["weights_sha256"] = _save_tensors(model.policy.state_dict(), p)
    atomic_write_json(model_record_path(p), record)
    return p


def save_model(model: Any, path: str | os.PathLike, *, replay_buffer: bool = False,
               agent: Any = None, train_state: bool = True) -> Path:
    """Save ``model`` to ``path`` (``X.pt`` + ``X.json``, :func:`write_model_files`) with its
    normalization statistics beside it (``X_obs_stats.json``), its agent record if given (an
    :class:`~.agent.AgentSpec`, ``X_agent.json``), its optimizer states (``train_state``)
    and, if asked and the model has one, its replay buffer. Each file is written
    atomically, the model's record last."""
    path = Path(path)
    if not path.name.endswith(MODEL_SUFFIX):
        raise ValueError(f"model path {str(path)!r} must end with {MODEL_SUFFIX}")
    path.parent.mkdir(parents=True, exist_ok=True)
    vn = model.get_vec_normalize_env()
    if vn is not None:
        save_obs_stats(vn, obs_stats_path(path))
    if agent is not None:
        save_agent_spec(agent, agent_path(path), int(model.action_space.shape[0]))
    if replay_buffer and getattr(model, "replay_buffer", None) is not None:
        save_replay_buffer(model.replay_buffer, replay_buffer_path(path))
    return write_model_files(model, path, train_state=train_state)


def model_stats(path: str | os.PathLike) -> ObsStats:
    """The statistics beside model ``path`` (``X_obs_stats.json``)."""
    return load_obs_stats(obs_stats_path(path))
