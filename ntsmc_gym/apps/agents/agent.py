"""What an RL agent is besides its network: :class:`AgentSpec`, recorded as JSON beside every
model (``X_agent.json``), and :class:`AgentPredictor`, which runs a trained agent on the
estimator's observations exactly as it was trained.

Training stack (inner to outer), built by :meth:`AgentSpec.wrap_env` on a ``make_env`` env
(the state observer's output)::

    [ResidualAction(base, alpha)] -> TrackingObservation -> ActionRepeat(k) -> TrackingReward

so the base controller (residual agents) acts at every 500 Hz control step on the
estimator's observation, the features (and the leaky error integral) are updated at every
control step, and the agent decides every ``k`` steps. :class:`AgentPredictor` reproduces
this stack step by step on a plain observed env (``compare``, ``evaluate``, the periodic
evaluation during training): same feature code (:class:`~ntsmc_gym.wrappers.TrackingFeatures`),
same residual arithmetic (:func:`~ntsmc_gym.wrappers.residual_command`), same base gains
(recorded in the file, not looked up again).

File layout::

    {"format": "ntsmc-gym/agent", "version": 1, "algo": "sac",
     "observation": {"name": "tracking", "config": {...TrackingConfig...},
                     "layout": {"e": [0, 6], ...}},
     "action_repeat": 4,
     "residual": {"base": "pd", "params": {...}, "gains_source": "...", "alpha": 0.1} | null,
     "reward": {...TrackingReward keywords...},
     "trained_on": {"robot": "puma560", "scenario": "full", "observer": "adaptive"}}

``trained_on`` names the environment of the training run (a URDF or tuned-observer path as
recorded in ``train_config.json``, i.e. portable); records written before it existed load
with ``None`` for each (unknown). :attr:`AgentSpec.trained_on` is what a caller checks
before running an agent on another robot.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from gymnasium import spaces

from ntsmc_gym.apps.outputs import atomic_write_json
from ntsmc_gym.policies import available_policies, make_policy
from ntsmc_gym.spec import task_spec
from ntsmc_gym.wrappers import (
    ActionRepeat,
    ResidualAction,
    TrackingConfig,
    TrackingFeatures,
    TrackingObservation,
    TrackingReward,
    residual_command,
)
from ntsmc_gym.wrappers.tracking import tracking_layout

from .algorithms import ALGOS
from .manifest import read_checked_json
from .paths import model_stem

if TYPE_CHECKING:
    import gymnasium as gym

    from ntsmc_gym.policies import ControllerPolicy

__all__ = ["AGENT_FORMAT", "TRAINED_ON", "AgentPredictor", "AgentSpec", "DeterministicAction",
           "agent_path", "load_agent_spec", "save_agent_spec"]

AGENT_FORMAT = "ntsmc-gym/agent"
_REWARD_KEYS = ("error_scale", "error_clip", "action_rate_weight", "action_weight", "gamma",
                "termination_reward")


#: the environment fields of :attr:`AgentSpec.trained_on`
TRAINED_ON = ("robot", "scenario", "observer")


def agent_path(model_path: str | os.PathLike) -> Path:
    """``X.pt`` (or a legacy ``X.zip``) -> ``X_agent.json``."""
    p = Path(model_path)
    return p.with_name(model_stem(p) + "_agent.json")


@dataclass(frozen=True)
class AgentSpec:
    """The wrappers an agent was trained inside (everything but the network).

    Attributes:
        algo: ``"ppo"``, ``"sac"`` or ``"td3"``.
        tracking: :class:`~ntsmc_gym.wrappers.TrackingConfig` fields (JSON floats).
        action_repeat: control steps per agent decision (>= 1).
        base: residual base controller name (``make_policy``), or ``None`` (pure torque).
        base_params: its gains (config dataclass fields), as resolved when training began.
        gains_source: where they came from (``"default"`` or a gains file name).
        alpha: residual authority, fraction of τ_max.
        reward: :class:`~ntsmc_gym.wrappers.TrackingReward` keywords (training only).
        robot, scenario, observer: what it was trained on (the training run's names, or
            portable paths); ``None``: unknown (a record of an earlier version).
    """

    algo: str
    tracking: dict[str, float] = field(default_factory=dict)
    action_repeat: int = 4
    base: str | None = None
    base_params: dict[str, Any] = field(default_factory=dict)
    gains_source: str = "default"
    alpha: float = 0.1
    reward: dict[str, Any] = field(default_factory=dict)
    robot: str | None = None
    scenario: str | None = None
    observer: str | None = None

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"unknown algo {self.algo!r}: expected one of {list(ALGOS)}")
        if not isinstance(self.tracking, dict):
            raise ValueError(f"tracking must be a dict, got {type(self.tracking).__name__}")
        unknown = set(self.tracking) - set(TrackingConfig.__dataclass_fields__)
        if unknown:
            raise ValueError(f"unknown tracking option(s) {sorted(unknown)}; valid: "
                             f"{sorted(TrackingConfig.__dataclass_fields__)}")
        object.__setattr__(self, "tracking", TrackingConfig(**self.tracking).to_json())
        r = self.action_repeat
        if isinstance(r, bool) or not isinstance(r, int) or r < 1:
            raise ValueError(f"action_repeat must be an integer >= 1, got {r!r}")
        if self.base is not None:
            if self.base not in available_policies():
                raise ValueError(f"unknown residual base {self.base!r}: expected one of "
                                 f"{available_policies()}")
        a = self.alpha
        if isinstance(a, bool) or not isinstance(a, int | float) or not math.isfinite(a) or \
                not 0 < a <= 1:
            raise ValueError(f"alpha must be in (0, 1], got {a!r}")
        if not isinstance(self.reward, dict) or set(self.reward) - set(_REWARD_KEYS):
            raise ValueError(f"reward options must be a dict with keys among "
                             f"{list(_REWARD_KEYS)}, got {self.reward!r}")
        for name in ("base_params", "reward"):
            try:
                json.dumps(getattr(self, name), allow_nan=False)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"{name} must be plain JSON values ({exc})") from None
        for name in TRAINED_ON:
            v = getattr(self, name)
            if v is not None and (not isinstance(v, str) or not v):
                raise ValueError(f"{name} (trained on) must be a non-empty string or None, "
                                 f"got {v!r}")

    @property
    def residual(self) -> bool:
        return self.base is not None

    @property
    def trained_on(self) -> dict[str, str | None]:
        """``{"robot": ..., "scenario": ..., "observer": ...}`` of the training run; a value
        is ``None`` where the record does not say (records of earlier versions).

        >>> AgentSpec(algo="sac", robot="puma560", scenario="full").trained_on
        {'robot': 'puma560', 'scenario': 'full', 'observer': None}
        """
        return {name: getattr(self, name) for name in TRAINED_ON}

    # ------------------------------------------------------------------ JSON
    def to_json(self, n_joints: int | None = None) -> dict[str, Any]:
        obs: dict[str, Any] = {"name": "tracking", "config": dict(self.tracking)}
        if n_joints is not None:
            obs["layout"] = {k: [s.start, s.stop]
                             for k, s in tracking_layout(int(n_joints)).items()}
        return {"format": AGENT_FORMAT, "version": 1, "algo": self.algo, "observation": obs,
                "action_repeat": self.action_repeat,
                "residual": None if self.base is None else {
                    "base": self.base, "params": dict(self.base_params),
                    "gains_source": self.gains_source, "alpha": self.alpha},
                "reward": dict(self.reward),
                "trained_on": self.trained_on}

    @classmethod
    def from_json(cls, data: Any) -> AgentSpec:
        """Parse :meth:`to_json`'s output (``ValueError`` on anything else)."""
        if not isinstance(data, dict) or data.get("format") != AGENT_FORMAT:
            raise ValueError(f"not an {AGENT_FORMAT!r} document")
        if data.get("version") != 1:
            raise ValueError(f"unsupported {AGENT_FORMAT} version {data.get('version')!r}")
        try:
            obs, res = data["observation"], data.get("residual")
            if obs.get("name") != "tracking":
                raise ValueError(f"unknown observation {obs.get('name')!r}")
            kw: dict[str, Any] = {}
            if res is not None:
                kw = dict(base=res["base"], base_params=dict(res.get("params", {})),
                          gains_source=str(res.get("gains_source", "default")),
                          alpha=res["alpha"])
            trained = data.get("trained_on") or {}
            if not isinstance(trained, dict) or set(trained) - set(TRAINED_ON):
                raise ValueError(f"trained_on must be an object with keys among "
                                 f"{list(TRAINED_ON)}, got {trained!r}")
            spec = cls(algo=data["algo"], tracking=dict(obs["config"]),
                       action_repeat=data["action_repeat"], reward=dict(data.get("reward", {})),
                       **{k: trained.get(k) for k in TRAINED_ON}, **kw)
        except (KeyError, TypeError, AttributeError) as exc:
            raise ValueError(f"malformed {AGENT_FORMAT} document ({type(exc).__name__}: "
                             f"{exc})") from None
        layout = obs.get("layout")
        if layout is not None:
            n = len(range(*layout["e"]))
            if spec.to_json(n)["observation"]["layout"] != layout:
                raise ValueError(f"recorded observation layout {layout} is not this "
                                 "version's TrackingObservation layout")
        return spec

    # ------------------------------------------------------------------ envs
    def make_base(self, env: Any) -> ControllerPolicy:
        """The residual base controller on ``env`` (``None`` for a pure agent)."""
        if self.base is None:
            return None

        return make_policy(self.base, env, **self.base_params)

    def wrap_env(self, env: gym.Env) -> gym.Env:
        """The training stack on an observed env (see the module docstring)."""

        if self.base is not None:
            env = ResidualAction(env, self.make_base(env), alpha=self.alpha)
        env = TrackingObservation(env, **self.tracking)
        env = ActionRepeat(env, self.action_repeat)
        return TrackingReward(env, **self.reward)


