"""The record ``X.json`` of a model saved as plain parts: what rebuilds the SB3 model.

:func:`model_record` describes a model (its algorithm, spaces, the constructor's
hyper-parameters read back from the attributes of the same names, ``policy_kwargs``, action
noise, seed, steps), refusing any value that is not plain JSON; :func:`parse_record` checks a
record read from a file and turns it back into the constructor's arguments (spaces, the
activation class from :data:`ACTIVATIONS`, ``train_freq``), refusing a record that names an
object. The layout is in :mod:`.checkpoints`.
"""

from __future__ import annotations

import inspect
import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces

from .algorithms import ALGOS, HYPERPARAMS, algo_class, check_hyperparam

__all__ = ["ACTIVATIONS", "MODEL_FORMAT", "MODEL_VERSION", "Record", "model_record",
           "parse_record"]

MODEL_FORMAT = "ntsmc-gym/sb3-model"
MODEL_VERSION = 1

#: activation functions, by ``torch.nn`` name (the only classes a record may name)
ACTIVATIONS = ("ReLU", "Tanh", "ELU", "LeakyReLU", "SiLU", "GELU")
#: constructor arguments that are not hyper-parameters (or are recorded on their own)
_NOT_HYPERPARAMS = frozenset({"self", "policy", "env", "device", "verbose", "seed",
                              "tensorboard_log", "policy_kwargs", "action_noise",
                              "_init_setup_model", "monitor_wrapper", "stats_window_size"})
#: class-valued arguments: only SB3's defaults (for Box observations), not recorded
_DEFAULT_CLASSES = {"replay_buffer_class": "ReplayBuffer",
                    "rollout_buffer_class": "RolloutBuffer",
                    "optimizer_class": "Adam", "features_extractor_class": "FlattenExtractor"}


def _algo_of(model: Any) -> str:
    for algo in ALGOS:
        if type(model) is algo_class(algo):
            return algo
    raise ValueError(f"a {type(model).__name__} is not one of the supported algorithms "
                     f"{list(ALGOS)}")


def _plain(what: str, value: Any) -> Any:
    """``value`` as plain JSON (numbers, strings, booleans, None, lists, string-keyed
    dicts); constant schedules become their value; anything else is refused."""
    if value is None or isinstance(value, bool | str):
        return value
    if isinstance(value, np.generic):
        return _plain(what, value.item())
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"{what} = {value!r} is not finite")
        return float(value)
    if hasattr(value, "frequency") and hasattr(value, "unit"):  # SB3's TrainFreq
        unit = getattr(value.unit, "value", value.unit)
        if unit not in ("step", "episode"):
            raise ValueError(f"{what}: unknown train_freq unit {unit!r}")
        return int(value.frequency) if unit == "step" else [int(value.frequency), unit]
    if isinstance(value, list | tuple):
        return [_plain(f"{what}[{i}]", v) for i, v in enumerate(value)]
    if isinstance(value, dict):
        if not all(isinstance(k, str) for k in value):
            raise ValueError(f"{what} has keys that are not strings")
        return {k: _plain(f"{what}[{k!r}]", v) for k, v in value.items()}
    if callable(value) and not isinstance(value, type):  # a schedule of the progress
        try:
            values = {float(value(p)) for p in (1.0, 0.5, 0.0)}
        except (TypeError, ValueError):
            values = set()
        if len(values) == 1:
            return _plain(what, values.pop())
        raise ValueError(f"{what} is a schedule that is not constant ({value!r}): only "
                         "constant values are recorded")
    raise ValueError(f"{what} is a {type(value).__name__} ({value!r}), not a plain value: "
                     "this model cannot be saved as plain parts")


def _bounds(values: np.ndarray, what: str) -> float | str | list[float | str]:
    """A Box bound as JSON: one value if all are equal, else the flat list (``±inf`` as
    strings)."""
    out: list[float | str] = []
    for v in np.asarray(values, dtype=np.float64).reshape(-1).tolist():
        if math.isnan(v):
            raise ValueError(f"{what} holds NaN")
        out.append(v if math.isfinite(v) else ("inf" if v > 0 else "-inf"))
    return out[0] if len(set(out)) == 1 else out


