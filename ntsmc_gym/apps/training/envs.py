"""Training environments: a picklable env thunk (via :func:`ntsmc_gym.rollout.make_env`) and
the vectorized env of a run (an agent's run: :class:`~.vec_adapter.AgentVecEnv`, all envs as
rows of one vector env in this process).

Sub-process workers ignore SIGINT, so a Ctrl-C reaches only the trainer, which saves a
resumable checkpoint and closes the workers in order (no worker dies mid-message).
"""

from __future__ import annotations

import json
import signal
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import gymnasium as gym

from ntsmc_gym.apps.agents.agent import AgentSpec
from ntsmc_gym.apps.signals import children_ignore_sigint, unblock_sigint
from ntsmc_gym.rollout import make_env

from .config import TrainConfig

if TYPE_CHECKING:
    from stable_baselines3.common.vec_env import VecEnv

__all__ = ["EnvThunk", "close_vec_env", "make_env_fn", "make_vec_env"]


@dataclass(frozen=True)
class EnvThunk:
    """``make_env(robot, scenario, observer, **overrides)``, wrapped by the agent's training
    stack (``agent``: :class:`~.agent.AgentSpec` JSON text, or ``None``), Monitor-wrapped,
    seeded; picklable (it crosses to SubprocVecEnv workers). With ``ignore_sigint`` the
    worker process ignores SIGINT and SIGTERM: a Ctrl-C or ``kill`` of the process group
    reaches the parent, which saves a checkpoint and closes the workers."""

    robot: str
    scenario: str
    observer: str
    overrides: tuple[tuple[str, Any], ...]
    seed: int
    monitor: bool = True
    ignore_sigint: bool = False
    agent: str | None = None

    def __call__(self) -> gym.Env:
        if self.ignore_sigint:  # runs in the worker process: the parent stops it

            signal.signal(signal.SIGINT, signal.SIG_IGN)
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
            unblock_sigint()
        env = make_env(self.robot, self.scenario, self.observer, **dict(self.overrides))
        if self.agent is not None:
            try:
                env = AgentSpec.from_json(json.loads(self.agent)).wrap_env(env)
            except BaseException:
                env.close()
                raise
        if self.monitor:
            from stable_baselines3.common.monitor import Monitor

            env = Monitor(env)
        env.reset(seed=self.seed)
        env.action_space.seed(self.seed)
        return env


def make_env_fn(env_kwargs: dict[str, Any], observer: str, seed: int, monitor: bool = True,
                ignore_sigint: bool = False, agent: Any = None) -> EnvThunk:
    """A thunk for ``gym.make`` keywords ``env_kwargs`` (``robot``, ``scenario`` and any
    :class:`~ntsmc_gym.envs.ArmTrackingConfig` field) wrapped by ``observer`` and, if
    ``agent`` (an :class:`~.agent.AgentSpec`) is given, by its training stack."""

    kw = dict(env_kwargs)
    robot = kw.pop("robot", "puma560")
    scenario = kw.pop("scenario", "nominal")
    text = None if agent is None else json.dumps(agent.to_json(), sort_keys=True)
    return EnvThunk(robot, scenario, observer, tuple(sorted(kw.items())), int(seed), monitor,
                    ignore_sigint, text)


def make_vec_env(cfg: TrainConfig, agent: AgentSpec | None = None, *,
                 vector: bool | None = None) -> VecEnv:
    """``cfg.n_envs`` training envs seeded ``cfg.seed + i`` (no normalization yet).

    With ``agent`` (an :class:`~.agent.AgentSpec`) and ``vector`` (default: when
    ``cfg.n_envs > 1``): an :class:`~.vec_adapter.AgentVecEnv`, ``cfg.n_envs`` rows of the
    vector env with the agent's stack batched, in this process. Otherwise one ``make_env``
    per env (wrapped by ``agent``'s stack if given) in a DummyVecEnv, or a SubprocVecEnv
    (spawn) when more than one. Each row is the same episode either way (same seeds, same
    actions: ``tests/test_vec_adapter.py``); one env runs faster unbatched (about 130 against
    95 agent steps per CPU second on ``full``), more run faster as rows of one vector env.
    """
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    if vector is None:
        vector = cfg.n_envs > 1
    if agent is not None and vector:
        from .vec_adapter import AgentVecEnv

        return AgentVecEnv(agent, cfg.robot, cfg.scenario, cfg.observer, num_envs=cfg.n_envs,
                           seed=cfg.seed, **cfg.env_overrides())
    sub = cfg.n_envs > 1
    fns = [make_env_fn(cfg.env_kwargs(), cfg.observer, cfg.seed + i, ignore_sigint=sub,
                       agent=agent)
           for i in range(cfg.n_envs)]
    if not sub:
        return DummyVecEnv(fns)

    with children_ignore_sigint():  # workers start with SIGINT ignored: no traceback
        return SubprocVecEnv(fns, start_method="spawn")


def close_vec_env(venv: Any, drain_s: float = 1.0) -> None:
    """Close ``venv`` (any VecEnvWrapper stack), also after an interrupted ``step``.

    SB3's ``SubprocVecEnv.close`` waits for one reply per worker when a step was in flight;
    after a Ctrl-C inside ``step_wait`` some replies were already read, and that wait would
    never end. So pending replies are drained here (up to ``drain_s`` s per worker) first.
    """
    base = venv
    while hasattr(base, "venv"):
        base = base.venv
    if getattr(base, "waiting", False) and hasattr(base, "remotes"):
        for remote in base.remotes:
            try:
                while remote.poll(drain_s):
                    remote.recv()
            except (EOFError, OSError):  # pragma: no cover - worker already gone
                pass
        base.waiting = False
    try:
        venv.close()
    except (EOFError, BrokenPipeError, ConnectionResetError, OSError):  # pragma: no cover
        pass