def save_agent_spec(spec: AgentSpec, path: str | os.PathLike, n_joints: int) -> Path:
    """Write ``spec`` to ``path`` (JSON, atomically)."""
    return atomic_write_json(path, spec.to_json(n_joints))


def load_agent_spec(path: str | os.PathLike) -> AgentSpec:
    """Read :func:`save_agent_spec`'s file (JSON only: no code runs; a shipped file is checked
    against its manifest first)."""
    p = Path(path)
    data = read_checked_json(p, "agent record")
    try:
        return AgentSpec.from_json(data)
    except ValueError as exc:
        raise ValueError(f"agent record {str(p)!r}: {exc}") from None


class DeterministicAction:
    """``model.predict(row, deterministic=True)[0]`` for one observation row, without SB3's
    per-call wrapping (about 0.5 to 1 ms a call: training-mode switch, observation checks
    and copies, the action distribution object).

    Does what ``BasePolicy.predict`` does for a Box observation and a Box action, in the same
    order and with the same dtypes: the row as a tensor of its own dtype (the policy's
    feature extractor casts it to float32, as in SB3), under ``torch.no_grad()`` the
    network's deterministic action, then ``policy.unscale_action`` for squashed policies
    (SAC, TD3) or ``np.clip`` to the action bounds (PPO). The deterministic action is read
    from the network directly where SB3's is exactly that expression: PPO's Gaussian mean
    (``action_net`` on the actor latent), SAC's ``tanh`` of its mean (the log-std head is not
    needed), TD3's actor; any other policy goes through ``policy._predict``. Actions are bit
    for bit SB3's (``tests/test_rl_checkpoints.py``, all six shipped agents).
    """

    def __init__(self, model: Any) -> None:
        self.policy = model.policy
        space = model.action_space
        if not isinstance(space, spaces.Box) or \
                not isinstance(model.observation_space, spaces.Box):
            raise ValueError("DeterministicAction needs Box observation and action spaces")
        self.obs_shape = tuple(model.observation_space.shape)
        self.shape = tuple(space.shape)
        self.low, self.high = space.low, space.high
        self.squash = bool(self.policy.squash_output)
        self.forward = _deterministic_forward(self.policy)

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        import torch

        if self.policy.training:  # SB3 switches to eval mode on every call
            self.policy.set_training_mode(False)
        x = torch.as_tensor(np.asarray(observation).reshape((-1, *self.obs_shape)))
        with torch.no_grad():
            actions = self.forward(x)
        a = actions.cpu().numpy().reshape((-1, *self.shape))
        a = self.policy.unscale_action(a) if self.squash else np.clip(a, self.low, self.high)
        return a[0]


