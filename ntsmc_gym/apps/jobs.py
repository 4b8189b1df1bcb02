"""Run independent jobs serially or in local processes, in order, and stop promptly on Ctrl-C.

Every job is a picklable callable applied to a picklable task; results come back in task
order, so they never depend on the number of workers. Workers ignore SIGINT: a Ctrl-C reaches
only this process, which terminates the pool (no worker is left waiting on a queue lock) and
re-raises :class:`KeyboardInterrupt` within about a second.

:func:`make_pool` picks the engine: ``backend="local"`` (this module's processes) or
``backend="ray"`` (:class:`ntsmc_gym.apps.ray_backend.RayPool`, the same ``map`` contract on a
local Ray or a cluster at ``address``).

>>> run_jobs(abs, [-1, 2, -3], workers=1)
[1, 2, 3]
"""

from __future__ import annotations

import multiprocessing
import os
import signal
from collections.abc import Callable, Iterable
from typing import Any, TypeVar

from .ray_backend import RayPool, check_address
from .signals import children_ignore_sigint, unblock_sigint

__all__ = ["BACKENDS", "JobPool", "check_backend", "check_workers", "make_pool", "run_jobs"]

#: the engines of :func:`make_pool`
BACKENDS = ("local", "ray")

T = TypeVar("T")
R = TypeVar("R")


def check_workers(workers: Any) -> int:
    """``workers`` as a positive int; ``ValueError`` naming the bad value otherwise."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    return workers


def _init_worker() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # started ignored (children_ignore_sigint)
    unblock_sigint()
    # one thread per worker process, set before torch or BLAS are imported (importing torch
    # here would cost seconds per worker)
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = "1"


class JobPool:
    """A reusable set of worker processes (``workers`` = 1: none, jobs run here).

    Use it as a context manager when many small batches follow each other (an optimizer's
    populations), so the workers start once:

    >>> with JobPool(1) as pool:
    ...     pool.map(abs, [-2, 3])
    [2, 3]
    """

    def __init__(self, workers: int = 1) -> None:
        self.workers = check_workers(workers)
        self._pool = None

    def __enter__(self) -> JobPool:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(terminate=exc_type is not None)

    def close(self, terminate: bool = False) -> None:
        """Stop the workers (``terminate``: at once, abandoning running jobs)."""
        pool, self._pool = self._pool, None
        if pool is None:
            return
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C waits
        try:
            if terminate:
                pool.terminate()
            else:
                pool.close()
            pool.join()
        finally:
            signal.signal(signal.SIGINT, previous)

    def map(self, fn: Callable[[T], R], tasks: Iterable[T],
            progress: Callable[[int, int], None] | None = None) -> list[R]:
        """``[fn(t) for t in tasks]`` in task order; see :func:`run_jobs`."""
        tasks = list(tasks)
        total = len(tasks)
        results: list[R] = []
        if self.workers == 1 or (total <= 1 and self._pool is None):
            for task in tasks:
                results.append(fn(task))
                if progress is not None:
                    progress(len(results), total)
            return results
        if self._pool is None:
            ctx = multiprocessing.get_context("spawn")
            with children_ignore_sigint():  # no traceback from a worker's start-up
                self._pool = ctx.Pool(self.workers, initializer=_init_worker)
        try:
            for res in self._pool.imap(fn, tasks, chunksize=1):
                results.append(res)
                if progress is not None:
                    progress(len(results), total)
        except BaseException:
            self.close(terminate=True)
            raise
        return results


def check_backend(backend: object, address: object = None) -> tuple[str, str | None]:
    """``(backend, address)`` validated: ``backend`` in :data:`BACKENDS`; an ``address`` only
    with ``"ray"`` (:func:`~ntsmc_gym.apps.ray_backend.check_address`). ``ValueError``
    naming the bad value otherwise."""
    if backend not in BACKENDS:
        raise ValueError(f"backend={backend!r}: expected one of {list(BACKENDS)}")
    if address is not None and backend != "ray":
        raise ValueError(f"address={address!r} needs backend 'ray' (got {backend!r})")

    return str(backend), check_address(address)


def make_pool(workers: int | None = 1, backend: str = "local", address: str | None = None,
              **ray_options: Any) -> Any:
    """A pool with ``map(fn, tasks, progress)``: :class:`JobPool` (``workers`` processes,
    ``None`` = 1) or :class:`~ntsmc_gym.apps.ray_backend.RayPool` (``workers``: CPUs of a
    local Ray, ``None`` = all; ``ray_options`` such as ``task_cpus``)."""
    backend, address = check_backend(backend, address)
    if backend == "ray":
        return RayPool(None if workers is None else check_workers(workers), address,
                       **ray_options)
    return JobPool(1 if workers is None else workers)


def run_jobs(fn: Callable[[T], R], tasks: Iterable[T], workers: int | None = 1,
             progress: Callable[[int, int], None] | None = None, *, backend: str = "local",
             address: str | None = None) -> list[R]:
    """``[fn(t) for t in tasks]``, with ``workers`` spawned processes when > 1 (or as Ray
    tasks with ``backend="ray"``, :func:`make_pool`).

    Args:
        fn: a module-level function (picklable).
        tasks: picklable arguments, one job each.
        workers: processes; 1 runs in this process.
        progress: called as ``progress(done, total)`` after each completed job.
        backend, address: the engine (:func:`make_pool`); ``"local"`` by default.

    Raises:
        KeyboardInterrupt: on Ctrl-C, after the workers were terminated.
        Exception: the first job's exception, after the workers were terminated.
    """
    tasks = list(tasks)
    if backend != "local":
        with make_pool(workers, backend, address) as pool:
            return pool.map(fn, tasks, progress)
    workers = 1 if workers is None else check_workers(workers)
    with JobPool(min(workers, max(1, len(tasks)))) as pool:
        return pool.map(fn, tasks, progress)
