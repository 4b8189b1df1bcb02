"""Validation of the tuners' common inputs (each raises ``ValueError`` naming the value)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["check_seconds", "check_seed", "check_seeds", "parse_seeds"]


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


def parse_seeds(text: str) -> tuple[int, ...]:
    """``"1000,1001"`` or ``"100-109"`` (inclusive) or a mix -> seeds; ``ValueError`` naming
    the bad item. (Command-line syntax; the values are checked by :func:`check_seeds`.)"""
    out: list[int] = []
    for item in str(text).replace(" ", ",").split(","):
        if not item:
            continue
        lo, sep, hi = item.partition("-")
        try:
            if sep:
                a, b = int(lo), int(hi)
                if b < a:
                    raise ValueError
                out.extend(range(a, b + 1))
            else:
                out.append(int(item))
        except ValueError:
            raise ValueError(f"bad seed {item!r} in {text!r}: expected integers >= 0, "
                             "comma-separated, or a range A-B") from None
    if not out:
        raise ValueError(f"no seeds in {text!r}")
    return tuple(out)


def resolve_config(cls: type, config: object, fields: dict) -> object:
    """``config``, or ``cls(**fields)`` when it is ``None``; both at once is a ``ValueError``."""
    if config is None:
        return cls(**fields)
    if fields:
        raise ValueError(f"pass either config or its fields, not both: {sorted(fields)}")
    return config
