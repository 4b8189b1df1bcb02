"""Charged System Search (Kaveh & Talatahari 2010) and the project's modified CSS.

Numpy only. ``minimize(fun, bounds, method="mcss" | "css", ...)`` for a one-call run;
``make_optimizer(...)`` / the classes for the ask/tell form (``x = opt.ask()``,
``opt.tell(costs)``) used to evaluate a population in parallel.
"""

from ._base import OptimizeResult, PopulationOptimizer, validate_bounds
from .css import ChargedSystemSearch
from .mcss import ModifiedChargedSystemSearch
from .minimize import METHODS, make_optimizer, minimize

__all__ = [
    "METHODS",
    "ChargedSystemSearch",
    "ModifiedChargedSystemSearch",
    "OptimizeResult",
    "PopulationOptimizer",
    "make_optimizer",
    "minimize",
    "validate_bounds",
]