def _space_json(space: Any, what: str) -> dict[str, Any]:
    if type(space) is not spaces.Box:
        raise ValueError(f"{what} is a {type(space).__name__}, not a gymnasium Box")
    return {"type": "Box", "shape": [int(s) for s in space.shape],
            "dtype": np.dtype(space.dtype).name,
            "low": _bounds(space.low, f"{what}.low"), "high": _bounds(space.high, f"{what}.high")}


def _class_name(what: str, key: str, value: Any) -> None:
    """Refuse a class-valued argument unless it is SB3's default (then not recorded)."""
    if value is None:
        return
    default = _DEFAULT_CLASSES.get(key)
    if isinstance(value, type) and value.__name__ == default and \
            value.__module__.startswith(("stable_baselines3.", "torch.")):
        return
    raise ValueError(f"{what}: {key} = {value!r} is not SB3's default ({default}): a record "
                     "names no classes but the activation")


def _policy_kwargs_json(kwargs: Mapping[str, Any], what: str) -> dict[str, Any]:
    import torch.nn as nn

    out: dict[str, Any] = {}
    for key, value in kwargs.items():
        if key == "activation_fn":
            name = getattr(value, "__name__", None)
            if name not in ACTIVATIONS or getattr(nn, name) is not value:
                raise ValueError(f"{what}: activation {value!r} is not one of {ACTIVATIONS}")
            out[key] = name
        elif key.endswith("_class"):
            _class_name(what, key, value)
        else:
            out[key] = _plain(f"{what}[{key!r}]", value)
    return out


def _noise_json(noise: Any, what: str) -> dict[str, Any] | None:
    if noise is None:
        return None
    noise = getattr(noise, "base_noise", noise)  # SB3 wraps it per env when n_envs > 1
    if type(noise).__name__ != "NormalActionNoise" or not hasattr(noise, "_mu"):
        raise ValueError(f"{what} is a {type(noise).__name__}, not a NormalActionNoise")
    return {"type": "normal", "mean": _plain(what, np.asarray(noise._mu).tolist()),
            "sigma": _plain(what, np.asarray(noise._sigma).tolist())}


def model_record(model: Any) -> dict[str, Any]:
    """The JSON record (:mod:`.checkpoints`) that rebuilds ``model``, without the files'
    hashes.

    Raises:
        ValueError: not a PPO/SAC/TD3 ``MlpPolicy`` model on Box spaces, or an attribute
            that is no plain value (named).
    """
    import stable_baselines3
    import torch

    algo = _algo_of(model)
    cls = algo_class(algo)
    if type(model.policy) is not cls.policy_aliases["MlpPolicy"]:
        raise ValueError(f"the {algo} model's policy is a {type(model.policy).__name__}, not "
                         "its MlpPolicy")
    hyperparams: dict[str, Any] = {}
    for name, param in inspect.signature(cls.__init__).parameters.items():
        if name in _NOT_HYPERPARAMS or param.kind in (param.VAR_POSITIONAL,
                                                     param.VAR_KEYWORD):
            continue
        if not hasattr(model, name):  # not kept under its own name: SB3's default is used
            continue
        value = getattr(model, name)
        if name.endswith("_class"):
            _class_name(f"{algo} model", name, value)
            continue
        hyperparams[name] = _plain(f"{algo} model: {name}", value)
    return {
        "format": MODEL_FORMAT, "version": MODEL_VERSION, "algo": algo, "policy": "MlpPolicy",
        "observation_space": _space_json(model.observation_space, "observation_space"),
        "action_space": _space_json(model.action_space, "action_space"),
        "hyperparams": hyperparams,
        "policy_kwargs": _policy_kwargs_json(model.policy_kwargs or {}, "policy_kwargs"),
        "action_noise": _noise_json(getattr(model, "action_noise", None), "action_noise"),
        "seed": None if model.seed is None else int(model.seed),
        "state": {"num_timesteps": int(model.num_timesteps),
                  "n_updates": int(getattr(model, "_n_updates", 0)),
                  "episode_num": int(getattr(model, "_episode_num", 0))},
        "versions": {"stable_baselines3": stable_baselines3.__version__,
                     "torch": torch.__version__},
    }


