"""Normalization statistics of a model in plain JSON (loading them never executes code).

SB3's ``VecNormalize.save`` pickles the whole wrapper; this module stores only what a reader
needs, as numbers: the running mean/variance/count of the observations (and of the
discounted return, for resuming a run that normalizes rewards), the clip bounds and epsilon.
Floats are written with Python's shortest round-trip repr, so a save/load cycle is exact.

File layout (``X_obs_stats.json`` beside the model ``X.pt``)::

    {"format": "ntsmc-gym/obs-stats", "version": 1,
     "norm_obs": true, "clip_obs": 10.0, "epsilon": 1e-08,
     "obs": {"mean": [...], "var": [...], "count": 1234.0},
     "norm_reward": false, "clip_reward": 10.0, "gamma": 0.99,
     "ret": {"mean": 0.0, "var": 1.0, "count": 1e-04}}
"""

from __future__ import annotations

import json
import math
import os
import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ntsmc_gym.apps.outputs import atomic_write_text

from .manifest import read_checked_json

if TYPE_CHECKING:
    from stable_baselines3.common.vec_env import VecEnv, VecNormalize

__all__ = ["FORMAT", "ObsStats", "load_obs_stats", "load_trusted_vecnormalize",
           "save_obs_stats"]

FORMAT = "ntsmc-gym/obs-stats"
VERSION = 1


@dataclass(frozen=True)
class ObsStats:
    """Observation (and return) normalization of one model.

    ``normalize(obs) = clip((obs - mean) / sqrt(var + epsilon), -clip_obs, clip_obs)``
    (float32), as SB3's VecNormalize computes it.

    Attributes:
        norm_obs: whether observations are normalized at all.
        mean, var: (d,) running mean and variance of the observations (units of the obs).
        count: samples behind them. clip_obs: bound of the normalized observation.
        epsilon: added to the variance.
        norm_reward, clip_reward, gamma, ret_mean, ret_var, ret_count: the return
            normalization (training only; a predictor ignores them).
    """

    norm_obs: bool
    mean: np.ndarray
    var: np.ndarray
    count: float
    clip_obs: float
    epsilon: float
    norm_reward: bool = False
    clip_reward: float = 10.0
    gamma: float = 0.99
    ret_mean: float = 0.0
    ret_var: float = 1.0
    ret_count: float = 1e-4

    def __post_init__(self) -> None:
        mean = np.array(self.mean, dtype=np.float64).reshape(-1)
        var = np.array(self.var, dtype=np.float64).reshape(-1)
        if mean.shape != var.shape or mean.size == 0:
            raise ValueError(f"obs mean and var must be non-empty and alike, got shapes "
                             f"{mean.shape} and {var.shape}")
        if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(var)) and np.all(var >= 0)):
            raise ValueError("obs mean/var must be finite, var >= 0")
        for name in ("count", "clip_obs", "epsilon", "clip_reward", "ret_count", "ret_var"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        if not self.clip_obs > 0 or not self.epsilon > 0:
            raise ValueError(f"clip_obs and epsilon must be > 0, got {self.clip_obs!r}, "
                             f"{self.epsilon!r}")
        mean.setflags(write=False)
        var.setflags(write=False)
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "var", var)

    @property
    def obs_dim(self) -> int:
        return int(self.mean.shape[0])

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        """Normalized observation(s), float32; unchanged (as float32) if not ``norm_obs``."""
        obs = np.asarray(obs, dtype=np.float64)
        if not self.norm_obs:
            return obs.astype(np.float32)
        z = (obs - self.mean) / np.sqrt(self.var + self.epsilon)
        return np.clip(z, -self.clip_obs, self.clip_obs).astype(np.float32)

    @classmethod
    def from_vecnormalize(cls, vn: Any) -> ObsStats:
        """A snapshot (copies) of a ``VecNormalize``'s statistics (without observation
        normalization: mean 0, variance 1, count 0, of the observation's shape)."""
        ret = vn.ret_rms
        if vn.norm_obs:
            rms = vn.obs_rms
            mean, var, count = np.array(rms.mean), np.array(rms.var), float(rms.count)
        else:
            d = int(np.prod(vn.observation_space.shape))
            mean, var, count = np.zeros(d), np.ones(d), 0.0
        return cls(norm_obs=bool(vn.norm_obs), mean=mean, var=var, count=count,
                   clip_obs=float(vn.clip_obs),
                   epsilon=float(vn.epsilon), norm_reward=bool(vn.norm_reward),
                   clip_reward=float(vn.clip_reward), gamma=float(vn.gamma),
                   ret_mean=float(np.asarray(ret.mean).reshape(-1)[0]),
                   ret_var=float(np.asarray(ret.var).reshape(-1)[0]),
                   ret_count=float(ret.count))

    def to_vecnormalize(self, venv: VecEnv, training: bool = True) -> VecNormalize:
        """Wrap ``venv`` in a ``VecNormalize`` carrying these statistics (resume)."""
        from stable_baselines3.common.vec_env import VecNormalize

        if venv.observation_space.shape != (self.obs_dim,):
            raise ValueError(f"statistics are for observations of shape ({self.obs_dim},), "
                             f"the env gives {venv.observation_space.shape}")
        vn = VecNormalize(venv, training=training, norm_obs=self.norm_obs,
                          norm_reward=self.norm_reward, clip_obs=self.clip_obs,
                          clip_reward=self.clip_reward, gamma=self.gamma, epsilon=self.epsilon)
        if self.norm_obs:
            vn.obs_rms.mean = self.mean.copy()
            vn.obs_rms.var = self.var.copy()
            vn.obs_rms.count = float(self.count)
        vn.ret_rms.mean = np.full_like(np.asarray(vn.ret_rms.mean, dtype=np.float64),
                                       self.ret_mean)
        vn.ret_rms.var = np.full_like(np.asarray(vn.ret_rms.var, dtype=np.float64),
                                      self.ret_var)
        vn.ret_rms.count = float(self.ret_count)
        return vn

    def to_json(self) -> dict[str, Any]:
        return {
            "format": FORMAT, "version": VERSION,
            "norm_obs": self.norm_obs, "clip_obs": self.clip_obs, "epsilon": self.epsilon,
            "obs": {"mean": self.mean.tolist(), "var": self.var.tolist(), "count": self.count},
            "norm_reward": self.norm_reward, "clip_reward": self.clip_reward,
            "gamma": self.gamma,
            "ret": {"mean": self.ret_mean, "var": self.ret_var, "count": self.ret_count},
        }

    @classmethod
    def from_json(cls, data: Any) -> ObsStats:
        """Parse :meth:`to_json`'s output; ``ValueError`` on anything else."""
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise ValueError(f"not an {FORMAT!r} document")
        if data.get("version") != VERSION:
            raise ValueError(f"unsupported {FORMAT} version {data.get('version')!r}")
        try:
            obs, ret = data["obs"], data.get("ret", {})
            return cls(norm_obs=bool(data["norm_obs"]), mean=obs["mean"], var=obs["var"],
                       count=float(obs["count"]), clip_obs=float(data["clip_obs"]),
                       epsilon=float(data["epsilon"]),
                       norm_reward=bool(data.get("norm_reward", False)),
                       clip_reward=float(data.get("clip_reward", 10.0)),
                       gamma=float(data.get("gamma", 0.99)),
                       ret_mean=float(ret.get("mean", 0.0)), ret_var=float(ret.get("var", 1.0)),
                       ret_count=float(ret.get("count", 1e-4)))
        except (KeyError, TypeError, AttributeError) as exc:
            raise ValueError(f"malformed {FORMAT} document ({type(exc).__name__}: {exc})") \
                from None


