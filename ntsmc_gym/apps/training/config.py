"""What a training run is: :class:`TrainConfig` (the algorithms and their hyper-parameters:
:mod:`ntsmc_gym.apps.agents.algorithms`)."""

from __future__ import annotations

import dataclasses
import json
import math
import shlex
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ntsmc_gym.apps.agents.agent import AgentSpec
from ntsmc_gym.apps.agents.algorithms import (
    ALGOS,
    HYPERPARAMS,
    algo_class,
    check_hyperparam,
    check_hyperparams,
    policy_kwargs,
)
from ntsmc_gym.apps.agents.paths import portable_path
from ntsmc_gym.apps.gains import resolve_gains
from ntsmc_gym.apps.limits import max_n_envs
from ntsmc_gym.apps.registry import CONTROLLERS
from ntsmc_gym.envs.scenarios import SCENARIOS, ArmTrackingConfig

__all__ = [
    "ALGOS",
    "EVAL_SEED_OFFSET",
    "HYPERPARAMS",
    "TrainConfig",
    "algo_class",
    "check_hyperparam",
    "check_hyperparams",
    "policy_kwargs",
    "train_command_line",
]

#: Seeds of the evaluation episodes during training are ``EVAL_SEED_OFFSET + i``: never the
#: seeds 0, 1, ... of ``evaluate`` / ``compare``, so the best model is not selected on them.
EVAL_SEED_OFFSET = 10_000


def _check_int(name: str, v: Any, minimum: int) -> None:
    if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
        what = "a positive integer" if minimum == 1 else "an integer >= 0"
        raise ValueError(f"{name} must be {what}, got {v!r}")