def _deterministic_forward(policy: Any) -> Any:
    """``x -> policy._predict(x, deterministic=True)``, by the network's own layers where
    that is all SB3 computes (see :class:`DeterministicAction`)."""
    import torch
    from stable_baselines3.common.distributions import (
        DiagGaussianDistribution,
        SquashedDiagGaussianDistribution,
    )
    from stable_baselines3.common.policies import ActorCriticPolicy, BaseModel
    from stable_baselines3.sac.policies import SACPolicy
    from stable_baselines3.td3.policies import TD3Policy

    if type(policy) is ActorCriticPolicy and \
            type(policy.action_dist) is DiagGaussianDistribution:  # PPO's mean action
        extractor, mlp, head = (policy.pi_features_extractor, policy.mlp_extractor,
                                policy.action_net)
        return lambda x: head(mlp.forward_actor(BaseModel.extract_features(policy, x,
                                                                           extractor)))
    if type(policy) is SACPolicy and not policy.actor.use_sde and \
            type(policy.actor.action_dist) is SquashedDiagGaussianDistribution:
        actor = policy.actor  # the mode of the squashed Gaussian: tanh(mean)
        return lambda x: torch.tanh(actor.mu(actor.latent_pi(
            BaseModel.extract_features(actor, x, actor.features_extractor))))
    if type(policy) is TD3Policy:
        return policy.actor
    return lambda x: policy._predict(x, deterministic=True)


