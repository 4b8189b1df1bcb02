"""Validation of the tuners' common inputs (each raises ``ValueError`` naming the value)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ntsmc_gym.apps.limits import MAX_SEED, MAX_SEEDS

__all__ = ["MAX_SEED", "MAX_SEEDS", "check_seconds", "check_seed", "check_seeds",
           "parse_seeds"]


def check_seed(value: Any, name: str = "seed") -> int:
    """An integer >= 0."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0:
        raise ValueError(f"{name}={value!r} must be an integer >= 0")
    return int(value)


def check_seeds(seeds: Any, name: str = "seeds") -> tuple[int, ...]:
    """A non-empty sequence of distinct integers >= 0, as a tuple."""
    if isinstance(seeds, str | bytes) or not hasattr(seeds, "__iter__"):
        raise ValueError(f"{name} must be a sequence of integers >= 0, got {seeds!r}")
    out = tuple(seeds)
    if not out:
        raise ValueError(f"{name} must not be empty")
    for s in out:
        if isinstance(s, bool) or not isinstance(s, int | np.integer) or s < 0:
            raise ValueError(f"{name} must be integers >= 0, got {s!r} in {list(out)}")
    if len(set(out)) != len(out):
        raise ValueError(f"{name} must be distinct, got {list(out)}")
    return tuple(int(s) for s in out)


def check_seconds(value: Any, name: str = "episode_seconds") -> float:
    """A positive finite duration, s."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating) \
            or not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name}={value!r} must be a positive finite number of seconds")
    return float(value)




def parse_seeds(text: str, max_count: int = MAX_SEEDS, max_seed: int = MAX_SEED
                ) -> tuple[int, ...]:
    """``"1000,1001"`` or ``"100-109"`` (inclusive) or a mix -> seeds; ``ValueError`` naming
    the bad item: not an integer in ``0..max_seed``, a reversed range, or more than
    ``max_count`` seeds (checked before a range is expanded). (Command-line syntax; the values,
    distinct among others, are checked by :func:`check_seeds`.)"""
    out: list[int] = []
    bad = (f"expected integers from 0 to {max_seed}, comma-separated, or a range A-B "
           "(inclusive)")
    for item in str(text).replace(" ", ",").split(","):
        if not item:
            continue
        lo, sep, hi = item.partition("-")
        try:
            a, b = (int(lo), int(hi)) if sep else (int(item), int(item))
        except ValueError:
            raise ValueError(f"bad seed {_cut(item)} in {_cut(text)}: {bad}") from None
        if not 0 <= a <= b <= max_seed:
            raise ValueError(f"bad seed {_cut(item)} in {_cut(text)}: {bad}")
        if len(out) + (b - a + 1) > max_count:
            raise ValueError(f"too many seeds in {_cut(text)}: at most {max_count}")
        out.extend(range(a, b + 1))
    if not out:
        raise ValueError(f"no seeds in {_cut(text)}")
    return tuple(out)


def _cut(text: str, limit: int = 60) -> str:
    r = repr(str(text))
    return r if len(r) <= limit else f"{r[:limit - 5]}...{r[-1]}"


def resolve_config(cls: type, config: object, fields: dict) -> object:
    """``config``, or ``cls(**fields)`` when it is ``None``; both at once is a ``ValueError``."""
    if config is None:
        return cls(**fields)
    if fields:
        raise ValueError(f"pass either config or its fields, not both: {sorted(fields)}")
    return config
