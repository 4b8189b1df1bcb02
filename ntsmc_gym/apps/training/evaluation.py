"""Evaluation of a model during training, through the one episode loop
(:func:`ntsmc_gym.rollout.rollout`) and the one metric definition
(:func:`ntsmc_gym.apps.evaluation.episode_metrics`).

The model sees exactly what ``ntsmc-gym evaluate`` will show it: the observation of a plain
``make_env`` env normalized with a snapshot of the training VecNormalize statistics
(:class:`NormalizedPredictor`), deterministic actions, the same seeds at every evaluation
(``EVAL_SEED_OFFSET + i``). Rewards are the env's own (never the normalized training reward).

The history is JSON (``evaluations.json``), one entry per evaluation::

    {"format": "ntsmc-gym/train-evaluations", "seeds": [10000, ...],
     "timesteps": [...], "mean_reward": [...], "std_reward": [...],
     "mean_rmse": [...] (rad), "mean_ep_length": [...] (steps), "terminated": [...],
     "best": {"timesteps": N, "mean_reward": R, "mean_rmse": E} | null}

The best evaluation is the one with the lowest mean tracking RMSE (the figure ``compare``
ranks by; an early termination holds the error to the planned end, so it counts); the env's
reward is recorded beside it.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ntsmc_gym.apps.agents.obs_stats import ObsStats
from ntsmc_gym.apps.evaluation import episode_metrics
from ntsmc_gym.apps.outputs import atomic_write_json
from ntsmc_gym.rollout import rollout

__all__ = ["EvalHistory", "EvalResult", "NormalizedPredictor", "evaluate_predictor"]

HISTORY_FORMAT = "ntsmc-gym/train-evaluations"
_COLUMNS = ("timesteps", "mean_reward", "std_reward", "mean_rmse", "mean_ep_length",
            "terminated")


class NormalizedPredictor:
    """An SB3 model behind ``predict``, its observations normalized by fixed statistics."""

    sliding_variable = None

    def __init__(self, model: Any, stats: ObsStats | None) -> None:
        self.model = model
        self.stats = stats

    def predict(self, observation: np.ndarray, state: Any = None,
                episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        obs = observation if self.stats is None else self.stats.normalize(observation)
        return self.model.predict(obs, state=state, episode_start=episode_start,
                                  deterministic=deterministic)


@dataclass(frozen=True)
class EvalResult:
    """One evaluation: per-episode return (env reward summed), tracking RMSE (rad, the error
    held to the planned end after an early termination) and length (steps)."""

    seeds: tuple[int, ...]
    returns: tuple[float, ...]
    rmse: tuple[float, ...]
    lengths: tuple[int, ...]
    terminated: tuple[bool, ...]

    @property
    def mean_reward(self) -> float:
        return float(np.mean(self.returns))

    @property
    def std_reward(self) -> float:
        return float(np.std(self.returns))

    @property
    def mean_rmse(self) -> float:
        return float(np.mean(self.rmse))

    @property
    def mean_ep_length(self) -> float:
        return float(np.mean(self.lengths))


def evaluate_predictor(env: Any, predictor: Any, seeds: Sequence[int]) -> EvalResult:
    """Run one episode per seed on ``env`` (:func:`~ntsmc_gym.rollout.rollout`: one after
    the other on a single env, in lockstep on a vector env) and summarize."""

    returns, rmse, lengths, terminated = [], [], [], []
    for trace in rollout(env, predictor, [int(s) for s in seeds], policy="training-eval"):
        returns.append(float(np.sum(trace.rewards)))
        rmse.append(float(episode_metrics(trace)["rmse"]))
        lengths.append(trace.n_steps)
        terminated.append(bool(trace.terminated))
    return EvalResult(tuple(int(s) for s in seeds), tuple(returns), tuple(rmse),
                      tuple(lengths), tuple(terminated))


@dataclass
class EvalHistory:
    """The evaluations of a run, oldest first, and the best one (lowest mean RMSE)."""

    seeds: list[int]
    rows: list[dict[str, float]] = field(default_factory=list)
    best: dict[str, float] | None = None

    def add(self, timesteps: int, result: EvalResult) -> bool:
        """Append ``result``; ``True`` if it is a new best (the caller saves the model)."""
        row = {"timesteps": int(timesteps), "mean_reward": result.mean_reward,
               "std_reward": result.std_reward, "mean_rmse": result.mean_rmse,
               "mean_ep_length": result.mean_ep_length,
               "terminated": int(sum(result.terminated))}
        self.rows.append(row)
        if self._better(row):
            self.best = self._best_of(row)
            return True
        return False

    @staticmethod
    def _best_of(row: dict[str, float]) -> dict[str, float]:
        return {"timesteps": row["timesteps"], "mean_reward": row["mean_reward"],
                "mean_rmse": row["mean_rmse"]}

    def _better(self, row: dict[str, float]) -> bool:
        rmse = row["mean_rmse"]
        if rmse is None or not math.isfinite(rmse):
            return False
        best = None if self.best is None else self.best.get("mean_rmse")
        return best is None or not math.isfinite(best) or rmse < best

    def truncate(self, timesteps: int) -> None:
        """Forget evaluations after ``timesteps`` (resuming from an earlier checkpoint); the
        best is forgotten too if it was one of them."""
        self.rows = [r for r in self.rows if r["timesteps"] <= timesteps]
        if self.best is not None and self.best["timesteps"] > timesteps:
            self.best = None
            for r in self.rows:
                if self._better(r):
                    self.best = self._best_of(r)

    def columns(self) -> dict[str, list[float]]:
        return {c: [r[c] for r in self.rows] for c in _COLUMNS}

    def to_json(self) -> dict[str, Any]:
        return {"format": HISTORY_FORMAT, "seeds": list(self.seeds), **self.columns(),
                "best": self.best}

    def write(self, path: str | os.PathLike) -> Path:
        return atomic_write_json(path, self.to_json())

    @classmethod
    def read(cls, path: str | os.PathLike) -> EvalHistory:
        """Read :meth:`write`'s file; ``ValueError`` if it is not one."""
        try:
            data = json.loads(Path(path).read_text(encoding="utf-8"))
            if data.get("format") != HISTORY_FORMAT:
                raise ValueError(f"format is {data.get('format')!r}")
            n = len(data["timesteps"])
            rows = [{c: data[c][i] for c in _COLUMNS} for i in range(n)]
        except (OSError, ValueError, KeyError, TypeError, IndexError, AttributeError) as exc:
            raise ValueError(f"evaluation history {str(path)!r} is unreadable ({exc})") from None
        for r in rows:
            for key in ("mean_reward", "mean_rmse"):
                r[key] = math.nan if r[key] is None else r[key]
        return cls(seeds=list(data.get("seeds", [])), rows=rows, best=data.get("best"))