class AgentPredictor:
    """A trained agent on a plain observed env, behind SB3's ``predict``: one observation
    (d,) or a batch (B, d) of a vector env, per-row memory reset where ``episode_start``.

    Reproduces :meth:`AgentSpec.wrap_env`'s stack: on every call the features are advanced
    with the new observation, every ``action_repeat`` calls of a row the network is asked for
    that row (observation normalized by ``stats``, deterministic; the rows due are asked in
    turn), and a residual agent adds its action to the base controller's of this step.

    The network is asked one row at a time even in a batch: torch's float32 matrix products
    round differently for a batch of B rows than for one (measured: 1e-8 to 1e-7 rad apart
    after 0.4 s on ``full``), and an episode must not depend on the batch it ran in. The
    features, the base controller and the environment stay batched. A deterministic row
    goes through :class:`DeterministicAction` (SB3's ``predict`` without its per-call
    overhead, same actions bit for bit); ``deterministic=False`` through ``model.predict``.

    Args:
        model: the SB3 model. stats: its :class:`~.obs_stats.ObsStats` (or ``None``).
        spec: the agent's record. env: the observed env it runs on (the base is built on it).
    """

    sliding_variable = None

    def __init__(self, model: Any, stats: Any, spec: AgentSpec, env: Any) -> None:
        ts = task_spec(env)
        self.model, self.spec = model, spec
        self.stats = stats if stats is not None and stats.norm_obs else None
        self.features = TrackingFeatures(dict(ts.obs_layout), ts.n_joints, ts.control_dt,
                                         TrackingConfig(**spec.tracking))
        expected = (self.features.dim,)
        if tuple(model.observation_space.shape) != expected:
            raise ValueError(f"the model takes observations of shape "
                             f"{tuple(model.observation_space.shape)}, its agent record gives "
                             f"{expected}")
        self.base = spec.make_base(env)
        self.n = ts.n_joints
        self._act = DeterministicAction(model)
        self._k = np.zeros(0, dtype=np.int64)  # (B,) calls since each row's episode start
        self._agent = np.zeros((0, self.n), dtype=np.float32)  # (B, n) last network actions

    def predict(self, observation: np.ndarray, state: Any = None,
                episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        obs = np.asarray(observation)
        single = obs.ndim == 1
        if obs.ndim not in (1, 2):
            raise ValueError(f"observation must have shape (d,) or (B, d), got {obs.shape}")
        x = obs.reshape(1, -1) if single else obs
        B = x.shape[0]
        if self._k.shape[0] != B:  # a new batch: every row starts
            start = np.ones(B, dtype=bool)
            self._k = np.zeros(B, dtype=np.int64)
            self._agent = np.zeros((B, self.n), dtype=np.float32)
        elif episode_start is None:
            start = np.zeros(B, dtype=bool)
        else:
            start = np.asarray(episode_start, dtype=bool).reshape(-1)
            if start.shape != (B,):
                raise ValueError(f"episode_start must have shape ({B},), got {start.shape}")
        self._k[start] = 0
        self._agent[start] = 0.0
        feat = self.features.advance(x, self._agent, start)
        due = self._k % self.spec.action_repeat == 0
        for i in np.flatnonzero(due):  # one row per call: see the class doc
            f = feat[i] if self.stats is None else self.stats.normalize(feat[i])
            if deterministic:
                a = self._act(f)
            else:
                a, _ = self.model.predict(f, deterministic=False)
            self._agent[i] = np.asarray(a, dtype=np.float32).reshape(self.n)
        self._k += 1
        if self.base is None:
            out = self._agent.copy()
        else:
            base, _ = self.base.predict(obs, state=None, episode_start=start,
                                        deterministic=True)
            out = residual_command(base, self._agent, self.spec.alpha).reshape(B, self.n)
        return (out[0] if single else out), state