# ------------------------------------------------------------------ reading the record
@dataclass(frozen=True)
class Record:
    """A checked ``X.json``: what :func:`~.checkpoints.build_model` needs, parsed."""

    path: Path
    algo: str
    observation_space: Any
    action_space: Any
    hyperparams: dict[str, Any]
    policy_kwargs: dict[str, Any]
    noise: tuple[list[float], list[float]] | None
    seed: int | None
    state: dict[str, int]
    weights_sha256: str
    train_state_sha256: str | None


def _space(data: Any, what: str) -> Any:
    if not isinstance(data, dict) or data.get("type") != "Box":
        raise ValueError(f"{what} is not a Box")
    shape = data.get("shape")
    if not (isinstance(shape, list) and shape and
            all(isinstance(s, int) and not isinstance(s, bool) and s > 0 for s in shape)):
        raise ValueError(f"{what}: shape {shape!r} is not a list of positive integers")
    if data.get("dtype") not in ("float32", "float64"):
        raise ValueError(f"{what}: dtype {data.get('dtype')!r} is not float32 or float64")
    dtype = np.dtype(data["dtype"])
    bounds = []
    size = int(np.prod(shape))
    for key in ("low", "high"):
        values = data.get(key)
        if not isinstance(values, list):
            values = [values] * size  # one value for every element
        if len(values) != size:
            raise ValueError(f"{what}: {key} must be one number or a list of {size}")
        out = []
        for v in values:
            if v in ("inf", "-inf"):
                out.append(float(v))
            elif isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v):
                out.append(float(v))
            else:
                raise ValueError(f"{what}: {key} holds {v!r}, not a number or '±inf'")
        bounds.append(np.array(out, dtype=np.float64).reshape(shape).astype(dtype))
    return spaces.Box(low=bounds[0], high=bounds[1], shape=tuple(shape), dtype=dtype)


def _json_value(what: str, value: Any) -> Any:
    """A plain JSON value (refuses nothing JSON can hold but checks the nesting)."""
    if value is None or isinstance(value, bool | int | float | str):
        return value
    if isinstance(value, list):
        return [_json_value(what, v) for v in value]
    if isinstance(value, dict):
        return {str(k): _json_value(what, v) for k, v in value.items()}
    raise ValueError(f"{what}: {value!r} is not a JSON value")


