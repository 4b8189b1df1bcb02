"""Callbacks of a training run: periodic evaluation (best model kept), checkpoints, progress.

Periods are in environment steps (``model.num_timesteps``), whatever the number of envs: an
event fires at the first step at or after each multiple of its period.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback, CallbackList

from ntsmc_gym.apps.agents.agent import AgentPredictor
from ntsmc_gym.apps.agents.checkpoints import save_model
from ntsmc_gym.apps.agents.obs_stats import ObsStats
from ntsmc_gym.apps.agents.paths import BEST_MODEL, EVALUATIONS, checkpoint_path
from ntsmc_gym.rollout import make_vector_env

from .config import TrainConfig
from .evaluation import EvalHistory, NormalizedPredictor, evaluate_predictor

__all__ = ["Checkpoints", "PeriodicEvaluation", "ProgressBar", "make_callbacks"]


class _Periodic(BaseCallback):
    """Calls :meth:`_fire` at the first step at or after every multiple of ``every``."""

    def __init__(self, every: int) -> None:
        super().__init__()
        self.every = int(every)
        self._next: int | None = None

    def _on_step(self) -> bool:
        if self._next is None:
            self._next = (self.num_timesteps // self.every + 1) * self.every
        if self.num_timesteps >= self._next:
            self._next = (self.num_timesteps // self.every + 1) * self.every
            self._fire()
        return True

    def _fire(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError


class PeriodicEvaluation(_Periodic):
    """Every ``cfg.eval_freq`` steps: roll the current model out on the evaluation seeds
    (:func:`~.evaluation.evaluate_predictor` on a vector env of one row per seed, the agent
    run by :class:`~.agent.AgentPredictor` with the current observation statistics, exactly
    as ``evaluate`` will run it), append to ``out/evaluations.json``, and save
    ``out/best_model.pt`` (+ its record, statistics and agent record) on a new best (lowest mean
    tracking RMSE). Also logs ``eval/*`` to TensorBoard."""

    def __init__(self, cfg: TrainConfig, out: Path, history: EvalHistory,
                 agent: Any = None) -> None:
        super().__init__(cfg.eval_freq)
        self.cfg = cfg
        self.out = out
        self.history = history
        self.agent = agent
        self._env: Any = None

    def _on_training_start(self) -> None:
        if self._env is None:  # the evaluation seeds run in lockstep, one row each
            self._env = make_vector_env(self.cfg.robot, self.cfg.scenario, self.cfg.observer,
                                        num_envs=len(self.history.seeds),
                                        **self.cfg.env_overrides())

    def _fire(self) -> None:
        vn = self.model.get_vec_normalize_env()
        stats = ObsStats.from_vecnormalize(vn) if vn is not None else None
        predictor = NormalizedPredictor(self.model, stats) if self.agent is None else \
            AgentPredictor(self.model, stats, self.agent, self._env)
        result = evaluate_predictor(self._env, predictor, self.history.seeds)
        new_best = self.history.add(self.num_timesteps, result)
        if new_best:
            save_model(self.model, self.out / BEST_MODEL, agent=self.agent)
        self.history.write(self.out / EVALUATIONS)
        for key in ("mean_reward", "mean_rmse", "mean_ep_length"):
            self.logger.record(f"eval/{key}", getattr(result, key))
        self.logger.record("eval/timesteps", self.num_timesteps)

    def close(self) -> None:
        """Close the evaluation env (also called when training stops on an exception)."""
        if self._env is not None:
            self._env.close()
            self._env = None

    def _on_training_end(self) -> None:
        self.close()


class Checkpoints(_Periodic):
    """Every ``every`` steps: ``out/checkpoints/step_<N>.pt`` with its record, statistics,
    optimizer states and, for off-policy algorithms, the replay buffer (``.npz``)."""

    def __init__(self, every: int, out: Path, agent: Any = None) -> None:
        super().__init__(every)
        self.out = out
        self.agent = agent

    def _fire(self) -> None:
        save_model(self.model, checkpoint_path(self.out, self.num_timesteps),
                   replay_buffer=True, agent=self.agent)


class ProgressBar(BaseCallback):
    """A tqdm bar on stderr (SB3's own bar needs ``rich``, which is not a dependency)."""

    def __init__(self, total: int, label: str) -> None:
        super().__init__()
        self.total = int(total)
        self.label = label
        self.bar: Any = None

    def _on_training_start(self) -> None:
        from tqdm import tqdm

        interactive = sys.stderr.isatty()
        self.bar = tqdm(total=self.total, initial=min(self.num_timesteps, self.total),
                        unit="step", desc=self.label, dynamic_ncols=True,
                        mininterval=0.5 if interactive else 30.0, file=sys.stderr)

    def _on_step(self) -> bool:
        if self.bar is not None:
            self.bar.update(self.training_env.num_envs)
        return True

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None

    def _on_training_end(self) -> None:
        self.close()


def make_callbacks(cfg: TrainConfig, out: Path, history: EvalHistory,
                   agent: Any = None) -> tuple[CallbackList, list[Any]]:
    """The run's callbacks, and those that hold resources (``close()`` them on any exit)."""
    cbs: list[BaseCallback] = []
    if cfg.eval_freq > 0:
        cbs.append(PeriodicEvaluation(cfg, out, history, agent))
    if cfg.checkpoint_freq > 0:
        cbs.append(Checkpoints(cfg.checkpoint_freq, out, agent))
    if cfg.progress:
        cbs.append(ProgressBar(cfg.timesteps, f"train {cfg.algo}"))
    closable = [c for c in cbs if hasattr(c, "close")]
    return CallbackList(cbs), closable
