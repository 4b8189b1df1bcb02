"""Train Stable-Baselines3 baselines (PPO, SAC, TD3) on ``ntsmc_gym/ArmTracking-v0``.

The learner sees exactly what the model-based controllers see: the observation of the chosen
state estimator (adaptive UKF by default, ``[q_hat, dq_hat, q_ref, dq_ref, ddq_ref]``),
normalized by :class:`~stable_baselines3.common.vec_env.VecNormalize` whose statistics are
saved next to every model file (``X.zip`` -> ``X_vecnormalize.pkl``).

Output directory layout (``train(config)``)::

    DIR/model.zip, DIR/model_vecnormalize.pkl              final model
    DIR/best_model.zip, DIR/best_model_vecnormalize.pkl    best periodic evaluation
    DIR/checkpoints/step_<N>.zip (+ _vecnormalize.pkl, + _replay_buffer.pkl off-policy)
    DIR/tb/                                                TensorBoard logs
    DIR/evaluations.npz                                    EvalCallback history
    DIR/train_config.json                                  configuration, steps, wall time

Hyper-parameters (:data:`HYPERPARAMS`) follow the rl-baselines3-zoo settings for PyBullet
locomotion/manipulation tasks, scaled to a budget of 1e5-2e5 steps; they are documented with
their reasons in ``docs/baselines.md``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from ntsmc_gym import PACKAGE_DIR

ALGOS = ("ppo", "sac", "td3")

#: Evaluation-episode seeds during training are offset by this, so the model selected by
#: EvalCallback is never selected on the seeds used by ``evaluate`` / ``compare`` (0, 1, ...).
EVAL_SEED_OFFSET = 10_000


def _policy_kwargs(algo: str) -> dict[str, Any]:
    import torch.nn as nn

    if algo == "ppo":
        return dict(log_std_init=-2.0, ortho_init=False, activation_fn=nn.ReLU,
                    net_arch=dict(pi=[256, 256], vf=[256, 256]))
    return dict(net_arch=[400, 300])


#: Algorithm -> keyword arguments of the SB3 constructor (besides policy_kwargs, see
#: :func:`_policy_kwargs`). ``"action_noise_std"`` (TD3) is turned into a NormalActionNoise.
HYPERPARAMS: dict[str, dict[str, Any]] = {
    "ppo": dict(
        learning_rate=3e-4, n_steps=1024, batch_size=128, n_epochs=10, gamma=0.99,
        gae_lambda=0.95, clip_range=0.2, ent_coef=0.0, vf_coef=0.5, max_grad_norm=0.5,
        use_sde=True, sde_sample_freq=4,
    ),
    "sac": dict(
        learning_rate=7.3e-4, buffer_size=100_000, batch_size=256, gamma=0.98, tau=0.02,
        train_freq=8, gradient_steps=8, learning_starts=5_000, ent_coef="auto",
        use_sde=True,
    ),
    "td3": dict(
        learning_rate=1e-3, buffer_size=100_000, batch_size=256, gamma=0.98, tau=0.005,
        train_freq=8, gradient_steps=8, learning_starts=5_000, action_noise_std=0.1,
    ),
}


@dataclass
class TrainConfig:
    """One training run.

    Attributes:
        algo: ``"ppo"``, ``"sac"`` or ``"td3"``.
        out: output directory.
        timesteps: total environment steps (with ``resume``: the total to reach).
        scenario, observer, robot: the environment (as for ``evaluate``).
        seed: seed of the learner and of the training episodes.
        n_envs: parallel environments (SubprocVecEnv when > 1).
        resume: a checkpoint ``.zip`` to continue from (its VecNormalize stats next to it).
        episode_seconds: episode length, s (``None``: the scenario's default, 4 s).
        eval_freq: environment steps between evaluations (EvalCallback; best model kept).
        eval_episodes: episodes per evaluation.
        checkpoint_freq: environment steps between checkpoints (0: none).
        reward_error_scale, reward_effort_weight: the env's reward knobs.
        hyperparams: overrides of :data:`HYPERPARAMS` for this algorithm.
        progress: show a tqdm progress bar.
        torch_threads: torch intra-op threads (1 on a shared 2-core machine).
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

    def validate(self) -> None:
        from ntsmc_gym.envs.scenarios import SCENARIOS

        if self.algo not in ALGOS:
            raise ValueError(f"unknown algo {self.algo!r}: expected one of {list(ALGOS)}")
        if self.scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {self.scenario!r}: expected one of "
                             f"{list(SCENARIOS)}")
        for name in ("timesteps", "n_envs", "eval_episodes", "torch_threads"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        for name in ("eval_freq", "checkpoint_freq"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"{name} must be an integer >= 0, got {v!r}")
        if self.episode_seconds is not None and not self.episode_seconds > 0:
            raise ValueError(f"episode_seconds must be positive, got {self.episode_seconds!r}")
        if self.resume is not None and not Path(self.resume).is_file():
            raise ValueError(f"resume checkpoint {self.resume!r} does not exist")
        unknown = set(self.hyperparams) - set(HYPERPARAMS[self.algo]) - {"policy_kwargs"}
        if unknown:
            raise ValueError(f"unknown {self.algo} hyper-parameter(s) {sorted(unknown)}")

    def env_kwargs(self) -> dict[str, Any]:
        kw: dict[str, Any] = dict(robot=self.robot, scenario=self.scenario,
                                  reward_error_scale=self.reward_error_scale,
                                  reward_effort_weight=self.reward_effort_weight)
        if self.episode_seconds is not None:
            kw["episode_seconds"] = self.episode_seconds
        return kw


# ---------------------------------------------------------------------------- env factory
def make_env_fn(env_kwargs: dict[str, Any], observer: str, seed: int,
                monitor: bool = True) -> Callable[[], gym.Env]:
    """A picklable thunk building ``make_observer(gym.make(ENV_ID, **env_kwargs), observer)``."""
    return _EnvThunk(dict(env_kwargs), observer, int(seed), monitor)


@dataclass
class _EnvThunk:
    env_kwargs: dict[str, Any]
    observer: str
    seed: int
    monitor: bool

    def __call__(self) -> gym.Env:
        import ntsmc_gym  # noqa: F401 - registers the env id
        from ntsmc_gym import ENV_ID
        from ntsmc_gym.wrappers import make_observer

        env = make_observer(gym.make(ENV_ID, **self.env_kwargs), self.observer)
        if self.monitor:
            from stable_baselines3.common.monitor import Monitor

            env = Monitor(env)
        env.reset(seed=self.seed)
        env.action_space.seed(self.seed)
        return env


def vecnormalize_path(model_path: str | os.PathLike) -> Path:
    """``X.zip`` -> ``X_vecnormalize.pkl`` (the file that stores its VecNormalize stats)."""
    p = Path(model_path)
    stem = p.name[:-4] if p.name.endswith(".zip") else p.name
    return p.with_name(stem + "_vecnormalize.pkl")


def replay_buffer_path(model_path: str | os.PathLike) -> Path:
    p = Path(model_path)
    stem = p.name[:-4] if p.name.endswith(".zip") else p.name
    return p.with_name(stem + "_replay_buffer.pkl")


def algo_class(algo: str):
    from stable_baselines3 import PPO, SAC, TD3

    try:
        return {"ppo": PPO, "sac": SAC, "td3": TD3}[algo]
    except KeyError:
        raise ValueError(f"unknown algo {algo!r}: expected one of {list(ALGOS)}") from None


# ---------------------------------------------------------------------------- callbacks
def _callbacks(cfg: TrainConfig, out: Path, eval_env, n_envs: int):
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, EvalCallback

    class SaveBestStats(BaseCallback):
        """Called by EvalCallback on a new best: save the VecNormalize stats beside it."""

        def _on_step(self) -> bool:
            vn = self.model.get_vec_normalize_env()
            if vn is not None:
                vn.save(str(vecnormalize_path(out / "best_model.zip")))
            return True

    class Checkpoint(BaseCallback):
        def __init__(self, every: int) -> None:
            super().__init__()
            self.every = every
            self._next = None

        def _on_step(self) -> bool:
            if self._next is None:
                self._next = (self.num_timesteps // self.every + 1) * self.every
            if self.num_timesteps >= self._next:
                self._next += self.every
                path = out / "checkpoints" / f"step_{self.num_timesteps}.zip"
                path.parent.mkdir(parents=True, exist_ok=True)
                self.model.save(str(path))
                vn = self.model.get_vec_normalize_env()
                if vn is not None:
                    vn.save(str(vecnormalize_path(path)))
                if hasattr(self.model, "replay_buffer") and self.model.replay_buffer is not None:
                    self.model.save_replay_buffer(str(replay_buffer_path(path)))
            return True

    class Progress(BaseCallback):
        """A tqdm bar (SB3's own bar needs ``rich``, which is not a dependency)."""

        def __init__(self, total: int) -> None:
            super().__init__()
            self.total = total
            self.bar = None

        def _on_training_start(self) -> None:
            from tqdm import tqdm

            interactive = sys.stderr.isatty()
            self.bar = tqdm(total=self.total, initial=min(self.num_timesteps, self.total),
                            unit="step", desc=f"train {cfg.algo}", dynamic_ncols=True,
                            mininterval=0.5 if interactive else 30.0, file=sys.stderr)

        def _on_step(self) -> bool:
            if self.bar is not None:
                self.bar.update(self.training_env.num_envs)
            return True

        def _on_training_end(self) -> None:
            if self.bar is not None:
                self.bar.close()

    cbs = []
    if cfg.eval_freq > 0:
        cbs.append(EvalCallback(
            eval_env, n_eval_episodes=cfg.eval_episodes,
            eval_freq=max(cfg.eval_freq // n_envs, 1), best_model_save_path=str(out),
            log_path=str(out), deterministic=True, verbose=0,
            callback_on_new_best=SaveBestStats(),
        ))
    if cfg.checkpoint_freq > 0:
        cbs.append(Checkpoint(cfg.checkpoint_freq))
    if cfg.progress:
        cbs.append(Progress(cfg.timesteps))
    return CallbackList(cbs)


# ---------------------------------------------------------------------------- training
@dataclass
class TrainResult:
    """What :func:`train` produced: paths, steps and wall time (s)."""

    model_path: Path
    best_model_path: Path | None
    timesteps: int
    wall_time_s: float
    config: dict[str, Any]


def _atomic_json(path: Path, data: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True, default=str) + "\n")
    os.replace(tmp, path)


def train(cfg: TrainConfig) -> TrainResult:
    """Train (or resume) one SB3 baseline; see the module docstring for the outputs."""
    cfg.validate()
    import torch
    from stable_baselines3.common.noise import NormalActionNoise
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize

    torch.set_num_threads(cfg.torch_threads)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    env_kwargs = cfg.env_kwargs()
    fns = [make_env_fn(env_kwargs, cfg.observer, cfg.seed + i) for i in range(cfg.n_envs)]
    venv = SubprocVecEnv(fns, start_method="spawn") if cfg.n_envs > 1 else DummyVecEnv(fns)
    eval_venv = DummyVecEnv([make_env_fn(env_kwargs, cfg.observer,
                                         EVAL_SEED_OFFSET + cfg.seed)])
    cls = algo_class(cfg.algo)
    norm_reward = cfg.algo == "ppo"
    hp = {**HYPERPARAMS[cfg.algo], **cfg.hyperparams}
    gamma = float(hp.get("gamma", 0.99))
    try:
        if cfg.resume is not None:
            stats = vecnormalize_path(cfg.resume)
            if not stats.is_file():
                raise ValueError(f"resume: VecNormalize statistics {str(stats)!r} not found "
                                 f"next to {cfg.resume!r}")
            venv = VecNormalize.load(str(stats), venv)
            venv.training = True
            model = cls.load(cfg.resume, env=venv, device="cpu",
                             tensorboard_log=str(out / "tb"))
            rb = replay_buffer_path(cfg.resume)
            if hasattr(model, "load_replay_buffer") and rb.is_file():
                model.load_replay_buffer(str(rb))
            reset = False
        else:
            venv = VecNormalize(venv, norm_obs=True, norm_reward=norm_reward, clip_obs=10.0,
                                gamma=gamma)
            kwargs = dict(hp)
            policy_kwargs = {**_policy_kwargs(cfg.algo), **kwargs.pop("policy_kwargs", {})}
            noise_std = kwargs.pop("action_noise_std", None)
            if noise_std is not None:
                n = venv.action_space.shape[0]
                kwargs["action_noise"] = NormalActionNoise(np.zeros(n), noise_std * np.ones(n))
            model = cls("MlpPolicy", venv, policy_kwargs=policy_kwargs, seed=cfg.seed,
                        device="cpu", tensorboard_log=str(out / "tb"), verbose=0, **kwargs)
            reset = True
        eval_env = VecNormalize(eval_venv, norm_obs=True, norm_reward=False, clip_obs=10.0,
                                training=False)
        remaining = cfg.timesteps - int(model.num_timesteps)
        if remaining <= 0:
            raise ValueError(f"checkpoint already has {model.num_timesteps} steps >= "
                             f"--timesteps {cfg.timesteps}")
        callbacks = _callbacks(cfg, out, eval_env, cfg.n_envs)
        t0 = time.perf_counter()
        model.learn(total_timesteps=remaining, callback=callbacks, tb_log_name=cfg.algo,
                    reset_num_timesteps=reset, progress_bar=False)
        wall = time.perf_counter() - t0
        model_path = out / "model.zip"
        model.save(str(model_path))
        model.get_vec_normalize_env().save(str(vecnormalize_path(model_path)))
        best = out / "best_model.zip"
        best_path = best if best.is_file() and vecnormalize_path(best).is_file() else None
        previous = 0.0
        cfg_file = out / "train_config.json"
        if cfg.resume is not None and cfg_file.is_file():
            try:
                previous = float(json.loads(cfg_file.read_text()).get("wall_time_s", 0.0))
            except (ValueError, OSError):
                previous = 0.0
        record = {
            "config": dataclasses.asdict(cfg),
            "hyperparams": {k: v for k, v in hp.items()},
            "policy_kwargs": repr(_policy_kwargs(cfg.algo)),
            "vecnormalize": {"norm_obs": True, "norm_reward": norm_reward, "clip_obs": 10.0},
            "timesteps": int(model.num_timesteps),
            "wall_time_s": previous + wall,
            "this_run_wall_time_s": wall,
            "command": " ".join(sys.argv),
        }
        _atomic_json(cfg_file, record)
        return TrainResult(model_path, best_path, int(model.num_timesteps), wall, record)
    finally:
        venv.close()
        eval_venv.close()


# ---------------------------------------------------------------------------- export
def export_baseline(run_dir: str | os.PathLike, dest: str | os.PathLike,
                    which: str = "best_model") -> Path:
    """Copy a run's model (``best_model`` or ``model``) and its VecNormalize statistics to
    ``dest/model.zip`` + ``dest/model_vecnormalize.pkl`` (+ ``train_config.json``), slimmed
    for inference: the optimizers' moment estimates are replaced by fresh (empty) state, which
    keeps the file small. Resuming from an exported model restarts those moments.
    """
    import shutil

    import torch

    run_dir, dest = Path(run_dir), Path(dest)
    src = run_dir / f"{which}.zip"
    stats = vecnormalize_path(src)
    if not src.is_file() or not stats.is_file():
        raise ValueError(f"{str(src)!r} or its statistics {str(stats)!r} are missing")
    cfg = json.loads((run_dir / "train_config.json").read_text())
    algo = cfg["config"]["algo"]
    model = algo_class(algo).load(str(src), device="cpu")
    for owner in (model.policy, getattr(model, "actor", None), getattr(model, "critic", None)):
        opt = getattr(owner, "optimizer", None) if owner is not None else None
        if isinstance(opt, torch.optim.Optimizer):
            opt.state.clear()
    ent_opt = getattr(model, "ent_coef_optimizer", None)
    if isinstance(ent_opt, torch.optim.Optimizer):
        ent_opt.state.clear()
    dest.mkdir(parents=True, exist_ok=True)
    out = dest / "model.zip"
    tmp = dest / "model.tmp.zip"
    model.save(str(tmp))
    os.replace(tmp, out)
    shutil.copyfile(stats, vecnormalize_path(out))
    evals = run_dir / "evaluations.npz"
    record = dict(cfg)
    record["exported_from"] = which
    if evals.is_file():
        data = np.load(evals)
        record["evaluations"] = {
            "timesteps": data["timesteps"].tolist(),
            "mean_reward": data["results"].mean(axis=1).tolist(),
            "mean_ep_length": data["ep_lengths"].mean(axis=1).tolist(),
        }
    _atomic_json(dest / "train_config.json", record)
    return out


def baselines_table(root: str | os.PathLike | None = None) -> str:
    """Markdown table of the committed baselines, read from their ``train_config.json``."""
    root = Path(root) if root is not None else PACKAGE_DIR / "baselines"
    lines = ["| algo | steps | wall time (s) | steps/s | n_envs | best eval at step | "
             "best eval mean reward | best eval mean episode length (steps) | model.zip (kB) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for algo in ALGOS:
        f = root / algo / "train_config.json"
        if not f.is_file():
            continue
        r = json.loads(f.read_text())
        ev = r.get("evaluations", {})
        rewards = ev.get("mean_reward", [])
        if rewards:
            i = int(np.argmax(rewards))
            at, rew = ev["timesteps"][i], f"{rewards[i]:.1f}"
            length = f"{ev['mean_ep_length'][i]:.0f}"
        else:
            at, rew, length = "-", "-", "-"
        size = (root / algo / "model.zip").stat().st_size / 1024
        wall = float(r["wall_time_s"])
        lines.append(f"| {algo} | {r['timesteps']} | {wall:.0f} | {r['timesteps'] / wall:.0f} | "
                     f"{r['config']['n_envs']} | {at} | {rew} | {length} | {size:.0f} |")
    return "\n".join(lines)