def parse_record(data: Any, path: Path, *, strict: bool = True) -> Record:
    """Check a record read from ``path`` and turn it into the constructor's arguments.

    Args:
        strict: refuse a hyper-parameter this SB3 version's constructor does not take (a
            model built to continue training must be the one recorded). Otherwise (a model
            for prediction, whose network the spaces and ``policy_kwargs`` fix and the
            strict weights load checks) such a name is dropped with a warning, so a record
            outlives an SB3 upgrade that removes an argument. Names of objects (``env``,
            ``*_class``...) are refused either way.

    Raises:
        ValueError: naming the first problem.
    """
    import torch.nn as nn

    where = f"model record {str(path)!r}"
    if not isinstance(data, dict) or data.get("format") != MODEL_FORMAT:
        raise ValueError(f"{where} is not an {MODEL_FORMAT!r} document")
    if data.get("version") != MODEL_VERSION:
        raise ValueError(f"{where}: unsupported version {data.get('version')!r}")
    algo = data.get("algo")
    if algo not in ALGOS:
        raise ValueError(f"{where}: unknown algo {algo!r} (expected one of {list(ALGOS)})")
    if data.get("policy") != "MlpPolicy":
        raise ValueError(f"{where}: policy {data.get('policy')!r} is not 'MlpPolicy'")
    params = inspect.signature(algo_class(algo).__init__).parameters
    hp = data.get("hyperparams")
    if not isinstance(hp, dict):
        raise ValueError(f"{where}: hyperparams must be an object")
    hyperparams: dict[str, Any] = {}
    for key, value in hp.items():
        if key in _NOT_HYPERPARAMS or key.endswith("_class") or (strict and key not in params):
            raise ValueError(f"{where}: {key!r} is not a hyper-parameter of {algo} "
                             f"(SB3 {algo.upper()}'s keyword arguments)")
        value = _json_value(f"{where}: {key}", value)
        if key not in params:
            warnings.warn(f"{where}: this SB3 {algo.upper()} takes no {key!r} (= {value!r}); "
                          "ignored for prediction", stacklevel=2)
            continue
        if key == "train_freq" and isinstance(value, list):
            value = tuple(value)
        elif key in HYPERPARAMS[algo]:  # the trainer's own ranges (sizes bound memory)
            try:
                check_hyperparam(algo, key, value)
            except ValueError as exc:
                raise ValueError(f"{where}: {exc}") from None
        hyperparams[key] = value
    pk = data.get("policy_kwargs")
    if not isinstance(pk, dict):
        raise ValueError(f"{where}: policy_kwargs must be an object")
    policy_kwargs: dict[str, Any] = {}
    for key, value in pk.items():
        if key == "activation_fn":
            if value not in ACTIVATIONS:
                raise ValueError(f"{where}: activation {value!r} is not one of {ACTIVATIONS}")
            policy_kwargs[key] = getattr(nn, value)
        elif key.endswith(("_class", "_fn")):
            raise ValueError(f"{where}: policy_kwargs[{key!r}] names an object; refusing it")
        else:
            policy_kwargs[key] = _json_value(f"{where}: policy_kwargs[{key!r}]", value)
    if "net_arch" in policy_kwargs:  # the trainer's bounds on the network's size
        try:
            check_hyperparam(algo, "policy_kwargs", {"net_arch": policy_kwargs["net_arch"]})
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None
    obs = _space(data.get("observation_space"), f"{where}: observation_space")
    act = _space(data.get("action_space"), f"{where}: action_space")
    noise = data.get("action_noise")
    parsed_noise = None
    if noise is not None:
        ok = isinstance(noise, dict) and noise.get("type") == "normal"
        vectors = [noise.get(k) for k in ("mean", "sigma")] if ok else []
        if not ok or not all(isinstance(v, list) and len(v) == act.shape[0] and
                             all(isinstance(x, int | float) and not isinstance(x, bool)
                                 and math.isfinite(x) for x in v) for v in vectors):
            raise ValueError(f"{where}: action_noise must be null or a normal noise with "
                             f"{act.shape[0]} finite means and sigmas")
        parsed_noise = ([float(x) for x in vectors[0]], [float(x) for x in vectors[1]])
    seed = data.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
        raise ValueError(f"{where}: seed {seed!r} is not an integer")
    state = data.get("state") or {}
    if not isinstance(state, dict) or not all(
            isinstance(state.get(k, 0), int) and not isinstance(state.get(k, 0), bool)
            and state.get(k, 0) >= 0 for k in ("num_timesteps", "n_updates", "episode_num")):
        raise ValueError(f"{where}: state must hold integers >= 0")
    hashes = []
    for key in ("weights_sha256", "train_state_sha256"):
        h = data.get(key)
        if not (h is None and key == "train_state_sha256") and not (
                isinstance(h, str) and len(h) == 64 and all(c in "0123456789abcdef" for c in h)):
            raise ValueError(f"{where}: {key} is not a SHA-256 hex digest")
        hashes.append(h)
    return Record(path, algo, obs, act, hyperparams, policy_kwargs, parsed_noise, seed,
                   {k: int(state.get(k, 0)) for k in ("num_timesteps", "n_updates",
                                                      "episode_num")},
                   hashes[0], hashes[1])
