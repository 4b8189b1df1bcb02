"""The RL algorithms: their SB3 classes, networks and hyper-parameters (:data:`HYPERPARAMS`).

Hyper-parameters follow the rl-baselines3-zoo settings (Raffin, "RL Baselines3 Zoo", 2020) for
PyBullet continuous-control tasks, adapted to this task and to a budget of minutes on two
shared cores; docs/baselines.md gives their reasons.
"""

from __future__ import annotations

import math
from typing import Any

from ntsmc_gym.apps.registry import ALGORITHMS
from ntsmc_gym.envs.knobs import number

__all__ = [
    "ALGOS",
    "HYPERPARAMS",
    "LOG_STD_INIT",
    "algo_class",
    "check_hyperparam",
    "check_hyperparams",
    "policy_kwargs",
]

#: the algorithms (the registry's list)
ALGOS = ALGORITHMS

#: Algorithm -> keyword arguments of the SB3 constructor (besides ``policy_kwargs``, see
#: :func:`policy_kwargs`). ``"action_noise_std"`` (TD3) becomes a NormalActionNoise.
#: Steps are *agent* steps (one per ``action_repeat`` control steps). Starting points are the
#: rl-baselines3-zoo settings for the PyBullet continuous-control tasks, adapted to this task
#: and budget (docs/baselines.md gives every change and its reason).
HYPERPARAMS: dict[str, dict[str, Any]] = {
    "ppo": dict(
        learning_rate=3e-4, n_steps=512, batch_size=128, n_epochs=10, gamma=0.99,
        gae_lambda=0.95, clip_range=0.2, ent_coef=0.0, vf_coef=0.5, max_grad_norm=0.5,
        use_sde=False,
    ),
    "sac": dict(
        learning_rate=7.3e-4, buffer_size=200_000, batch_size=256, gamma=0.98, tau=0.02,
        train_freq=8, gradient_steps=8, learning_starts=1_000, ent_coef="auto",
        use_sde=False,
    ),
    "td3": dict(
        learning_rate=1e-3, buffer_size=200_000, batch_size=256, gamma=0.98, tau=0.005,
        train_freq=8, gradient_steps=8, learning_starts=1_000, action_noise_std=0.1,
    ),
}

#: Initial log standard deviation of the stochastic policies (PPO's ``log_std_init``; the
#: bias of SAC's log-std layer): std = e^-2 = 0.135 of the action range.
LOG_STD_INIT = -2.0


def policy_kwargs(algo: str) -> dict[str, Any]:
    """Default network of ``algo`` (imports torch): two hidden layers of 64 ReLU units for
    the actor and the critic (tracking features are low-dimensional and smooth; small nets
    keep SAC/TD3 gradient steps cheap on one thread)."""
    import torch.nn as nn

    if algo == "ppo":
        return dict(log_std_init=LOG_STD_INIT, ortho_init=False, activation_fn=nn.ReLU,
                    net_arch=dict(pi=[64, 64], vf=[64, 64]))
    return dict(net_arch=[64, 64], activation_fn=nn.ReLU)


def algo_class(algo: str) -> type:
    """The SB3 class of ``"ppo"``, ``"sac"`` or ``"td3"``; ``ValueError`` otherwise."""
    from stable_baselines3 import PPO, SAC, TD3

    try:
        return {"ppo": PPO, "sac": SAC, "td3": TD3}[algo]
    except KeyError:
        raise ValueError(f"unknown algo {algo!r}: expected one of {list(ALGOS)}") from None


def _ent_coef(name: str, v: Any) -> Any:
    """SAC's ``ent_coef``: ``"auto"``, ``"auto_<initial value>"`` or a number in [0, 10]."""
    if isinstance(v, str) and (v == "auto" or v.startswith("auto_")):
        tail = v[5:]
        try:
            ok = v == "auto" or (math.isfinite(float(tail)) and 0 < float(tail) <= 10)
        except ValueError:
            ok = False
        if ok:
            return v
    elif not isinstance(v, str):
        try:
            return _number(0.0, 10.0)(name, v)
        except ValueError:
            pass
    raise ValueError(f"{name} must be 'auto', 'auto_<number in (0, 10]>' or a number from 0 "
                     f"to 10, got {v!r}")


