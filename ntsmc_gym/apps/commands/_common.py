"""Argument types and options shared by several subcommands."""

from __future__ import annotations

import argparse
import math
import os
import shlex
from collections.abc import Callable, Sequence
from typing import Any

__all__ = ["add_backend_arguments", "add_env_arguments", "add_gains_argument",
           "backend_options", "command_line", "csv_list", "nonnegative_int", "positive_float",
           "positive_int", "resolve_workers"]


def csv_list(text: str) -> list[str]:
    """``"a,b"`` -> ``["a", "b"]``; an empty list is an error."""
    items = [s.strip() for s in text.split(",") if s.strip()]
    if not items:
        raise argparse.ArgumentTypeError(f"expected a comma-separated list, got {text!r}")
    return items


def _parsed(text: str, cast: Callable[[str], float], ok: Callable[[float], bool],
            what: str):
    """``cast(text)`` if it satisfies ``ok``, else an argparse error saying ``what``."""
    try:
        v = cast(text)
    except ValueError:
        v = None
    if v is None or not ok(v):
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return v


def positive_int(text: str) -> int:
    return _parsed(text, int, lambda v: v > 0, "a positive integer")


def nonnegative_int(text: str) -> int:
    return _parsed(text, int, lambda v: v >= 0, "an integer >= 0")


def positive_float(text: str) -> float:
    return _parsed(text, float, lambda v: v > 0 and math.isfinite(v), "a positive number")


def add_gains_argument(p: argparse.ArgumentParser) -> None:
    """``--gains tuned|default|DIR`` (evaluate, compare)."""
    p.add_argument("--gains", default="tuned",
                   help="controller gains: tuned (the shipped tuned files where they exist, "
                        "else the defaults; default), default, or a directory of gains files "
                        "<robot>_<scenario>_<policy>.json")


def add_env_arguments(p: argparse.ArgumentParser) -> None:
    """``--robot --episode-seconds --seed --workers --delta`` (evaluate, compare)."""
    p.add_argument("--robot", default="puma560", help="puma560 (default), ur5 or a URDF path")
    p.add_argument("--episode-seconds", type=positive_float, default=None,
                   help="episode length, s (default: the scenario's, 4 s)")
    p.add_argument("--seed", type=nonnegative_int, default=0,
                   help="first episode seed, >= 0 (0)")
    p.add_argument("--workers", type=positive_int, default=None,
                   help="parallel processes (1; 2 with compare --quick); results do not "
                        "depend on it")
    p.add_argument("--delta", type=positive_float, default=None,
                   help="settling band, rad (0.01)")


def add_backend_arguments(p: argparse.ArgumentParser) -> None:
    """``--backend local|ray --address ADDR`` (compare, evaluate, tune-ukf, tune-policy,
    train): where the jobs run; results do not depend on it."""
    p.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="local: processes on this machine (default); ray: Ray tasks, on a "
                        "local Ray or the cluster at --address (pip install -e .[ray])")
    p.add_argument("--address", default=None,
                   help="with --backend ray: join this cluster (auto, HOST:PORT or "
                        "ray://HOST:10001) instead of starting a local Ray")


def backend_options(args: argparse.Namespace) -> dict[str, Any]:
    """``{"backend": ..., "address": ...}`` of ``args``, checked before any work:
    :class:`~ntsmc_gym.apps.errors.UserError` for a bad address, ``--address`` without
    ``--backend ray``, or ``--backend ray`` without Ray installed (saying how to install it)."""
    from ntsmc_gym.apps.errors import user_errors
    from ntsmc_gym.apps.jobs import check_backend

    backend, address = user_errors(check_backend, args.backend, args.address)
    if backend == "ray":
        from ntsmc_gym.apps.ray_backend import import_ray

        import_ray()
    return {"backend": backend, "address": address}


def resolve_workers(workers: int | None, backend: str, default: int = 1) -> int:
    """``--workers`` if given; else every CPU with ``--backend ray`` (the local Ray's size;
    a cluster's own resources decide), else ``default``."""
    if workers is not None:
        return workers
    return (os.cpu_count() or 1) if backend == "ray" else default


def command_line(argv: Sequence[str]) -> str:
    """The command as a user would type it (recorded in reports)."""
    return "ntsmc-gym " + " ".join(shlex.quote(a) for a in argv)
