"""Declared configuration fields ("knobs"): default, unit, description and check in one place.

A knob is a dataclass field made by :func:`knob`; its metadata carries the unit, a one-line
description and a *check* ``(name, value) -> normalized value`` that raises ``ValueError``
naming the field and the bad value. :func:`check_fields` runs every check of a dataclass
instance (sections call it from ``__post_init__``), so a config is validated once, when built,
and the environment's ``step`` never re-checks anything.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import os
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

Check = Callable[[str, Any], Any]

__all__ = ["Check", "check_fields", "choice", "documented", "flag", "fmt", "knob", "knob_rows",
           "number", "path_or_name", "per_joint", "span", "vector"]


def knob(default: Any, unit: str, doc: str, check: Check) -> Any:
    """A dataclass field with its unit (``"-"`` if none), description and check."""
    return dataclasses.field(default=default, metadata={"unit": unit, "doc": doc, "check": check})


def check_fields(obj: Any) -> None:
    """Run (and store the normalized result of) the check of every knob of ``obj``."""
    for f in dataclasses.fields(obj):
        chk = f.metadata.get("check")
        if chk is not None:
            object.__setattr__(obj, f.name, chk(f.name, getattr(obj, f.name)))


def knob_rows(cls: type) -> list[tuple[str, str, Any, str]]:
    """``(name, unit, default, doc)`` of every knob of the dataclass ``cls``."""
    return [(f.name, f.metadata["unit"], f.default, f.metadata["doc"])
            for f in dataclasses.fields(cls) if "unit" in f.metadata]


# ---------------------------------------------------------------------------------- checks
def _scalar(v: Any) -> Any:
    """A 0-d NumPy array as its element; anything else unchanged."""
    return v.item() if isinstance(v, np.ndarray) and v.ndim == 0 else v


def _is_real(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool | np.bool_)


def _finite_real(v: Any) -> bool:
    try:
        return _is_real(v) and math.isfinite(float(v))
    except OverflowError:
        return False


def _bounds(lo: float | None, hi: float | None, lo_open: bool, hi_open: bool = False) -> str:
    parts = []
    if lo is not None:
        parts.append(f"{'>' if lo_open else '>='} {lo:g}")
    if hi is not None:
        parts.append(f"{'<' if hi_open else '<='} {hi:g}")
    return " and ".join(parts)


def number(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
           hi_open: bool = False, integer: bool = False, zero_ok: bool = False) -> Check:
    """A finite real (an ``int`` if ``integer``) in ``[lo, hi]`` (ends excluded if
    ``lo_open`` / ``hi_open``); ``zero_ok`` also admits exactly 0 (a switch-off value)."""
    need = " ".join(filter(None, ["an integer" if integer else "a finite number",
                                  _bounds(lo, hi, lo_open, hi_open),
                                  "(or 0)" if zero_ok else ""]))

    def check(name: str, v: Any) -> float | int:
        v = _scalar(v)
        if _is_real(v) and (not integer or isinstance(v, numbers.Integral)):
            try:
                x = int(v) if integer else float(v)
                finite = math.isfinite(float(x))
            except OverflowError:  # an int beyond float range
                finite = False
            inside = finite and ((lo is None or (x > lo if lo_open else x >= lo))
                                 and (hi is None or (x < hi if hi_open else x <= hi)))
            if inside or (finite and zero_ok and x == 0):
                return x
        raise ValueError(f"{name} must be {need}, got {v!r}")

    return check


def span(lo: float = 0.0, hi: float | None = None, *, lo_open: bool = False) -> Check:
    """A range ``(a, b)`` with ``lo <= a <= b <= hi``; a scalar ``x`` means ``(x, x)``."""
    each = number(lo, hi, lo_open=lo_open)
    need = (f"a range (a, b) of finite numbers {_bounds(lo, hi, lo_open)} with a <= b, or a "
            "single such number")

    def check(name: str, v: Any) -> tuple[float, float]:
        v = _scalar(v)
        if _is_real(v):
            x = each(name, v)
            return (x, x)
        if isinstance(v, str | bytes) or not isinstance(v, Sequence | np.ndarray) or len(v) != 2:
            raise ValueError(f"{name} must be {need}, got {v!r}")
        try:
            a, b = each(name, v[0]), each(name, v[1])
        except ValueError:
            raise ValueError(f"{name} must be {need}, got {v!r}") from None
        if a > b:
            raise ValueError(f"{name} must be {need} (a reversed range is ambiguous), got {v!r}")
        return (a, b)

    return check


def vector(length: int) -> Check:
    """Exactly ``length`` finite numbers, stored as a tuple of floats."""

    def check(name: str, v: Any) -> tuple[float, ...]:
        v = _scalar(v)
        if (not isinstance(v, str | bytes) and isinstance(v, Sequence | np.ndarray)
                and len(v) == length and all(_finite_real(x) for x in v)):
            return tuple(float(x) for x in v)
        raise ValueError(f"{name} must be {length} finite numbers, got {v!r}")

    return check


def per_joint(name: str, v: Any) -> float | tuple[float, ...]:
    """One finite number for every joint, or a non-empty sequence of them (one per joint; the
    length is checked against the robot by the environment)."""
    v = _scalar(v)
    if _finite_real(v):
        return float(v)
    if (not isinstance(v, str | bytes) and isinstance(v, Sequence | np.ndarray) and len(v) > 0
            and all(_finite_real(x) for x in v)):
        return tuple(float(x) for x in v)
    raise ValueError(f"{name} must be a finite number or one finite number per joint, got {v!r}")


def flag(*, none_ok: bool = False) -> Check:
    """A ``bool`` (numbers are refused: ``1`` is not a switch); ``None`` if ``none_ok``."""

    def check(name: str, v: Any) -> bool | None:
        if v is None and none_ok:
            return None
        if isinstance(v, bool | np.bool_):
            return bool(v)
        raise ValueError(f"{name} must be True or False{' or None' if none_ok else ''}, "
                         f"got {v!r}")

    return check


def choice(options: Sequence[str], *, callable_ok: bool = False) -> Check:
    """One of ``options`` (or any callable if ``callable_ok``)."""

    def check(name: str, v: Any) -> Any:
        if (isinstance(v, str) and v in options) or (callable_ok and callable(v)):
            return v
        extra = " or a callable" if callable_ok else ""
        raise ValueError(f"{name} must be one of {list(options)}{extra}, got {v!r}")

    return check


def path_or_name(name: str, v: Any) -> str:
    """A non-empty string or ``os.PathLike`` (resolved later by :func:`load_robot`)."""
    if isinstance(v, os.PathLike):
        v = os.fspath(v)
    if isinstance(v, str) and v:
        return v
    raise ValueError(f"{name} must be a robot name or a URDF path, got {v!r}")


def fmt(v: Any) -> str:
    """A knob value as the README and the docstrings print it."""
    if isinstance(v, str):
        return f"`{v}`"
    if v is None or isinstance(v, bool):
        return str(v)
    if isinstance(v, tuple):
        return "(" + ", ".join(fmt(x) for x in v) + ")"
    if callable(v):
        return "callable"
    if float(v).is_integer() and abs(v) < 1e6:
        return str(int(v))
    return f"{v:.3g}"


def documented(cls: type) -> type:
    """Class decorator: append the table of ``cls``'s knobs (unit, default) to its docstring."""
    lines = ["", "    | knob | unit | default | description |", "    |---|---|---|---|"]
    lines += [f"    | `{n}` | {u} | {fmt(d)} | {doc} |" for n, u, d, doc in knob_rows(cls)]
    cls.__doc__ = (cls.__doc__ or "").rstrip() + "\n" + "\n".join(lines) + "\n"
    return cls