@dataclass
class TrainConfig:
    """One training run.

    Attributes:
        algo: ``"ppo"``, ``"sac"`` or ``"td3"``.
        out: output directory.
        timesteps: total environment steps (with ``resume``: the total to reach).
        scenario, observer, robot: the environment (as for ``evaluate``).
        seed: seed of the learner and of the training episodes (>= 0).
        n_envs: training environments (rows of one vector env in this process when > 1).
        resume: a checkpoint ``X.pt`` to continue from (its record, statistics and agent
            record beside it; a legacy SB3 ``.zip`` of an earlier version is read too).
        episode_seconds: episode length, s (``None``: the scenario's default, 4 s).
        eval_freq: environment steps between evaluations (0: none); the best model is kept.
        eval_episodes: episodes per evaluation (seeds ``EVAL_SEED_OFFSET + i``).
        checkpoint_freq: environment steps between checkpoints (0: none).
        reward_error_scale (rad), reward_effort_weight: the env's own reward knobs (its
            reward is what evaluations report; the learner is trained on ``reward``).
        hyperparams: overrides of :data:`HYPERPARAMS` for this algorithm (JSON values).
        progress: show a progress bar on stderr.
        torch_threads: torch intra-op threads (1 on a shared 2-core machine).
        base: residual base controller (``make_policy`` name, e.g. ``"pd"``), or ``None``
            for a pure-torque agent.
        base_gains: the base's gains: ``"tuned"`` (the shipped file if any), ``"default"`` or
            a directory (as ``evaluate --gains``); resolved once, recorded in the agent file.
        alpha: residual authority, fraction of τ_max (0.1).
        action_repeat: control steps per agent decision (4: 125 Hz).
        tracking: :class:`~ntsmc_gym.wrappers.TrackingConfig` overrides.
        reward: :class:`~ntsmc_gym.wrappers.TrackingReward` overrides (``gamma`` comes from
            the hyper-parameters).
        env: further environment knobs (``gym.make`` keywords, ``--env``).

    ``timesteps``, ``eval_freq`` and ``checkpoint_freq`` count agent steps; each is
    ``action_repeat`` control steps of the env.
    """

    algo: str
    out: str
    timesteps: int
    scenario: str = "full"
    observer: str = "adaptive"
    robot: str = "puma560"
    seed: int = 0
    n_envs: int = 1
    resume: str | None = None
    episode_seconds: float | None = None
    eval_freq: int = 20_000
    eval_episodes: int = 5
    checkpoint_freq: int = 50_000
    reward_error_scale: float = 0.1
    reward_effort_weight: float = 0.01
    hyperparams: dict[str, Any] = field(default_factory=dict)
    progress: bool = True
    torch_threads: int = 1
    base: str | None = None
    base_gains: str = "tuned"
    alpha: float = 0.1
    action_repeat: int = 4
    tracking: dict[str, Any] = field(default_factory=dict)
    reward: dict[str, Any] = field(default_factory=dict)
    env: dict[str, Any] = field(default_factory=dict)

    def agent_spec(self, resolve: bool = True) -> AgentSpec:
        """The :class:`~.agent.AgentSpec` of this run (``ValueError`` on bad options); with
        ``resolve`` the base's gains are looked up (``resolve_gains``) and frozen into it.
        It records the robot, scenario and observer trained on (:attr:`~.agent.AgentSpec.
        trained_on`)."""
        if "gamma" in self.reward:
            raise ValueError("reward options take no gamma: it is the algorithm's "
                             "hyper-parameter (--hyperparam gamma=...)")
        params: dict[str, Any] = {}
        source = "default"
        if self.base is not None and resolve:
            if self.base not in CONTROLLERS:
                raise ValueError(f"unknown residual base {self.base!r}: expected one of "
                                 f"{CONTROLLERS.names()}")
            params, source = resolve_gains(self.base, self.robot, self.scenario,
                                           self.base_gains)
        reward = {**self.reward, "gamma": float(self.hyperparams_full().get("gamma", 0.99))}
        where = self.portable()  # a URDF or tuned-observer path as train_config.json has it
        return AgentSpec(algo=self.algo, tracking=dict(self.tracking),
                         action_repeat=self.action_repeat, base=self.base,
                         base_params=params, gains_source=source, alpha=self.alpha,
                         reward=reward, robot=str(where["robot"]),
                         scenario=str(where["scenario"]), observer=str(where["observer"]))

    def validate(self) -> None:
        """Check names and numbers (no env is built); ``ValueError`` naming the bad field."""

        if self.algo not in ALGOS:
            raise ValueError(f"unknown algo {self.algo!r}: expected one of {list(ALGOS)}")
        if self.scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {self.scenario!r}: expected one of "
                             f"{list(SCENARIOS)}")
        for name in ("timesteps", "n_envs", "eval_episodes", "torch_threads"):
            _check_int(name, getattr(self, name), 1)
        for name in ("seed", "eval_freq", "checkpoint_freq"):
            _check_int(name, getattr(self, name), 0)

        most, why = max_n_envs()
        if self.n_envs > most:
            raise ValueError(f"n_envs={self.n_envs}: at most {most} parallel environments "
                             f"({why})")
        if self.episode_seconds is not None and not (
                isinstance(self.episode_seconds, int | float) and self.episode_seconds > 0
                and math.isfinite(self.episode_seconds)):
            raise ValueError(f"episode_seconds must be positive, got {self.episode_seconds!r}")
        if not str(self.out):
            raise ValueError("out (the output directory) is empty")
        if self.resume is not None and Path(self.resume).is_dir():
            raise ValueError(f"resume checkpoint {self.resume!r} is a directory: expected a "
                             "checkpoint .pt file, e.g. <run>/checkpoints/step_<N>.pt or "
                             "<run>/model.pt")
        if self.resume is not None and not Path(self.resume).is_file():
            raise ValueError(f"resume checkpoint {self.resume!r} does not exist")
        if not isinstance(self.hyperparams, dict):
            raise ValueError(f"hyperparams must be a dict, got {type(self.hyperparams).__name__}")
        unknown = set(self.hyperparams) - set(HYPERPARAMS[self.algo]) - {"policy_kwargs"}
        if unknown:
            raise ValueError(f"unknown {self.algo} hyper-parameter(s) {sorted(unknown)}; "
                             f"valid: {sorted(HYPERPARAMS[self.algo]) + ['policy_kwargs']}")
        try:
            json.dumps(self.hyperparams, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"hyperparams must be plain JSON values ({exc})") from None
        for name, value in self.hyperparams.items():
            try:
                check_hyperparam(self.algo, name, value)
            except ValueError as exc:
                raise ValueError(f"hyperparams[{name!r}]: {exc}") from None
        self.agent_spec(resolve=False)
        hp = self.hyperparams_full()
        if self.algo == "ppo" and int(hp["n_steps"]) * self.n_envs < 2:
            raise ValueError(f"hyperparams: PPO's n_steps={hp['n_steps']} times n_envs="
                             f"{self.n_envs} must be at least 2 (one rollout holds a batch)")
        steps = self.episode_steps()
        if self.action_repeat > steps:
            raise ValueError(f"action_repeat={self.action_repeat} exceeds the {steps} control "
                             "steps of an episode (episode_seconds x control_freq): the agent "
                             "would decide once per episode or less")

    def episode_steps(self) -> int:
        """Control steps of one training episode (the env's ``max_steps``; ``ValueError``
        naming a bad environment option)."""

        env = ArmTrackingConfig.from_scenario(self.scenario, **self.env_overrides())
        return max(1, round(env.episode_seconds * env.control_freq))

    def env_overrides(self) -> dict[str, Any]:
        """Environment options besides robot and scenario (``make_env`` keywords)."""
        kw: dict[str, Any] = dict(reward_error_scale=self.reward_error_scale,
                                  reward_effort_weight=self.reward_effort_weight)
        if self.episode_seconds is not None:
            kw["episode_seconds"] = float(self.episode_seconds)
        return {**kw, **self.env}

    def env_kwargs(self) -> dict[str, Any]:
        """``gym.make`` keywords: robot, scenario and :meth:`env_overrides`."""
        return dict(robot=self.robot, scenario=self.scenario, **self.env_overrides())

    def eval_seeds(self) -> list[int]:
        """Seeds of the periodic evaluation episodes (the same at every evaluation)."""
        return [EVAL_SEED_OFFSET + i for i in range(self.eval_episodes)]

    def hyperparams_full(self) -> dict[str, Any]:
        """:data:`HYPERPARAMS` of the algorithm with this run's overrides."""
        return {**HYPERPARAMS[self.algo], **self.hyperparams}

    def portable(self) -> dict[str, Any]:
        """The fields as recorded in ``train_config.json`` (paths via ``portable_path``)."""
        d = dataclasses.asdict(self)
        anchors = [Path(self.out).absolute().parent]
        d["out"] = portable_path(self.out)
        d["resume"] = portable_path(self.resume, anchors)
        for key in ("observer", "robot"):  # a tuned .json or a URDF path
            if str(d[key]).endswith((".json", ".urdf")):
                d[key] = portable_path(d[key], anchors)
        return d


