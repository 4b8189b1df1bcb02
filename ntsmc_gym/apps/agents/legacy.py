"""Reading SB3 ``.zip`` models of earlier versions without unpickling anything (frozen).

Models are now saved as plain parts (:mod:`.checkpoints`: ``X.pt`` weights, tensors only, and
``X.json``). This module only keeps the ``.zip`` files of earlier versions readable: user
runs made before the change and, through ``scripts/convert_sb3_zip.py``, their conversion
to the new files. It depends on SB3's private serialization (the printed forms of the
pickled entries), which is why nothing new is written in that format.

An SB3 ``.zip`` holds its network weights as ``.pth`` files (SB3 reads them with
``torch.load(weights_only=True)``: tensors only) and its other attributes in a JSON entry
``data``, where every non-JSON attribute (policy class, spaces, schedules, action noise, the
last observation...) is a *cloudpickle*: ``SAC.load(path)`` runs whatever code the file
carries. :func:`load_legacy_model` reads ``data`` as plain JSON instead and hands SB3 a safe
replacement for every pickled entry (``custom_objects``), rebuilt from the plain fields stored
beside it or from this package's own defaults; a pickled entry it does not know is refused.
Only ``trust=True`` (the CLI's ``--trust-checkpoint``) lets SB3 unpickle entries this loader
does not rebuild, for a file the user vouches for.
"""

from __future__ import annotations

import json
import os
import pickle
import re
import zipfile
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
from gymnasium import spaces

from .algorithms import ALGOS, HYPERPARAMS, algo_class
from .manifest import check_shipped

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm

__all__ = ["detect_legacy_algo", "load_legacy_model", "read_model_data"]

#: Pickled entries that only cache training state: replaced by ``None`` (SB3 re-creates them).
_RESET_TO_NONE = ("_last_obs", "_last_episode_starts", "_last_original_obs", "ep_info_buffer",
                  "ep_success_buffer", "replay_buffer_class", "rollout_buffer_class")

_ACTIVATIONS = ("ReLU", "Tanh", "ELU", "LeakyReLU", "SiLU", "GELU")
_SCHEDULE = re.compile(r"^ConstantSchedule\(val=([-+0-9.eE]+|inf)\)$")


