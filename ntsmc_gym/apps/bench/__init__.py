"""Benchmarks: ``ntsmc-gym bench NAME`` / ``python -m ntsmc_gym.apps.bench NAME``.

Each benchmark measures the thing and a baseline in the same run and prints figures and their
ratio (JSON or Markdown). They are not tests: machines here are shared and noisy.
"""

from __future__ import annotations

import importlib
import sys

BENCHMARKS = {
    "env": "raw PyBullet stepping vs the env's step (full scenario)",
    "ukf": "this UKF vs filterpy 2.0.0 on the 12-state arm model",
    "optim": "MCSS vs CSS vs differential evolution vs random search",
    "policies": "predict() time per controller as a fraction of the control period",
}


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark named by ``argv[0]`` with the remaining arguments."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print("usage: ntsmc-gym bench NAME [options]\n\nbenchmarks:")
        for name, what in BENCHMARKS.items():
            print(f"  {name:<9} {what}")
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in BENCHMARKS:
        print(f"unknown benchmark {name!r}; choose from {', '.join(BENCHMARKS)}", file=sys.stderr)
        return 2
    module = importlib.import_module(f"ntsmc_gym.apps.bench.{name}")
    return int(module.main(rest) or 0)
