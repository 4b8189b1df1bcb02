"""Benchmarks behind ``ntsmc-gym bench NAME [options]`` (``ntsmc-gym bench`` lists them).

Each benchmark measures its figure and a baseline in the same run (interleaved where timing
is involved, so machine load hits both alike) and prints both and their ratio, ending with a
``ratio: ...`` line (:func:`.report.summary`); ``--json`` prints the full results as JSON
instead. They are not tests: the machines here are shared and noisy.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence

__all__ = ["BENCHMARKS", "listing", "run"]

#: name -> what it measures (module ``ntsmc_gym.apps.bench.<name>``, function ``main(argv)``)
BENCHMARKS = {
    "env": "the env's step (full scenario) against raw PyBullet stepping of the same robot",
    "ukf": "this UKF against filterpy 2.0.0 on the 12-state arm model",
    "optim": "MCSS against CSS, CMA-ES, DE and random search at equal budgets "
             "(--suite classic | bbob | ukf | tasks)",
    "policies": "predict() time per controller against one RNEA call; tracking table",
    "loop": "env + adaptive UKF + NN-NTSMC closed loop against its irreducible parts",
}


def listing() -> str:
    """The list printed by ``ntsmc-gym bench``."""
    lines = ["usage: ntsmc-gym bench NAME [options]   (ntsmc-gym bench NAME --help)", "",
             "benchmarks:"]
    lines += [f"  {name:<9} {what}" for name, what in BENCHMARKS.items()]
    return "\n".join(lines)


def run(name: str, argv: Sequence[str] = ()) -> int:
    """Run benchmark ``name`` with its own arguments; returns its exit code.

    Raises:
        ValueError: unknown benchmark name.
    """
    if name not in BENCHMARKS:
        raise ValueError(f"unknown benchmark {name!r}: expected one of {list(BENCHMARKS)}")
    module = importlib.import_module(f"{__name__}.{name}")
    return int(module.main(list(argv)) or 0)