def _flag(name: str, v: Any) -> bool:
    if isinstance(v, bool):
        return v
    raise ValueError(f"{name} must be true or false, got {v!r}")


def _layers(name: str, v: Any) -> Any:
    """``net_arch``: a list of 1 to 8 layer sizes from 1 to 4096, or a dict of such lists
    (keys ``pi``, ``vf``, ``qf``)."""
    def sizes(x: Any) -> bool:
        return (isinstance(x, list) and 1 <= len(x) <= 8
                and all(isinstance(k, int) and not isinstance(k, bool) and 1 <= k <= 4096
                        for k in x))

    if sizes(v) or (isinstance(v, dict) and v and set(v) <= {"pi", "vf", "qf"}
                    and all(sizes(x) for x in v.values())):
        return v
    raise ValueError(f"{name} must be a list of 1 to 8 layer sizes from 1 to 4096, or an "
                     f"object of such lists (keys pi, vf, qf), got {v!r}")


def _number(lo: float, hi: float, **kw: Any) -> Any:
    return number(lo, hi, **kw)


def _policy_kwargs(algo: str) -> Any:
    allowed: dict[str, Any] = {"net_arch": _layers}
    if algo in ("ppo", "sac"):
        allowed["log_std_init"] = _number(-20.0, 2.0)
    if algo == "ppo":
        allowed["ortho_init"] = _flag
    else:
        allowed["n_critics"] = _number(1, 10, integer=True)

    def check(name: str, v: Any) -> dict[str, Any]:
        if not isinstance(v, dict):
            raise ValueError(f"{name} must be an object with keys among {sorted(allowed)}, "
                             f"got {v!r}")
        unknown = sorted(set(v) - set(allowed))
        if unknown:
            raise ValueError(f"{name}: unknown key(s) {unknown}; valid: {sorted(allowed)}")
        return {k: allowed[k](f"{name}[{k!r}]", x) for k, x in v.items()}

    return check


def _hyperparam_checks(algo: str) -> dict[str, Any]:
    """Name -> check ``(name, value) -> value`` of every hyper-parameter of ``algo`` (the
    ranges keep a run's memory and time sane: a replay buffer of 2e6 steps is about 1 GB)."""
    n = _number
    common = {
        "learning_rate": n(0.0, 1.0, lo_open=True), "gamma": n(0.0, 1.0, lo_open=True,
                                                                hi_open=True),
        "batch_size": n(2, 100_000, integer=True), "policy_kwargs": _policy_kwargs(algo),
    }
    if algo == "ppo":
        return {**common, "n_steps": n(1, 100_000, integer=True),
                "n_epochs": n(1, 1000, integer=True), "gae_lambda": n(0.0, 1.0),
                "clip_range": n(0.0, 1.0, lo_open=True), "ent_coef": n(0.0, 10.0),
                "vf_coef": n(0.0, 10.0), "max_grad_norm": n(0.0, 1e6, lo_open=True),
                "use_sde": _flag}
    off_policy = {**common, "buffer_size": n(1, 2_000_000, integer=True),
                  "tau": n(0.0, 1.0, lo_open=True), "train_freq": n(1, 1_000_000, integer=True),
                  "gradient_steps": n(1, 10_000, integer=True),
                  "learning_starts": n(0, 10**9, integer=True)}
    if algo == "sac":
        return {**off_policy, "ent_coef": _ent_coef, "use_sde": _flag}
    return {**off_policy, "action_noise_std": n(0.0, 10.0)}


def check_hyperparam(algo: str, name: str, value: Any) -> Any:
    """``value`` of hyper-parameter ``name`` of ``algo``, checked; ``ValueError`` naming it
    (an unknown name lists the valid ones)."""
    checks = _hyperparam_checks(algo)
    if name not in checks:
        raise ValueError(f"unknown {algo} hyper-parameter {name!r}; valid: {sorted(checks)}")
    return checks[name](name, value)


def check_hyperparams(algo: str, hyperparams: Any) -> dict[str, Any]:
    """Every override of ``hyperparams`` checked (:func:`check_hyperparam`)."""
    if not isinstance(hyperparams, dict):
        raise ValueError(f"hyperparams must be a dict, got {type(hyperparams).__name__}")
    return {k: check_hyperparam(algo, k, v) for k, v in hyperparams.items()}
