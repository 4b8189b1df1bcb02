"""Standard test functions (minimum 0), vectorised: ``f(x)`` with x (d,) -> float or (n, d) -> (n,).

Definitions and the usual search domains as in the optimisation literature (e.g. Jamil & Yang
2013, "A literature survey of benchmark functions for global optimisation problems").
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

__all__ = ["TEST_FUNCTIONS", "ackley", "griewank", "rastrigin", "rosenbrock", "sphere"]


def sphere(x: np.ndarray) -> np.ndarray | float:
    """sum x_k^2; minimum 0 at 0."""
    x = np.asarray(x, dtype=float)
    return np.sum(x**2, axis=-1)


def rosenbrock(x: np.ndarray) -> np.ndarray | float:
    """sum 100 (x_{k+1} - x_k^2)^2 + (1 - x_k)^2; minimum 0 at (1, ..., 1)."""
    x = np.asarray(x, dtype=float)
    a, b = x[..., :-1], x[..., 1:]
    return np.sum(100.0 * (b - a**2) ** 2 + (1.0 - a) ** 2, axis=-1)


def rastrigin(x: np.ndarray) -> np.ndarray | float:
    """10 d + sum x_k^2 - 10 cos(2 pi x_k); minimum 0 at 0."""
    x = np.asarray(x, dtype=float)
    return 10.0 * x.shape[-1] + np.sum(x**2 - 10.0 * np.cos(2.0 * np.pi * x), axis=-1)


def ackley(x: np.ndarray) -> np.ndarray | float:
    """-20 exp(-0.2 sqrt(mean x^2)) - exp(mean cos 2 pi x) + 20 + e; minimum 0 at 0."""
    x = np.asarray(x, dtype=float)
    r = np.sqrt(np.mean(x**2, axis=-1))
    c = np.mean(np.cos(2.0 * np.pi * x), axis=-1)
    return -20.0 * np.exp(-0.2 * r) - np.exp(c) + 20.0 + np.e


def griewank(x: np.ndarray) -> np.ndarray | float:
    """1 + sum x^2 / 4000 - prod cos(x_k / sqrt(k)); minimum 0 at 0."""
    x = np.asarray(x, dtype=float)
    k = np.sqrt(np.arange(1, x.shape[-1] + 1))
    return 1.0 + np.sum(x**2, axis=-1) / 4000.0 - np.prod(np.cos(x / k), axis=-1)


#: name -> (function, symmetric half-width of the search box per coordinate)
TEST_FUNCTIONS: dict[str, tuple[Callable[[np.ndarray], np.ndarray | float], float]] = {
    "sphere": (sphere, 5.12),
    "rosenbrock": (rosenbrock, 5.0),
    "rastrigin": (rastrigin, 5.12),
    "ackley": (ackley, 32.768),
    "griewank": (griewank, 600.0),
}