def save_obs_stats(vecnormalize: Any, path: str | os.PathLike) -> Path:
    """Write a ``VecNormalize``'s (or an :class:`ObsStats`') statistics to ``path`` as JSON,
    atomically."""
    stats = vecnormalize if isinstance(vecnormalize, ObsStats) else \
        ObsStats.from_vecnormalize(vecnormalize)
    return atomic_write_text(path, json.dumps(stats.to_json(), indent=1, allow_nan=False) + "\n")


def load_obs_stats(path: str | os.PathLike) -> ObsStats:
    """Read statistics written by :func:`save_obs_stats` (JSON only: no code runs).

    Raises:
        FileNotFoundError: no such file. ValueError: not valid statistics (named).
    """

    p = Path(path)
    data = read_checked_json(p, "normalization statistics", "are")
    try:
        return ObsStats.from_json(data)
    except ValueError as exc:
        raise ValueError(f"normalization statistics {str(p)!r}: {exc}") from None


def load_trusted_vecnormalize(path: str | os.PathLike) -> ObsStats:
    """Statistics from SB3's pickled ``VecNormalize`` file (``VecNormalize.save``).

    **Unpickling runs code from the file**: only the CLI's explicit ``--trust-checkpoint``
    reaches this function, for a file the user vouches for. Every other path reads JSON.
    """

    with open(path, "rb") as fh:
        vn = pickle.load(fh)  # noqa: S301 - explicitly trusted by the user
    try:
        return ObsStats.from_vecnormalize(vn)
    except AttributeError as exc:
        raise ValueError(f"{str(path)!r} is not a pickled VecNormalize ({exc})") from None
