"""Limits of the applications, some machine-dependent (standard library only, cheap to import).

``--workers`` and ``--n-envs`` are bounded by what this machine can hold: processes per CPU
core, and open files (``RLIMIT_NOFILE``) for the pipes of the training environments.
"""

from __future__ import annotations

import os

__all__ = ["DEFAULT_BATCH", "FILES_PER_ENV", "MAX_BATCH_SECONDS", "MAX_SEED", "MAX_SEEDS",
           "cpu_cores", "max_n_envs", "max_workers"]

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

#: open files one ``SubprocVecEnv`` worker costs its parent (its pipe, the process sentinel
#: and spawn's own pipes while it starts), with room to spare
FILES_PER_ENV = 8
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


def open_file_limit() -> int | None:
    """The soft ``RLIMIT_NOFILE`` of this process (``None``: unlimited or unknown)."""
    try:
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_NOFILE)
    except (ImportError, OSError, ValueError):  # pragma: no cover - not POSIX
        return None
    return None if soft < 0 or soft == resource.RLIM_INFINITY else int(soft)


def max_n_envs() -> tuple[int, str]:
    """The most parallel training environments and why: ``PER_CORE`` per CPU core, and what
    the open-file limit leaves (``FILES_PER_ENV`` each) after 64 files for the rest."""
    by_cores, why = max_workers()
    soft = open_file_limit()
    if soft is None:
        return by_cores, why
    by_files = max(1, (soft - 64) // FILES_PER_ENV)
    return min(by_cores, by_files), f"{why}; the open-file limit (ulimit -n) {soft} allows " \
                                     f"{by_files}"
