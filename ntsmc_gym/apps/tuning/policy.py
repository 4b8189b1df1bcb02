"""Tuning a controller's gains with MCSS on training seeds: :func:`tune_policy`.

Search spaces (:data:`SEARCH_SPACES`): a handful of fields of each policy's config dataclass,
gains searched in log10 (they span decades), damping ratios linearly. Every range contains
the config's default. Units as in :mod:`ntsmc_gym.policies` (e = q − q_d in rad):

======================  ==================================================================
``pd``, ``ctc``         ``omega`` 3-100 rad/s (log; closed-loop bandwidth), ``zeta``
                        0.3-2 (linear; damping ratio)
``smc``                 ``lam`` 1-100 1/s (surface slope), ``k`` 1-1000 rad/s² (switching
                        gain), ``phi`` 0.01-10 rad/s (boundary layer), all log
``ntsmc``               ``beta`` 1-300 (surface gain B), ``k`` 1-1000 rad/s², log
``ntsmc-sat``           as ``ntsmc`` plus ``phi`` 0.001-0.5 rad (boundary layer), log
``nn-ntsmc``            ``beta`` 2-300, ``k_s`` 50-5e4 1/s² (linear robust term), ``k_r``
                        0.1-100 rad/s² (tanh term), ``gain`` 1e3-1e8 (learning rate Γ), log
``nn-off``              as ``nn-ntsmc`` without ``gain`` (the network is disabled)
``pid``                 ``omega`` 3-100 rad/s (log), ``zeta`` 0.3-2 (linear), ``ki_ratio``
                        0.01-1 (K_i = ki_ratio·ω·K_p; log)
``sta``                 ``lam`` 1-300 1/s (surface slope), ``k1`` 0.1-1000
                        rad^½/s^{3/2}, ``k2`` 1-1e5 rad/s³ (super-twisting gains), all log
``zero``                nothing to tune (:data:`UNTUNABLE`): tune-policy refuses it
======================  ==================================================================

Cost of a candidate: the mean over the training seeds of
``RMSE + λ · chattering/τmax`` — the episode's tracking RMSE ``sqrt(mean_{t,j} (q − q_ref)²)``
(rad, :func:`ntsmc_gym.apps.evaluation.metrics.rmse`) plus λ times its normalized chattering
(1/s, :func:`ntsmc_gym.apps.evaluation.metrics.chattering_normalized`), from
:func:`ntsmc_gym.rollout.rollout` with the chosen observer. λ = :data:`CHATTERING_WEIGHT` =
1e-4 rad·s: a torque that sweeps 10 times its joint's limit per second (averaged over joints)
costs as much as 1 mrad of tracking error, so tracking dominates until the torque becomes
violently rough (a tracking-only cost drives ``ctc`` to its 100 rad/s bound at 3.8× the
default's chattering). A terminated episode (joint limit, non-finite state, non-finite
torque) costs :data:`FAILED_EPISODE_COST`. The defaults are
scored first on the same seeds; if no candidate beats them the defaults are kept (the file
says ``"source": "defaults"``), so the tuned gains are never worse on the training seeds.
Evaluate the result on *other* seeds (``ntsmc-gym evaluate`` starts at seed 0; the default
training seeds are 1000-1002).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from ntsmc_gym.apps.evaluation.metrics import chattering_normalized, rmse
from ntsmc_gym.apps.gains import save_gains
from ntsmc_gym.apps.jobs import check_workers
from ntsmc_gym.apps.outputs import check_output_path
from ntsmc_gym.apps.registry import CONTROLLERS, GainRange
from ntsmc_gym.optim import OptimizeResult
from ntsmc_gym.policies import make_policy
from ntsmc_gym.rollout import make_env, make_vector_env, rollout

from .checks import check_seconds, check_seed, check_seeds, resolve_config
from .search import check_budget, check_method, population_search

__all__ = ["FAILED_EPISODE_COST", "SEARCH_SPACES", "GainRange", "PolicyTuneResult",
           "PolicyTuningConfig", "PolicyTuningCost", "default_params", "tune_policy"]

#: cost of a terminated episode, rad (above any RMSE an arm inside its joint limits can have)
FAILED_EPISODE_COST = 100.0
#: λ of the cost ``RMSE + λ · chattering/τmax``, rad·s (module docstring)
CHATTERING_WEIGHT = 1e-4


#: policy name -> the fields it tunes (module docstring; read from the apps registry)
SEARCH_SPACES: dict[str, tuple[GainRange, ...]] = {
    e.name: e.search_space for e in CONTROLLERS.entries() if e.search_space}
#: policies with no gains (not in :data:`SEARCH_SPACES`) -> why tune-policy refuses them
UNTUNABLE: dict[str, str] = {
    e.name: e.untunable for e in CONTROLLERS.entries() if e.untunable is not None}


def _space(policy: str) -> tuple[GainRange, ...]:
    if policy in UNTUNABLE:
        raise ValueError(f"policy {policy!r} cannot be tuned: {UNTUNABLE[policy]}; tunable "
                         f"policies: {list(SEARCH_SPACES)}")
    if policy not in SEARCH_SPACES:
        raise ValueError(f"unknown policy {policy!r}: expected one of {list(SEARCH_SPACES)}")
    return SEARCH_SPACES[policy]


def default_params(policy: str) -> dict[str, Any]:
    """The config defaults of the fields ``policy`` tunes."""
    space = _space(policy)
    defaults = CONTROLLERS[policy].config_class()
    return {g.field: getattr(defaults, g.field) for g in space}


@dataclass(frozen=True)
class PolicyTuningConfig:
    """What :func:`tune_policy` tunes (validated at construction; ``ValueError`` names a bad
    field).

    Attributes:
        policy: a name of :data:`SEARCH_SPACES` (a tunable controller of the registry).
        scenario, observer, robot: of the training env (:func:`ntsmc_gym.rollout.make_env`);
            observer a name or a tuned-covariance ``.json`` path.
        budget: candidate evaluations (each one episode per seed), >= 4.
        seeds: training episode seeds (distinct from the evaluation seeds).
        episode_seconds: training episode length, s.
        method: ``"mcss"`` or ``"css"``. optimizer_seed: its seed.
        n_agents: population size (``None``: :func:`~.search.default_agents`).
        env_overrides: further ``ArmTrackingConfig`` fields.
        chattering_weight: λ of the cost, rad·s (>= 0; 0 scores tracking only).
    """

    policy: str = "ctc"
    scenario: str = "full"
    observer: str = "adaptive"
    budget: int = 60
    seeds: tuple[int, ...] = (1000, 1001, 1002)
    robot: str = "puma560"
    episode_seconds: float = 2.0
    method: str = "mcss"
    optimizer_seed: int = 0
    n_agents: int | None = None
    env_overrides: Mapping[str, Any] = field(default_factory=dict)
    chattering_weight: float = CHATTERING_WEIGHT

    def __post_init__(self) -> None:
        _space(self.policy)
        budget, agents = check_budget(self.budget, self.n_agents)
        object.__setattr__(self, "budget", budget)
        object.__setattr__(self, "n_agents", agents)
        object.__setattr__(self, "seeds", check_seeds(self.seeds))
        object.__setattr__(self, "episode_seconds", check_seconds(self.episode_seconds))
        object.__setattr__(self, "optimizer_seed",
                           check_seed(self.optimizer_seed, "optimizer_seed"))
        object.__setattr__(self, "env_overrides", dict(self.env_overrides))
        if isinstance(self.observer, os.PathLike):
            object.__setattr__(self, "observer", os.fspath(self.observer))
        check_method(self.method)
        w = self.chattering_weight
        if isinstance(w, bool) or not isinstance(w, int | float) or not (math.isfinite(w)
                                                                         and w >= 0):
            raise ValueError(f"chattering_weight must be a finite number >= 0 (rad·s), "
                             f"got {w!r}")
        for key in ("scenario", "observer", "robot"):
            if not isinstance(getattr(self, key), str) or not getattr(self, key):
                raise ValueError(f"{key} must be a non-empty string, got "
                                 f"{getattr(self, key)!r}")


#: one live training env per process (workers keep theirs across the candidates of a batch)
_ENV_CACHE: dict[str, gym.Env] = {}


def _release_env() -> None:
    while _ENV_CACHE:
        _ENV_CACHE.popitem()[1].close()


class PolicyTuningCost:
    """Picklable cost: decision vector (d,) -> mean of ``RMSE + λ·chattering/τmax`` over the
    seeds (rad)."""

    def __init__(self, config: PolicyTuningConfig) -> None:
        self.config = config
        self.space = _space(config.policy)

    def bounds(self) -> list[tuple[float, float]]:
        return [g.bounds() for g in self.space]

    def params(self, x: np.ndarray) -> dict[str, float]:
        """Decision vector -> config fields."""
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.shape != (len(self.space),):
            raise ValueError(f"decision vector must have shape ({len(self.space)},), "
                             f"got {x.shape}")
        return {g.field: g.value(v) for g, v in zip(self.space, x, strict=True)}

    def env(self, batch: int | None = None) -> gym.Env:
        """This process's training env (built on first use; raises ``ValueError`` for a bad
        robot, scenario, observer or option): the single env, or with ``batch`` a vector env
        of that many rows (:func:`ntsmc_gym.rollout.make_vector_env`)."""

        c = self.config
        key = json.dumps([c.robot, c.scenario, c.observer, c.episode_seconds,
                          sorted(c.env_overrides.items()), batch], default=repr)
        if key not in _ENV_CACHE:
            _release_env()
            if batch is None:
                _ENV_CACHE[key] = make_env(c.robot, c.scenario, c.observer,
                                           episode_seconds=c.episode_seconds,
                                           **c.env_overrides)
            else:
                _ENV_CACHE[key] = make_vector_env(c.robot, c.scenario, c.observer,
                                                  num_envs=batch,
                                                  episode_seconds=c.episode_seconds,
                                                  **c.env_overrides)
        return _ENV_CACHE[key]

    def _cost(self, trace: Any) -> float:
        e = trace.q - trace.q_ref
        if trace.terminated or not bool(np.all(np.isfinite(e))):
            return FAILED_EPISODE_COST
        rough = chattering_normalized(trace.tau, trace.dt, trace.torque_limits)
        return min(rmse(e) + self.config.chattering_weight * rough, FAILED_EPISODE_COST)

    def episode_costs(self, params: Mapping[str, Any]) -> list[float]:
        """``RMSE + λ·chattering/τmax`` (rad) of each training seed with these gains.

        The seeds run as one batch (a vector env of one row per seed, episodes equal to the
        seeds run alone); if the batch fails numerically (a law producing a non-finite
        torque), the seeds are run one by one so that only the failing ones cost
        :data:`FAILED_EPISODE_COST`."""

        seeds = list(self.config.seeds)
        if len(seeds) > 1:
            venv = self.env(len(seeds))
            policy = make_policy(self.config.policy, venv, **params)
            try:
                with np.errstate(all="ignore"):
                    traces = rollout(venv, policy, seeds, policy=self.config.policy)
                return [self._cost(tr) for tr in traces]
            except (FloatingPointError, ValueError):
                pass  # one row's law failed: find which, one seed at a time
        env = self.env()
        out = []
        for seed in seeds:
            policy = make_policy(self.config.policy, env, **params)
            try:
                with np.errstate(all="ignore"):
                    trace = rollout(env, policy, seed, policy=self.config.policy)
            except (FloatingPointError, ValueError):  # the law produced a non-finite torque
                out.append(FAILED_EPISODE_COST)
                continue
            out.append(self._cost(trace))
        return out

    def evaluate(self, params: Mapping[str, Any]) -> float:
        """Mean of :meth:`episode_costs`."""
        return float(np.mean(self.episode_costs(params)))

    def __call__(self, x: np.ndarray) -> float:
        return self.evaluate(self.params(x))


@dataclass
class PolicyTuneResult:
    """Outcome of :func:`tune_policy`.

    Attributes:
        policy: the name. params: the chosen fields. cost: their mean tracking RMSE, rad.
        default_cost: the defaults' cost on the same seeds. source: ``"optimizer"`` or
        ``"defaults"`` (no candidate beat them). optimizer: the search's result.
        config: what was tuned. path: the gains file written, if any.
    """

    policy: str
    params: dict[str, Any]
    cost: float
    default_cost: float
    source: str
    optimizer: OptimizeResult
    config: PolicyTuningConfig
    path: str | None = None


def check_policy_setup(config: PolicyTuningConfig) -> None:
    """Build the training env and the default policy once (``ValueError`` for a bad robot,
    scenario, observer, option, or an observer that gives the policy no velocity)."""

    cost = PolicyTuningCost(config)
    make_policy(config.policy, cost.env(), **default_params(config.policy))


def tune_policy(config: PolicyTuningConfig | None = None, *, workers: int = 1,
                progress: bool = True, out: str | os.PathLike | None = None,
                backend: str = "local", address: str | None = None,
                **fields: Any) -> PolicyTuneResult:
    """Tune ``config.policy``'s gains (module docstring) and optionally write a gains file.

    Args:
        config: what to tune; or pass its fields as keywords (``policy="pd", budget=8``).
        workers: processes evaluating each population (the result is identical for any).
        progress: a tqdm bar with the best cost so far.
        out: the gains JSON to write (atomically; the path is checked before any work).
        backend, address: ``"local"`` processes or ``"ray"`` tasks (:func:`.population_search`).

    Raises:
        ValueError: a bad field, robot, scenario, observer or output path, before any work.
    """
    config = resolve_config(PolicyTuningConfig, config, fields)
    check_workers(workers)
    if out is not None:
        check_output_path(out, kind="file")
    c = config
    try:
        check_policy_setup(c)
        cost = PolicyTuningCost(c)
        defaults = default_params(c.policy)
        default_cost = cost.evaluate(defaults)
        res = population_search(cost, cost.bounds(), budget=c.budget, n_agents=int(c.n_agents),
                                method=c.method, seed=c.optimizer_seed, workers=workers,
                                progress=progress, desc=f"tune-policy {c.policy}",
                                backend=backend, address=address)
    finally:
        _release_env()
    if res.fun <= default_cost:
        params, best, source = cost.params(res.x), float(res.fun), "optimizer"
    else:
        params, best, source = defaults, default_cost, "defaults"
    result = PolicyTuneResult(c.policy, params, best, default_cost, source, res, c)
    if out is not None:
        save_gains(out, {
            "policy": c.policy, "params": params, "cost": best, "seeds": list(c.seeds),
            "scenario": c.scenario, "observer": c.observer, "robot": c.robot,
            "budget": c.budget, "method": c.method, "optimizer_seed": c.optimizer_seed,
            "episode_seconds": c.episode_seconds, "nfev": int(res.nfev),
            "chattering_weight": float(c.chattering_weight),
            "n_agents": int(c.n_agents), "default_cost": default_cost, "source": source,
            "improved": bool(best < default_cost), "history": list(res.history),
            "search_space": {g.field: {"low": g.low, "high": g.high, "log": g.log}
                             for g in cost.space},
            **({"env_overrides": dict(c.env_overrides)} if c.env_overrides else {}),
        })
        result.path = os.fspath(out)
    return result