def train_command_line(cfg: TrainConfig) -> str:
    """The ``ntsmc-gym train ...`` line that runs ``cfg`` (paths via ``portable_path``)."""
    d = cfg.portable()
    default = TrainConfig(algo=cfg.algo, out=cfg.out, timesteps=cfg.timesteps)
    parts = ["ntsmc-gym", "train", "--algo", cfg.algo, "--scenario", cfg.scenario,
             "--observer", d["observer"]]
    if cfg.robot != default.robot:
        parts += ["--robot", d["robot"]]
    parts += ["--timesteps", str(cfg.timesteps)]
    if cfg.n_envs != default.n_envs:
        parts += ["--n-envs", str(cfg.n_envs)]
    parts += ["--seed", str(cfg.seed)]
    optional = [("episode_seconds", "--episode-seconds"), ("eval_freq", "--eval-freq"),
                ("eval_episodes", "--eval-episodes"), ("checkpoint_freq", "--checkpoint-freq"),
                ("reward_error_scale", "--reward-error-scale"),
                ("reward_effort_weight", "--reward-effort-weight"),
                ("torch_threads", "--torch-threads")]
    for name, flag in optional:
        if getattr(cfg, name) != getattr(default, name):
            parts += [flag, str(getattr(cfg, name))]
    if cfg.base is not None:
        parts += ["--base", cfg.base]
        if cfg.base_gains != default.base_gains:
            parts += ["--base-gains", str(portable_path(cfg.base_gains)
                                           if cfg.base_gains not in ("tuned", "default")
                                           else cfg.base_gains)]
        if cfg.alpha != default.alpha:
            parts += ["--alpha", str(cfg.alpha)]
    if cfg.action_repeat != default.action_repeat:
        parts += ["--action-repeat", str(cfg.action_repeat)]
    for key, value in sorted(cfg.tracking.items()):
        parts += ["--tracking", f"{key}={json.dumps(value)}"]
    for key, value in sorted(cfg.reward.items()):
        parts += ["--reward", f"{key}={json.dumps(value)}"]
    for key, value in sorted(cfg.env.items()):
        parts += ["--env", f"{key}={json.dumps(value)}"]
    for key, value in sorted(cfg.hyperparams.items()):
        parts += ["--hyperparam", f"{key}={json.dumps(value, separators=(',', ':'))}"]
    if d["resume"] is not None:
        parts += ["--resume", d["resume"]]
    parts += ["--out", d["out"]]
    if not cfg.progress:
        parts.append("--no-progress")
    return " ".join(shlex.quote(p) for p in parts)
