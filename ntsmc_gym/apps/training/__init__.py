"""Training of the Stable-Baselines3 baselines (PPO, SAC, TD3) on ``ntsmc_gym/ArmTracking-v0``.

* :mod:`.config` - :class:`TrainConfig`;
* :mod:`.envs` - the picklable env thunk (``make_env``) and the run's VecEnv;
* :mod:`.vec_adapter` - :class:`AgentVecEnv`, the agent's stack batched on the vector env
  (an SB3 VecEnv; imported on first use, it needs SB3);
* :mod:`.evaluation`, :mod:`.callbacks` - periodic evaluation through ``rollout``, best model,
  checkpoints, progress;
* :mod:`.train` - :func:`train`; :mod:`.export` - :func:`export_baseline`,
  :func:`baselines_table`.

How an agent is stored, loaded and run (records, checkpoints, statistics, the manifest, the
predictor) is :mod:`ntsmc_gym.apps.agents`; its public names are re-exported here.
Importing this package does not import torch or SB3 (only :func:`train` and the loaders do).
"""

from ntsmc_gym.apps.agents.agent import (
    TRAINED_ON,
    AgentPredictor,
    AgentSpec,
    DeterministicAction,
    agent_path,
    load_agent_spec,
    save_agent_spec,
)
from ntsmc_gym.apps.agents.checkpoints import (
    build_model,
    checkpoint_info,
    load_model,
    load_replay_buffer,
    model_record,
    model_stats,
    read_model_data,
    read_model_record,
    save_model,
    save_replay_buffer,
    write_model_files,
)
from ntsmc_gym.apps.agents.manifest import check_shipped, update_manifest
from ntsmc_gym.apps.agents.obs_stats import (
    ObsStats,
    load_obs_stats,
    load_trusted_vecnormalize,
    save_obs_stats,
)
from ntsmc_gym.apps.agents.paths import (
    BEST_MODEL,
    EVALUATIONS,
    FINAL_MODEL,
    TRAIN_CONFIG,
    checkpoint_path,
    model_record_path,
    obs_stats_path,
    portable_path,
    replay_buffer_path,
    train_state_path,
)

from .config import (
    ALGOS,
    EVAL_SEED_OFFSET,
    HYPERPARAMS,
    TrainConfig,
    algo_class,
    policy_kwargs,
    train_command_line,
)
from .envs import EnvThunk, make_env_fn, make_vec_env
from .evaluation import EvalHistory, EvalResult, NormalizedPredictor, evaluate_predictor
from .export import (
    BASELINE_NAMES,
    WHICH,
    PreparedExport,
    baselines_table,
    export_baseline,
    prepare_export,
    write_export,
)
from .train import TrainResult, check_inputs, init_policy, train

__all__ = [
    "ALGOS",
    "BASELINE_NAMES",
    "AgentPredictor",
    "AgentSpec",
    "AgentVecEnv",
    "DeterministicAction",
    "TRAINED_ON",
    "build_model",
    "checkpoint_info",
    "model_record",
    "model_record_path",
    "read_model_record",
    "train_state_path",
    "write_model_files",
    "agent_path",
    "check_shipped",
    "init_policy",
    "load_agent_spec",
    "load_trusted_vecnormalize",
    "save_agent_spec",
    "update_manifest",
    "BEST_MODEL",
    "EVALUATIONS",
    "EVAL_SEED_OFFSET",
    "FINAL_MODEL",
    "HYPERPARAMS",
    "TRAIN_CONFIG",
    "WHICH",
    "EnvThunk",
    "EvalHistory",
    "EvalResult",
    "NormalizedPredictor",
    "PreparedExport",
    "ObsStats",
    "TrainConfig",
    "TrainResult",
    "algo_class",
    "baselines_table",
    "check_inputs",
    "checkpoint_path",
    "evaluate_predictor",
    "export_baseline",
    "load_model",
    "load_obs_stats",
    "load_replay_buffer",
    "make_env_fn",
    "make_vec_env",
    "model_stats",
    "obs_stats_path",
    "policy_kwargs",
    "prepare_export",
    "portable_path",
    "read_model_data",
    "replay_buffer_path",
    "save_model",
    "save_obs_stats",
    "save_replay_buffer",
    "train",
    "train_command_line",
    "write_export",
]


def __getattr__(name: str) -> object:
    """:class:`~.vec_adapter.AgentVecEnv` on first use (it subclasses SB3's VecEnv)."""
    if name == "AgentVecEnv":
        from .vec_adapter import AgentVecEnv

        return AgentVecEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
