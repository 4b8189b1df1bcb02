"""Train (or resume) one Stable-Baselines3 baseline on ``ntsmc_gym/ArmTracking-v0``.

The learner is built on what the model-based controllers see, the observation of the chosen
state estimator (adaptive UKF by default), turned into tracking features by the agent's
stack (:class:`~.agent.AgentSpec`: optional residual on a base controller, tracking
observation, action repeat, tracking reward). PPO's observations and rewards are normalized
by SB3's ``VecNormalize`` (SAC and TD3 take the pre-scaled features as they are); the
statistics and the agent record (``X_agent.json``) are saved next to every model file, the
model itself as plain parts (:mod:`.checkpoints`: ``X.pt`` weights, tensors only, and the
``X.json`` record that rebuilds it).

Every agent starts with a zero mean action and a small standard deviation
(:func:`init_policy`): a residual agent as its base controller, a pure agent as zero torque.

Output directory (``train(config)``)::

    model.pt + model.json (+ _obs_stats.json, _agent.json, _train_state.pt)   final model
    best_model.pt + best_model.json (+ the same)    best periodic evaluation
    checkpoints/step_<N>.pt + step_<N>.json (+ the same, + _replay_buffer.npz for SAC/TD3)
    evaluations.json                                evaluation history (.evaluation)
    tb/                                             TensorBoard logs
    train_config.json                               command, configuration, steps, wall time

On Ctrl-C, or SIGTERM (``kill``, ``timeout``, a batch scheduler; also the only way to stop a
run started with SIGINT ignored, as ``nohup … &`` does), the run saves a resumable checkpoint
``checkpoints/step_<N>.pt``, records ``"status": "interrupted"`` with its steps and wall time,
and raises ``KeyboardInterrupt``.
"""

from __future__ import annotations

import contextlib
import json
import signal
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ntsmc_gym.apps.agents.agent import TRAINED_ON, AgentSpec, agent_path, load_agent_spec
from ntsmc_gym.apps.agents.algorithms import LOG_STD_INIT, algo_class, policy_kwargs
from ntsmc_gym.apps.agents.checkpoints import (
    checkpoint_info,
    load_model,
    load_replay_buffer,
    save_model,
)
from ntsmc_gym.apps.agents.obs_stats import load_obs_stats
from ntsmc_gym.apps.agents.paths import (
    BEST_MODEL,
    EVALUATIONS,
    FINAL_MODEL,
    TRAIN_CONFIG,
    checkpoint_path,
    obs_stats_path,
    replay_buffer_path,
)
from ntsmc_gym.apps.outputs import atomic_write_json, check_output_path
from ntsmc_gym.rollout import make_env

from .config import TrainConfig, train_command_line
from .envs import close_vec_env, make_vec_env
from .evaluation import EvalHistory

__all__ = ["TrainResult", "check_inputs", "init_policy", "run_agent_spec", "train"]

CLIP_OBS = 10.0


@dataclass
class TrainResult:
    """What :func:`train` produced: paths, steps and wall time (s)."""

    model_path: Path
    best_model_path: Path | None
    timesteps: int
    wall_time_s: float
    config: dict[str, Any]


def check_inputs(cfg: TrainConfig) -> None:
    """Everything :func:`train` needs, checked before any work: the config, the output
    directory (creatable; empty, or a previous run when resuming), the environment (one is
    built and closed: robot, scenario, observer, options) and the resume checkpoint
    (a model of ``cfg.algo`` for this observation, trained on the same robot, scenario and
    observer, statistics beside it, fewer steps than ``cfg.timesteps``).

    Raises:
        ValueError: naming the first problem found.
    """

    cfg.validate()
    out = check_output_path(cfg.out, kind="directory")
    if out.is_dir() and any(out.iterdir()):
        if cfg.resume is None:
            raise ValueError(f"output directory {cfg.out!r} is not empty: choose a new one, or "
                             "continue the run in it with --resume <checkpoint .pt>")
        if not (out / TRAIN_CONFIG).is_file():
            raise ValueError(f"output directory {cfg.out!r} is not empty and holds no "
                             f"training run ({TRAIN_CONFIG}): choose a new or empty one")
    agent = run_agent_spec(cfg)
    env = agent.wrap_env(make_env(cfg.robot, cfg.scenario, cfg.observer,
                                  **cfg.env_overrides()))
    try:
        obs_shape = tuple(env.observation_space.shape)
    finally:
        env.close()
    if cfg.resume is None:
        return
    info = checkpoint_info(cfg.resume, strict=True)
    if info.algo != cfg.algo:
        raise ValueError(f"resume checkpoint {cfg.resume!r} is not a {cfg.algo} model "
                         f"(it is {info.algo or 'no known algorithm'})")
    saved = info.obs_shape
    if saved != obs_shape:
        raise ValueError(f"resume checkpoint {cfg.resume!r} takes observations of shape {saved}"
                         f", observer {cfg.observer!r} gives {obs_shape}")
    stats = load_obs_stats(obs_stats_path(cfg.resume))
    if (stats.obs_dim,) != obs_shape:
        raise ValueError(f"statistics beside {cfg.resume!r} are for shape ({stats.obs_dim},)")
    steps = info.num_timesteps
    if steps >= cfg.timesteps:
        raise ValueError(f"checkpoint {cfg.resume!r} already has {steps} steps >= "
                         f"timesteps {cfg.timesteps}")


