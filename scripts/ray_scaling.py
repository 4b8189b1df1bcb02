"""Measure, in one run, what docs/scaling.md quotes: 1 vs 2 workers, local processes and Ray.

    python scripts/ray_scaling.py                     # about a minute on an idle 2-core box
    python scripts/ray_scaling.py --episodes 8 --seconds 1.0 --noop 1000

Printed lines (one run, the same machine, the same tasks):

* ``episode``: the serial time of one evaluation episode (``pd`` on ``full``), in this process;
* ``local w=1`` / ``local w=2``: wall time of ``--episodes`` episodes through
  :class:`ntsmc_gym.apps.jobs.JobPool` with 1 and 2 processes (the pool warmed up first, so
  process start-up and imports are not counted), and their ratio;
* ``ray w=1`` / ``ray w=2``: the same through :class:`ntsmc_gym.apps.ray_backend.RayPool` on
  one local Ray of 2 CPUs; ``w=1`` reserves both CPUs per task (one task at a time);
* ``ray no-op``: ``--noop`` empty tasks through ``RayPool.map``: Ray's per-task overhead as
  seen by the driver (submission, scheduling, result collection), in µs per task.

Nothing is written; the numbers depend on what else the machine runs (load printed first).
"""

from __future__ import annotations

import argparse
import logging
import os
import time

from ntsmc_gym.apps.evaluation.episodes import EpisodeTask, EvalSettings, run_task
from ntsmc_gym.apps.jobs import JobPool
from ntsmc_gym.apps.ray_backend import RayPool


def _noop(x: int) -> int:
    return x


def _timed(pool, tasks) -> float:
    t0 = time.perf_counter()
    pool.map(run_task, tasks)
    return time.perf_counter() - t0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=8)
    p.add_argument("--seconds", type=float, default=1.0, help="episode length, s")
    p.add_argument("--noop", type=int, default=1000, help="no-op tasks for the overhead")
    args = p.parse_args()
    settings = EvalSettings(episode_seconds=args.seconds)
    tasks = [EpisodeTask("pd", "full", s, settings) for s in range(args.episodes)]
    warm = [EpisodeTask("pd", "full", 99, EvalSettings(episode_seconds=0.1))] * 2
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs; "
          f"{args.episodes} episodes of {args.seconds:g} s (pd, full)")
    run_task(warm[0])
    t0 = time.perf_counter()
    run_task(tasks[0])
    print(f"episode      {time.perf_counter() - t0:8.3f} s  (serial, one episode)")
    local = {}
    for w in (1, 2):
        with JobPool(w) as pool:
            pool.map(run_task, warm)
            local[w] = _timed(pool, tasks)
        print(f"local w={w}    {local[w]:8.3f} s  ({local[w] / args.episodes:.3f} s/episode)")
    print(f"local speed-up w=2 / w=1: {local[1] / local[2]:.2f}x")

    import ray

    t0 = time.perf_counter()
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             logging_level=logging.ERROR)
    print(f"ray.init     {time.perf_counter() - t0:8.3f} s  (local Ray, 2 CPUs)")
    try:
        remote = {}
        for w, cpus in ((1, 2), (2, 1)):
            with RayPool(task_cpus=cpus) as pool:
                pool.map(run_task, warm)
                remote[w] = _timed(pool, tasks)
            print(f"ray w={w}      {remote[w]:8.3f} s  ({remote[w] / args.episodes:.3f} "
                  "s/episode)")
        print(f"ray speed-up w=2 / w=1: {remote[1] / remote[2]:.2f}x; ray w=2 vs local w=2: "
              f"{local[2] / remote[2]:.2f}x")
        with RayPool() as pool:
            pool.map(_noop, range(100))
            t0 = time.perf_counter()
            pool.map(_noop, range(args.noop))
            dt = time.perf_counter() - t0
        print(f"ray no-op    {dt:8.3f} s  for {args.noop} tasks: "
              f"{1e6 * dt / args.noop:.0f} µs per task (driver side, 2 CPUs)")
    finally:
        ray.shutdown()


if __name__ == "__main__":
    main()
