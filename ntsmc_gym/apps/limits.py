"""Limits of the applications, some machine-dependent (standard library only, cheap to import).

``--workers`` is bounded by processes per CPU core; ``--n-envs`` (rows of one vector env in
the trainer's process) by memory.
"""

from __future__ import annotations

import os

__all__ = ["DEFAULT_BATCH", "MAX_BATCH_SECONDS", "MAX_SEED", "MAX_SEEDS",
           "MAX_TRAINING_ROWS", "cpu_cores", "max_n_envs", "max_workers"]

#: the largest seed of the command line (NumPy's legacy seeding, which SB3 uses, takes 32
#: bits; room is left for per-env and per-episode offsets), and the most seeds in one list
#: (also the most episodes per policy and scenario: every episode's metrics are kept)
MAX_SEED = 2**31 - 1
MAX_SEEDS = 1000

#: episodes stepped in lockstep per process by default (``--batch``; docs/batching.md)
DEFAULT_BATCH = 16
#: a batch holds at most this much simulated time (rows x episode length, s): each row's
#: trace is kept in memory (about 0.6 kB per control step at 500 Hz: 2400 s ~ 0.7 GB)
MAX_BATCH_SECONDS = 2400.0

#: processes per CPU core (``--workers``, ``--n-envs``): more only queue for the cores and
#: multiply the memory (each process holds its own simulator and models)
PER_CORE = 4


def cpu_cores() -> int:
    """CPU cores this process may run on (its affinity mask where the OS has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def max_workers() -> tuple[int, str]:
    """The most worker processes (``PER_CORE`` per core, at least 4) and why."""
    cores = cpu_cores()
    return max(4, PER_CORE * cores), f"{PER_CORE} per CPU core, {cores} cores"


#: rows of the training vector env (``train --n-envs``): one process holds them all, no file
#: descriptors each, about 30 MB of memory each (measured: 64 rows took 1.85 GB)
MAX_TRAINING_ROWS = 64


def max_n_envs() -> tuple[int, str]:
    """The most training environments and why: they are rows of one vector env in the
    trainer's process (``AgentVecEnv``), so memory, not cores or open files, bounds them."""
    return MAX_TRAINING_ROWS, "rows of one vector env in this process, about 30 MB each"