def run_agent_spec(cfg: TrainConfig) -> AgentSpec:
    """The agent of a run: :meth:`TrainConfig.agent_spec` (base gains resolved now), or, when
    resuming, the record beside the checkpoint (its gains frozen), which must agree with
    ``cfg`` on everything but the gains, including the robot, scenario and observer it was
    trained on (a record that does not name them keeps them unknown). ``ValueError``
    otherwise."""
    spec = cfg.agent_spec()
    if cfg.resume is None or not agent_path(cfg.resume).is_file():
        if cfg.resume is not None:
            raise ValueError(f"resume checkpoint {cfg.resume!r} has no agent record "
                             f"{str(agent_path(cfg.resume))!r}")
        return spec
    saved = load_agent_spec(agent_path(cfg.resume))

    def value(s: AgentSpec, name: str) -> Any:  # a URDF or tuned-observer path: its file name
        v = getattr(s, name)
        return Path(v).name if name in TRAINED_ON else v

    known = tuple(k for k in TRAINED_ON if getattr(saved, k) is not None)
    for name in ("algo", "tracking", "action_repeat", "base", "alpha", "reward", *known):
        if value(saved, name) != value(spec, name):
            raise ValueError(f"resume checkpoint {cfg.resume!r} was trained with {name}="
                             f"{getattr(saved, name)!r}, this run asks for "
                             f"{getattr(spec, name)!r}")
    return saved


def init_policy(model: Any) -> None:
    """Initial actor: its mean layer zeroed and a small initial standard deviation, so a
    residual agent starts as its base controller and a pure agent as the zero-torque policy
    (rather than as random full-range torques that throw the arm out of its limits at once).
    SAC's log-std layer gets zero weights and the bias :data:`LOG_STD_INIT` (PPO's comes
    from ``log_std_init``; TD3 explores with its action noise)."""
    import torch

    with torch.no_grad():
        policy = model.policy
        if hasattr(policy, "action_net"):  # PPO
            layers = [policy.action_net]
        else:  # SAC: actor.mu is a Linear; TD3: actor.mu is Sequential(..., Linear, Tanh)
            mu = model.actor.mu
            layers = [mu if isinstance(mu, torch.nn.Linear) else
                      [m for m in mu if isinstance(m, torch.nn.Linear)][-1]]
            log_std = getattr(model.actor, "log_std", None)
            if isinstance(log_std, torch.nn.Linear):
                log_std.weight.zero_()
                log_std.bias.fill_(LOG_STD_INIT)
        for layer in layers:
            layer.weight.zero_()
            layer.bias.zero_()
        if getattr(model, "actor_target", None) is not None:
            model.actor_target.load_state_dict(model.actor.state_dict())


def _new_model(cfg: TrainConfig, venv: Any, hp: dict[str, Any], out: Path) -> Any:
    from stable_baselines3.common.noise import NormalActionNoise

    kwargs = dict(hp)
    pk = {**policy_kwargs(cfg.algo), **kwargs.pop("policy_kwargs", {})}
    noise_std = kwargs.pop("action_noise_std", None)
    if noise_std is not None:
        n = venv.action_space.shape[0]
        kwargs["action_noise"] = NormalActionNoise(np.zeros(n), float(noise_std) * np.ones(n))
    model = algo_class(cfg.algo)("MlpPolicy", venv, policy_kwargs=pk, seed=cfg.seed,
                                 device="cpu", tensorboard_log=str(out / "tb"), verbose=0,
                                 **kwargs)
    init_policy(model)
    return model


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM raises ``KeyboardInterrupt`` (main thread only; elsewhere
    signals cannot be handled and the block runs unchanged)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _previous_wall_time(out: Path) -> float:
    try:
        return float(json.loads((out / TRAIN_CONFIG).read_text()).get("wall_time_s", 0.0))
    except (OSError, ValueError, TypeError, AttributeError):
        return 0.0


