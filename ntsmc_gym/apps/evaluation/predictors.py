"""Resolve a policy name or checkpoint path into something with SB3's ``predict``.

* controller names (``ntsmc_gym.policies.available_policies()``: pd, ctc, smc, ntsmc,
  ntsmc-sat, nn-ntsmc) -> ``make_policy(name, env)``;
* ``ppo``, ``sac``, ``td3`` -> the committed checkpoint ``ntsmc_gym/baselines/<algo>/model.zip``;
* a path to an SB3 ``.zip`` -> that model, with the observation statistics stored next to it
  (``X.zip`` -> ``X_obs_stats.json``) applied to every observation before ``model.predict``.

Loading never executes code from the files: the statistics are JSON, and the model is read
with :func:`ntsmc_gym.apps.training.checkpoints.load_model`, which refuses any pickled entry
it does not rebuild from plain fields itself.
"""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from ntsmc_gym import PACKAGE_DIR

__all__ = [
    "BASELINE_DIR",
    "GAINS_DIR",
    "RL_BASELINES",
    "SB3Predictor",
    "baseline_checkpoint",
    "check_checkpoint",
    "controller_names",
    "describe_policy",
    "detect_algo",
    "gains_path",
    "resolve_gains",
    "validate_policy_name",
]

BASELINE_DIR = PACKAGE_DIR / "baselines"
RL_BASELINES = ("ppo", "sac", "td3")


def controller_names() -> list[str]:
    from ntsmc_gym.policies import available_policies

    return list(available_policies())


def baseline_checkpoint(algo: str) -> Path:
    """Path of the committed checkpoint of ``algo`` (may not exist)."""
    return BASELINE_DIR / algo / "model.zip"


def _stats_candidates(path: Path) -> list[Path]:
    from ntsmc_gym.apps.training.paths import obs_stats_path

    return [obs_stats_path(path)]


def detect_algo(path: str | os.PathLike) -> str:
    """``"ppo"``, ``"sac"`` or ``"td3"`` from the checkpoint's own metadata."""
    path = Path(path)
    cfg = path.with_name("train_config.json")
    if cfg.is_file():
        try:
            algo = json.loads(cfg.read_text())["config"]["algo"]
            if algo in RL_BASELINES:
                return algo
        except (ValueError, KeyError, TypeError, OSError):
            pass
    with zipfile.ZipFile(path) as zf:
        text = zf.read("data").decode("utf-8", errors="replace")
    for algo in ("sac", "td3"):
        if f"stable_baselines3.{algo}" in text:
            return algo
    if "stable_baselines3.common.policies" in text or "n_epochs" in text:
        return "ppo"
    raise ValueError(f"{str(path)!r} is not a PPO, SAC or TD3 checkpoint")


def check_checkpoint(path: str | os.PathLike) -> tuple[Path, Path, str]:
    """Validate an SB3 checkpoint: returns ``(model path, stats path, algo)``.

    Raises ``ValueError`` with a clear message if the file is missing, not a zip, lacks SB3
    data, or has no VecNormalize statistics beside it.
    """
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"checkpoint {str(p)!r} does not exist")
    try:
        with zipfile.ZipFile(p) as zf:
            names = set(zf.namelist())
            bad = zf.testzip()
    except (zipfile.BadZipFile, OSError) as exc:
        raise ValueError(f"checkpoint {str(p)!r} is not a valid SB3 .zip ({exc})") from None
    if bad is not None or "data" not in names or "policy.pth" not in names:
        raise ValueError(f"checkpoint {str(p)!r} is corrupt or not an SB3 model "
                         f"(entries: {sorted(names)})")
    stats = next((c for c in _stats_candidates(p) if c.is_file()), None)
    if stats is None:
        raise ValueError(f"checkpoint {str(p)!r} has no observation statistics: expected "
                         f"{' or '.join(repr(str(c)) for c in _stats_candidates(p))}")
    return p, stats, detect_algo(p)


