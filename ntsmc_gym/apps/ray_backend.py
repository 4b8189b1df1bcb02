"""Independent jobs as Ray tasks: :class:`RayPool`, the ``--backend ray`` of the commands.

:class:`RayPool` keeps the contract of :class:`ntsmc_gym.apps.jobs.JobPool`:
``pool.map(fn, tasks)`` returns ``[fn(t) for t in tasks]`` in task order, so results are
identical to a serial run. Each task is one Ray task carrying only its (small) argument; the
callable is put in Ray's object store once and shared by every task of the batch (a tuning
cost holding recorded episodes is shipped once, not once per candidate).

* **Where.** ``address=None`` starts a local Ray (``num_cpus=workers``, or every CPU), quiet
  (no dashboard, worker output not forwarded) and shuts it down when the pool closes;
  ``"auto"``, ``"HOST:PORT"`` or ``"ray://HOST:10001"`` joins a running cluster (left
  running), shipping this copy of the ``ntsmc_gym`` package to the workers
  (``runtime_env={"py_modules": [...]}``, :func:`cluster_runtime_env`; its dependencies must be
  installed on every node). A Ray already initialized in this process (a test fixture, a
  notebook, a ``ray job submit`` driver with its own runtime environment) is reused as it is.
* **Progress.** ``progress(done, total)`` is fed by completions (``ray.wait``), in any order.
* **Faults.** A task that raises is retried once (``retry_exceptions``; a crashed worker too);
  if it fails again, the outstanding tasks are cancelled and :class:`TaskFailed` names the
  task (:func:`describe_task`: policy, scenario, seed of an episode) and the original error.
* **Ctrl-C.** The outstanding tasks are cancelled (``ray.cancel``: queued ones never start,
  running ones receive ``KeyboardInterrupt``) and :class:`KeyboardInterrupt` is re-raised, so
  the command exits with 130 and writes no output set.

Ray is an optional dependency (``pip install -e .[ray]``): this module imports it only when a
pool starts, and :func:`import_ray` turns its absence into a :class:`UserError` saying so.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Callable, Iterable
from types import ModuleType
from typing import Any, TypeVar

from ntsmc_gym import PACKAGE_DIR
from ntsmc_gym.apps.errors import UserError

__all__ = ["INSTALL_HINT", "SHIP_ENV_VAR", "RayPool", "TaskFailed", "check_address",
           "cluster_runtime_env", "describe_task", "import_ray"]

T = TypeVar("T")
R = TypeVar("R")

INSTALL_HINT = "pip install -e .[ray]"
#: attempts of a task that raises: the first run and one retry
RETRIES = 1
#: seconds between two looks at the completions (also how fast Ctrl-C is noticed)
POLL_S = 0.2
#: seconds granted to cancelled running tasks to finish their KeyboardInterrupt handlers
CANCEL_GRACE_S = 2.0
#: set to ``0`` when the cluster's nodes already have this version of ntsmc-gym installed
SHIP_ENV_VAR = "NTSMC_GYM_RAY_SHIP_PACKAGE"


class TaskFailed(RuntimeError):
    """A task failed on every attempt; ``description`` names it, ``__cause__`` is the error."""

    def __init__(self, description: str, error: BaseException) -> None:
        super().__init__(f"task {description} failed after {RETRIES + 1} attempts: "
                         f"{type(error).__name__}: {error}")
        self.description = description


def import_ray() -> ModuleType:
    """The ``ray`` module; :class:`UserError` with the install command if it is missing."""
    try:
        import ray
    except ImportError:
        raise UserError("--backend ray needs Ray, which is not installed: "
                        f"{INSTALL_HINT}  (or: pip install 'ray[tune]')") from None
    return ray


def check_address(address: object) -> str | None:
    """``None``, ``"auto"``, ``"HOST:PORT"`` or ``"ray://HOST:PORT"``; ``ValueError``
    naming the bad value otherwise."""
    if address is None:
        return None
    text = address if isinstance(address, str) else ""
    if text == "auto":
        return text
    rest = text[len("ray://"):] if text.startswith("ray://") else text
    host, sep, port = rest.rpartition(":")
    if not (sep and host and port.isdigit() and 0 < int(port) < 65536):
        raise ValueError(f"address={address!r}: expected 'auto', 'HOST:PORT' or "
                         "'ray://HOST:PORT' (e.g. ray://head-node:10001)")
    return text


def describe_task(task: object) -> str:
    """A short name of ``task`` for error messages: its ``describe()`` if it has one, else
    its ``policy``/``scenario``/``seed``/``seeds`` fields where present, else its (shortened)
    repr."""
    hook = getattr(task, "describe", None)
    if callable(hook):
        return str(hook())
    fields = [f"{k}={getattr(task, k)!r}" for k in ("policy", "scenario", "seed", "seeds")
              if hasattr(task, k)]
    if fields:
        return "(" + ", ".join(fields) + ")"
    text = repr(task)
    return text if len(text) <= 200 else text[:197] + "..."


def cluster_runtime_env() -> dict[str, Any] | None:
    """The runtime environment used when joining a cluster: the ``ntsmc_gym`` package
    directory as a ``py_modules`` entry (code and assets, a few MB), or ``None`` if the
    environment variable :data:`SHIP_ENV_VAR` is ``0``."""
    if os.environ.get(SHIP_ENV_VAR, "1").strip() == "0":
        return None

    return {"py_modules": [str(PACKAGE_DIR)], "excludes": ["__pycache__", "*.pyc"]}


def _apply(fn: Callable[[Any], Any], task: Any) -> Any:
    """The body of every Ray task (``fn`` arrives resolved from the object store)."""
    return fn(task)


class RayPool:
    """Ray tasks with the :class:`~ntsmc_gym.apps.jobs.JobPool` contract (module docstring).

    Args:
        workers: CPUs of the local Ray this pool starts (``None``: all); ignored when joining
            a cluster or reusing a running Ray, whose resources decide.
        address: ``None`` (start a local Ray), ``"auto"`` or a cluster address.
        task_cpus: CPUs reserved by each task (1; a training with ``n_envs`` > 1 wants more).
    """

    def __init__(self, workers: int | None = None, address: str | None = None,
                 task_cpus: float = 1) -> None:
        if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                    or workers < 1):
            raise ValueError(f"workers must be a positive integer or None, got {workers!r}")
        if not (isinstance(task_cpus, int | float) and task_cpus > 0):
            raise ValueError(f"task_cpus must be a positive number, got {task_cpus!r}")
        self.workers = workers
        self.address = check_address(address)
        self.task_cpus = task_cpus
        self._ray: ModuleType | None = None
        self._started = False
        self._remote: Any = None
        self._fn: Any = None
        self._fn_ref: Any = None

    def __enter__(self) -> RayPool:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()

    def start(self) -> ModuleType:
        """Connect to (or start) Ray once; returns the ``ray`` module."""
        if self._ray is not None:
            return self._ray
        ray = import_ray()
        if not ray.is_initialized():
            kwargs: dict[str, Any] = dict(include_dashboard=False, log_to_driver=False,
                                          logging_level=logging.ERROR)
            if self.address is None:
                # never fewer CPUs than one task reserves (it would wait forever)
                kwargs["num_cpus"] = max(self.workers or os.cpu_count() or 1,
                                         math.ceil(self.task_cpus))
            else:
                kwargs["address"] = self.address
                runtime_env = cluster_runtime_env()
                if runtime_env is not None:
                    kwargs["runtime_env"] = runtime_env
            try:
                ray.init(**kwargs)
            except ConnectionError as exc:
                raise UserError(f"cannot join the Ray cluster at {self.address!r}: {exc}"
                                ) from None
            self._started = True
        self._ray = ray
        self._remote = ray.remote(_apply).options(
            num_cpus=self.task_cpus, max_retries=RETRIES, retry_exceptions=True)
        return ray

    def close(self) -> None:
        """Drop the shared callable; shut Ray down if this pool started it."""
        ray, self._ray = self._ray, None
        self._fn = self._fn_ref = self._remote = None
        if ray is not None and self._started:
            self._started = False
            ray.shutdown()

    def _fn_in_store(self, fn: Callable[[Any], Any]) -> Any:
        if fn is not self._fn:  # one object-store copy per callable (a generation's cost)
            self._fn, self._fn_ref = fn, self.start().put(fn)
        return self._fn_ref

    def map(self, fn: Callable[[T], R], tasks: Iterable[T],
            progress: Callable[[int, int], None] | None = None,
            describe: Callable[[T], str] = describe_task) -> list[R]:
        """``[fn(t) for t in tasks]`` in task order, each ``fn(t)`` a Ray task.

        Raises:
            TaskFailed: a task failed twice (named by ``describe``); the rest are cancelled.
            KeyboardInterrupt: on Ctrl-C, after cancelling the outstanding tasks.
        """
        tasks = list(tasks)
        if not tasks:
            return []
        ray = self.start()
        fn_ref = self._fn_in_store(fn)
        refs = [self._remote.remote(fn_ref, t) for t in tasks]
        index = {ref: i for i, ref in enumerate(refs)}
        results: list[Any] = [None] * len(tasks)
        pending = list(refs)
        try:
            while pending:
                ready, pending = ray.wait(pending, num_returns=len(pending), timeout=POLL_S)
                for ref in ready:
                    i = index[ref]
                    try:
                        results[i] = ray.get(ref)
                    except ray.exceptions.RayError as exc:
                        cause = getattr(exc, "cause", None)
                        error = cause if isinstance(cause, BaseException) else exc
                        raise TaskFailed(describe(tasks[i]), error) from error
                if ready and progress is not None:
                    progress(len(tasks) - len(pending), len(tasks))
        except BaseException as exc:
            self._cancel(ray, pending, grace=isinstance(exc, KeyboardInterrupt))
            raise
        return results

    @staticmethod
    def _cancel(ray: ModuleType, pending: list[Any], grace: bool) -> None:
        """Cancel ``pending``; after Ctrl-C, give running tasks a moment to clean up."""
        for ref in pending:
            try:
                ray.cancel(ref, force=False)
            except Exception:  # noqa: BLE001 - already finished or lost: nothing to cancel
                pass
        if grace and pending:
            try:
                ray.wait(pending, num_returns=len(pending), timeout=CANCEL_GRACE_S)
            except Exception:  # noqa: BLE001 - best effort while interrupted
                pass