def _history(cfg: TrainConfig, out: Path) -> EvalHistory:
    seeds = cfg.eval_seeds()
    path = out / EVALUATIONS
    if cfg.resume is not None and path.is_file():
        try:
            history = EvalHistory.read(path)
        except ValueError:
            return EvalHistory(seeds)
        if history.seeds == seeds:
            return history
    return EvalHistory(seeds)


def train(cfg: TrainConfig, *, check: bool = True) -> TrainResult:
    """Train (or resume) one SB3 baseline; see the module docstring for the outputs.

    Args:
        cfg: the run.
        check: run :func:`check_inputs` first (``False`` if the caller just did).
    """
    if check:
        check_inputs(cfg)
    import torch
    from stable_baselines3.common.vec_env import VecNormalize

    from .callbacks import make_callbacks

    torch.set_num_threads(cfg.torch_threads)
    out = Path(cfg.out)
    previous = _previous_wall_time(out) if cfg.resume is not None else 0.0
    out.mkdir(parents=True, exist_ok=True)
    hp = cfg.hyperparams_full()
    norm = cfg.algo == "ppo"  # observations and rewards (off-policy: pre-scaled features)
    agent = run_agent_spec(cfg)
    history = _history(cfg, out)
    closable: list[Any] = []
    venv = make_vec_env(cfg, agent)
    n_joints = int(venv.action_space.shape[0])

    def record(status: str, steps: int, wall: float) -> dict[str, Any]:
        data = {
            "command": train_command_line(cfg),
            "config": cfg.portable(),
            "hyperparams": hp,
            "policy_kwargs": repr({**policy_kwargs(cfg.algo), **hp.get("policy_kwargs", {})}),
            "agent": agent.to_json(n_joints),
            "vecnormalize": {"norm_obs": norm, "norm_reward": norm, "clip_obs": CLIP_OBS},
            "eval_seeds": cfg.eval_seeds() if cfg.eval_freq > 0 else [],
            "status": status,
            "timesteps": int(steps),
            "control_steps": int(steps) * agent.action_repeat,
            "wall_time_s": previous + wall,
            "this_run_wall_time_s": wall,
        }
        atomic_write_json(out / TRAIN_CONFIG, data)
        return data

    try:
        if cfg.resume is not None:
            venv = load_obs_stats(obs_stats_path(cfg.resume)).to_vecnormalize(venv)
            model = load_model(cfg.resume, cfg.algo, env=venv, hyperparams=hp,
                               tensorboard_log=str(out / "tb"))
            rb = replay_buffer_path(cfg.resume)
            if getattr(model, "replay_buffer", None) is not None and rb.is_file():
                load_replay_buffer(model, rb)
            history.truncate(int(model.num_timesteps))
        else:
            venv = VecNormalize(venv, norm_obs=norm, norm_reward=norm, clip_obs=CLIP_OBS,
                                gamma=float(hp.get("gamma", 0.99)))
            model = _new_model(cfg, venv, hp, out)
        record("running", model.num_timesteps, 0.0)
        callbacks, closable = make_callbacks(cfg, out, history, agent)
        t0 = time.perf_counter()
        try:
            with _sigterm_as_interrupt():
                model.learn(total_timesteps=cfg.timesteps - int(model.num_timesteps),
                            callback=callbacks, tb_log_name=cfg.algo,
                            reset_num_timesteps=cfg.resume is None, progress_bar=False)
        except KeyboardInterrupt:
            for c in closable:
                c.close()
            ckpt = save_model(model, checkpoint_path(out, model.num_timesteps),
                              replay_buffer=True, agent=agent)
            record("interrupted", model.num_timesteps, time.perf_counter() - t0)
            print(f"\ninterrupted at step {model.num_timesteps}; continue with --resume {ckpt}",
                  file=sys.stderr)
            raise
        except Exception:
            record("failed", model.num_timesteps, time.perf_counter() - t0)
            raise
        wall = time.perf_counter() - t0
        model_path = save_model(model, out / FINAL_MODEL, agent=agent)
        best = out / BEST_MODEL
        best_path = best if history.best is not None and best.is_file() else None
        data = record("complete", model.num_timesteps, wall)
        return TrainResult(model_path, best_path, int(model.num_timesteps), wall, data)
    finally:
        for c in closable:
            c.close()
        close_vec_env(venv)