def read_model_data(path: str | os.PathLike) -> dict[str, Any]:
    """The ``data`` entry of an SB3 ``.zip`` as plain JSON (pickled entries left encoded)."""
    try:
        with zipfile.ZipFile(path) as zf:
            text = zf.read("data").decode("utf-8")
    except (zipfile.BadZipFile, KeyError, OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{str(path)!r} is not an SB3 model .zip ({exc})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{str(path)!r}: its 'data' entry is not JSON ({exc})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{str(path)!r}: its 'data' entry is not a JSON object")
    return data


def detect_legacy_algo(data: Mapping[str, Any]) -> str | None:
    """``"ppo"``, ``"sac"`` or ``"td3"`` from the policy class module named in ``data``."""
    module = str((data.get("policy_class") or {}).get("__module__", ""))
    for algo in ALGOS:
        if module == algo_class(algo).policy_aliases["MlpPolicy"].__module__:
            return algo
    return None


def _pickled(item: Any) -> bool:
    return isinstance(item, dict) and ":serialized:" in item


def _numbers(text: Any, what: str) -> np.ndarray:
    """``"[-1. -1.  0.5]"`` (numpy's str of a 1-D array) -> array; refuses summaries."""
    if not isinstance(text, str) or "..." in text:
        raise ValueError(f"{what}: cannot read {text!r}")
    try:
        return np.array([float(t) for t in text.strip().strip("[]").split()], dtype=np.float64)
    except ValueError:
        raise ValueError(f"{what}: cannot read {text!r}") from None


def _box(item: Mapping[str, Any], what: str) -> Any:
    if item.get(":type:") != "<class 'gymnasium.spaces.box.Box'>":
        raise ValueError(f"{what} is a {item.get(':type:')}, not a gymnasium Box")
    shape = tuple(int(s) for s in item["_shape"])
    low, high = _numbers(item["low"], what), _numbers(item["high"], what)
    if len(shape) != 1 or low.shape != shape or high.shape != shape:
        raise ValueError(f"{what}: a Box of shape {shape} with bounds {low.shape}/{high.shape}")
    dtype = np.dtype(item["dtype"])
    return spaces.Box(low=low.astype(dtype), high=high.astype(dtype), shape=shape, dtype=dtype)


def _schedule(item: Mapping[str, Any], what: str) -> Any:
    from stable_baselines3.common.utils import FloatSchedule

    m = _SCHEDULE.match(str(item.get("value_schedule", "")))
    if not m:
        raise ValueError(f"{what} is not a constant schedule ({item.get('value_schedule')!r})")
    return FloatSchedule(float(m.group(1)))


def _policy_kwargs(item: Mapping[str, Any], what: str) -> dict[str, Any]:
    import torch.nn as nn

    out: dict[str, Any] = {}
    for key, value in item.items():
        if key in (":type:", ":serialized:"):
            continue
        if key == "activation_fn":
            name = next((a for a in _ACTIVATIONS
                         if value == f"<class 'torch.nn.modules.activation.{a}'>"), None)
            if name is None:
                raise ValueError(f"{what}: activation {value!r} is not one of {_ACTIVATIONS}")
            out[key] = getattr(nn, name)
        elif isinstance(value, str) and value.startswith("<"):
            raise ValueError(f"{what}: entry {key!r} is an object ({value!r}); refusing it")
        else:
            out[key] = value
    return out


def _safe_objects(data: Mapping[str, Any], algo: str, path: str,
                  hyperparams: Mapping[str, Any]) -> dict[str, Any]:
    """``custom_objects`` replacing every pickled entry of ``data``."""
    from stable_baselines3.common.noise import NormalActionNoise

    cls = algo_class(algo)
    hp = {**HYPERPARAMS[algo], **hyperparams}
    objects: dict[str, Any] = {}
    for key, item in data.items():
        if not _pickled(item):
            continue
        what = f"{path}: {key}"
        if key in _RESET_TO_NONE:
            objects[key] = None
        elif key == "policy_class":
            policy = cls.policy_aliases["MlpPolicy"]
            if item.get("__module__") != policy.__module__:
                raise ValueError(f"{what} comes from {item.get('__module__')!r}, not the "
                                 f"{algo} MlpPolicy ({policy.__module__})")
            objects[key] = policy
        elif key in ("observation_space", "action_space"):
            objects[key] = _box(item, what)
        elif key in ("lr_schedule", "clip_range", "clip_range_vf"):
            objects[key] = _schedule(item, what)
        elif key == "policy_kwargs":
            objects[key] = _policy_kwargs(item, what)
        elif key == "train_freq":
            objects[key] = int(hp.get("train_freq", 1))
        elif key == "action_noise":
            if item.get(":type:") != \
                    "<class 'stable_baselines3.common.noise.NormalActionNoise'>":
                raise ValueError(f"{what} is a {item.get(':type:')}, not a NormalActionNoise")
            mu, sigma = _numbers(item["_mu"], what), _numbers(item["_sigma"], what)
            objects[key] = NormalActionNoise(mu, sigma)
        else:
            raise ValueError(f"{what} is a pickled {item.get(':type:')} this loader does not "
                             "know: refusing to unpickle it")
    return objects


def load_legacy_model(path: str | os.PathLike, algo: str, *, env: Any = None,
                      hyperparams: Mapping[str, Any] | None = None, trust: bool = False,
                      **kwargs: Any) -> BaseAlgorithm:
    """``algo_class(algo).load(path, env, device="cpu", **kwargs)`` without unpickling.

    Args:
        path: the SB3 ``.zip`` of an earlier version.
        algo: ``"ppo"``, ``"sac"`` or ``"td3"`` (the file's policy class is checked).
        env: the (Vec)Env to continue training on; ``None`` for prediction only.
        hyperparams: the run's hyper-parameters, for the one entry SB3 stores without its
            value (``train_freq``); :data:`HYPERPARAMS` otherwise.
        trust: if a pickled entry is not understood, let SB3 unpickle it (runs code from
            the file: only for a file the user trusts).

    Raises:
        ValueError: not an SB3 model of ``algo``, a pickled entry that is not understood
            (without ``trust``), or a shipped file that does not match its manifest.
    """
    if algo not in ALGOS:
        raise ValueError(f"unknown algo {algo!r}: expected one of {list(ALGOS)}")
    check_shipped(path)
    data = read_model_data(path)
    try:
        objects = _safe_objects(data, algo, str(path), hyperparams or {})
    except ValueError as exc:
        if not trust:
            raise ValueError(f"{exc} (only if you trust this file: --trust-checkpoint lets "
                             "SB3 unpickle it, which runs code it carries)") from None
        objects = {k: None for k in _RESET_TO_NONE if k in data}
    try:
        return algo_class(algo).load(str(path), env=env, device="cpu", custom_objects=objects,
                                     **kwargs)
    except (KeyError, RuntimeError, AssertionError, TypeError) as exc:
        raise ValueError(f"could not load {algo} model {str(path)!r} "
                         f"({type(exc).__name__}: {exc})") from None
    except (pickle.UnpicklingError, EOFError) as exc:  # a corrupt weights file (policy.pth)
        raise ValueError(f"could not load {algo} model {str(path)!r}: a weights file in the "
                         f"zip (policy.pth, ...) is corrupt ({type(exc).__name__})") from None
