"""Run independent jobs serially or in local processes, in order, and stop promptly on Ctrl-C.

Every job is a picklable callable applied to a picklable task; results come back in task
order, so they never depend on the number of workers. Workers ignore SIGINT: a Ctrl-C reaches
only this process, which terminates the pool (no worker is left waiting on a queue lock) and
re-raises :class:`KeyboardInterrupt` within about a second.

>>> run_jobs(abs, [-1, 2, -3], workers=1)
[1, 2, 3]
"""

from __future__ import annotations

import multiprocessing
import signal
from collections.abc import Callable, Iterable
from typing import Any, TypeVar

__all__ = ["check_workers", "run_jobs"]

T = TypeVar("T")
R = TypeVar("R")


def check_workers(workers: Any) -> int:
    """``workers`` as a positive int; ``ValueError`` naming the bad value otherwise."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    return workers


def _init_worker() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover
        pass


def run_jobs(fn: Callable[[T], R], tasks: Iterable[T], workers: int = 1,
             progress: Callable[[int, int], None] | None = None) -> list[R]:
    """``[fn(t) for t in tasks]``, with ``workers`` spawned processes when > 1.

    Args:
        fn: a module-level function (picklable).
        tasks: picklable arguments, one job each.
        workers: processes; 1 runs in this process.
        progress: called as ``progress(done, total)`` after each completed job.

    Raises:
        KeyboardInterrupt: on Ctrl-C, after the workers were terminated.
        Exception: the first job's exception, after the workers were terminated.
    """
    check_workers(workers)
    tasks = list(tasks)
    total = len(tasks)
    results: list[R] = []
    if workers == 1 or total <= 1:
        for task in tasks:
            results.append(fn(task))
            if progress is not None:
                progress(len(results), total)
        return results
    ctx = multiprocessing.get_context("spawn")
    pool = ctx.Pool(min(workers, total), initializer=_init_worker)
    try:
        for res in pool.imap(fn, tasks, chunksize=1):
            results.append(res)
            if progress is not None:
                progress(len(results), total)
    except BaseException:
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C waits
        try:
            pool.terminate()
            pool.join()
        finally:
            signal.signal(signal.SIGINT, previous)
        raise
    pool.close()
    pool.join()
    return results
