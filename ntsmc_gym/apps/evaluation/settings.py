"""What an evaluation run fixes besides policy, scenario and seed: :class:`EvalSettings`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym

from ntsmc_gym.rollout import make_env as rollout_make_env

from . import metrics as M

__all__ = ["EvalSettings", "make_env"]


@dataclass(frozen=True)
class EvalSettings:
    """Everything but policy, scenario and seed.

    Attributes:
        robot: ``"puma560"``, ``"ur5"`` or a URDF path.
        observer: ``make_observer`` name (``"adaptive"`` default) or a tuned ``.json``.
        episode_seconds: episode length, s (``None``: the scenario's default).
        delta: settling band, rad.
        env_options: further environment keywords as ``((name, value), ...)``.
        gains: controller gains, ``"tuned"`` (shipped tuned files where they exist, else the
            defaults), ``"default"`` or a directory of gains files
            (:func:`~ntsmc_gym.apps.evaluation.predictors.resolve_gains`).
    """

    robot: str = "puma560"
    observer: str = "adaptive"
    episode_seconds: float | None = None
    delta: float = M.SETTLING_DELTA
    env_options: tuple[tuple[str, Any], ...] = ()
    gains: str = "tuned"

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready record (``results.json``'s ``settings``)."""
        return {"robot": self.robot, "observer": self.observer,
                "episode_seconds": self.episode_seconds, "delta": self.delta,
                "gains": self.gains, "env_options": dict(self.env_options)}

    def env_kwargs(self, scenario: str) -> dict[str, Any]:
        kw: dict[str, Any] = dict(robot=self.robot, scenario=scenario, **dict(self.env_options))
        if self.episode_seconds is not None:
            kw["episode_seconds"] = float(self.episode_seconds)
        return kw


def make_env(scenario: str, settings: EvalSettings, render_mode: str | None = None) -> gym.Env:
    """The evaluation env of ``scenario``: :func:`ntsmc_gym.rollout.make_env` with
    ``settings``' robot, observer and options."""
    kw = settings.env_kwargs(scenario)
    return rollout_make_env(kw.pop("robot"), kw.pop("scenario"), settings.observer,
                            render_mode=render_mode, **kw)