class SB3Predictor:
    """An SB3 model with its VecNormalize observation statistics, behind ``predict``.

    Args:
        path: the model ``.zip``.
        obs_dim: the observation size of the env it will run on (checked).
    """

    sliding_variable = None

    def __init__(self, path: str | os.PathLike, obs_dim: int | None = None) -> None:
        from ntsmc_gym.apps.training.checkpoints import load_model
        from ntsmc_gym.apps.training.obs_stats import load_obs_stats

        self.path, self.stats_path, self.algo = check_checkpoint(path)
        stats = load_obs_stats(self.stats_path)
        self._norm = stats if stats.norm_obs else None
        self.model = load_model(self.path, self.algo)
        expected = self.model.observation_space.shape
        if obs_dim is not None and expected != (obs_dim,):
            raise ValueError(f"checkpoint {str(self.path)!r} expects observations of shape "
                             f"{expected}, the env gives ({obs_dim},): use the observer it "
                             "was trained with (adaptive by default)")
        if self._norm is not None and (self._norm.obs_dim,) != expected:
            raise ValueError(f"VecNormalize statistics {str(self.stats_path)!r} have shape "
                             f"({self._norm.obs_dim},), the model expects {expected}")

    def predict(self, observation: np.ndarray, state: Any = None,
                episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        obs = observation if self._norm is None else self._norm.normalize(observation)
        return self.model.predict(obs, state=state, episode_start=episode_start,
                                  deterministic=deterministic)


def validate_policy_name(name: str) -> str:
    """Return the kind (``"controller"`` or ``"sb3"``); ``ValueError`` if unusable."""
    if name in controller_names():
        return "controller"
    if name in RL_BASELINES:
        ckpt = baseline_checkpoint(name)
        if not ckpt.is_file():
            raise ValueError(f"no committed {name} baseline at {str(ckpt)!r}: train one with "
                             f"`ntsmc-gym train --algo {name} ...` (docs/baselines.md)")
        check_checkpoint(ckpt)
        return "sb3"
    if name.endswith(".zip") or os.sep in name or Path(name).exists():
        check_checkpoint(name)
        return "sb3"
    raise ValueError(f"unknown policy {name!r}: expected one of "
                     f"{controller_names() + list(RL_BASELINES)} or an SB3 checkpoint .zip")


#: directory of the shipped tuned gains, ``<robot>_<scenario>_<policy>.json``
GAINS_DIR = PACKAGE_DIR / "gains"


def gains_path(policy: str, robot: str, scenario: str,
               directory: str | os.PathLike = GAINS_DIR) -> Path:
    """Where the tuned gains of ``policy`` for ``robot`` × ``scenario`` live (may not exist)."""
    return Path(directory) / f"{Path(str(robot)).stem}_{scenario}_{policy}.json"


def resolve_gains(policy: str, robot: str, scenario: str, gains: str = "tuned"
                  ) -> tuple[dict[str, Any], str]:
    """The gains a controller runs with, and where they came from.

    Args:
        gains: ``"default"`` (the config dataclass defaults), ``"tuned"`` (the shipped file of
            :func:`gains_path` where it exists, else the defaults) or a directory holding
            such files (a missing file is an error there).

    Returns:
        ``(params, source)``: keyword gains for ``make_policy`` and ``"default"`` or the
        file's name. RL checkpoints always give ``({}, "checkpoint")``.

    Raises:
        ValueError: an unusable file (named), or a missing one in a given directory.
    """
    if validate_policy_name(policy) != "controller":
        return {}, "checkpoint"
    if gains == "default":
        return {}, "default"
    from ntsmc_gym.apps.tuning.gains import load_gains

    directory = GAINS_DIR if gains == "tuned" else Path(gains)
    if gains != "tuned" and not directory.is_dir():
        raise ValueError(f"gains must be 'default', 'tuned' or a directory of gains files, "
                         f"got {gains!r}")
    path = gains_path(policy, robot, scenario, directory)
    if not path.is_file():
        if gains == "tuned":
            return {}, "default"
        raise ValueError(f"no gains file for {policy!r} on {robot!r}/{scenario!r}: expected "
                         f"{str(path)!r}")
    name, params = load_gains(path)
    if name != policy:
        raise ValueError(f"{str(path)!r} holds gains of {name!r}, not {policy!r}")
    return dict(params), path.name


def make_predictor(name: str, env: Any, params: dict[str, Any] | None = None) -> Any:
    """Build the predictor for ``name`` on ``env`` (see the module docstring); ``params``
    are a controller's gains (fields of its config dataclass)."""
    kind = validate_policy_name(name)
    if kind == "controller":
        from ntsmc_gym.policies import make_policy

        return make_policy(name, env, **(params or {}))
    if params:
        raise ValueError(f"{name!r} is an RL checkpoint: it takes no gains")
    path = baseline_checkpoint(name) if name in RL_BASELINES else Path(name)
    return SB3Predictor(path, obs_dim=int(env.observation_space.shape[0]))


def describe_policy(name: str) -> str:
    """Short label: the name, or ``algo:file`` for a checkpoint path."""
    if name in RL_BASELINES or not (name.endswith(".zip") or os.sep in name):
        return name
    return Path(name).stem
