"""Seed sweeps of the SB3 baselines: ``ntsmc-gym train --seeds 0,1,2`` (:func:`train_seeds`).

One training per seed, each the ordinary :func:`~ntsmc_gym.apps.training.train.train` of a
copy of the configuration with that ``seed`` and the output directory ``<out>/seed_<seed>``.
The runs are independent jobs (:func:`ntsmc_gym.apps.jobs.make_pool`): one after another in
this process with ``backend="local"``, or one Ray task each (``n_envs`` CPUs per task) with
``backend="ray"``, on a local Ray or a cluster. On a cluster ``out`` must be on a filesystem
every node shares (docs/scaling.md).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

from ntsmc_gym.apps.jobs import make_pool

from .config import TrainConfig
from .train import TrainResult, check_inputs, train

__all__ = ["seed_configs", "train_seeds"]


def seed_configs(cfg: TrainConfig, seeds: Sequence[int]) -> list[TrainConfig]:
    """One configuration per seed, ``out`` = ``<cfg.out>/seed_<seed>`` (absolute, so a Ray
    worker writes where this process would). ``ValueError`` naming a bad or repeated seed,
    or ``resume`` (a sweep starts fresh runs)."""
    seeds = list(seeds)
    if not seeds:
        raise ValueError("seeds must name at least one seed")
    for s in seeds:
        if isinstance(s, bool) or not isinstance(s, int) or s < 0:
            raise ValueError(f"seed must be an integer >= 0, got {s!r}")
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"repeated seeds in {seeds}")
    if cfg.resume is not None:
        raise ValueError(f"resume={cfg.resume!r} cannot be combined with several seeds: "
                         "resume each run on its own")
    root = Path(cfg.out).expanduser().absolute()
    return [dataclasses.replace(cfg, seed=s, out=str(root / f"seed_{s}")) for s in seeds]


def _train_one(cfg: TrainConfig) -> TrainResult:
    """One job of the sweep (module level, so that it pickles)."""
    return train(cfg, check=False)


def train_seeds(cfg: TrainConfig, seeds: Sequence[int], *, backend: str = "local",
                address: str | None = None, check: bool = True) -> list[TrainResult]:
    """Train ``cfg`` once per seed (module docstring); results in seed order.

    Args:
        cfg: the run shared by every seed (its ``seed`` and ``out`` are replaced).
        seeds: distinct seeds >= 0.
        backend, address: where the runs go (:func:`~ntsmc_gym.apps.jobs.make_pool`).
        check: run :func:`~ntsmc_gym.apps.training.train.check_inputs` on every run first.

    Raises:
        ValueError: a bad seed or configuration, or a non-empty output directory, before any
            training.
    """

    configs = seed_configs(cfg, seeds)
    if check:
        for c in configs:
            check_inputs(c)
    ray = backend == "ray"  # a local Ray of every CPU; each run reserves n_envs of them
    with make_pool(None if ray else 1, backend, address,
                   **({"task_cpus": cfg.n_envs} if ray else {})) as pool:
        return pool.map(_train_one, configs)
