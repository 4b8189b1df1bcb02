"""The one user-error type of the applications.

Commands validate their inputs up front and raise :class:`UserError` for anything the user can
fix (a bad name, path, seed or option); the CLI prints it as ``ntsmc-gym: error: ...`` and
exits with code 2. Every other exception is a bug and keeps its traceback.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

__all__ = ["UserError", "user_errors"]

R = TypeVar("R")


class UserError(Exception):
    """Bad input from the user: printed without a traceback, exit code 2."""


def user_errors(fn: Callable[..., R], *args, **kwargs) -> R:
    """Call ``fn`` and turn its ``ValueError``/``FileNotFoundError`` into :class:`UserError`.

    Use it only around *validation* of user input (building an env from the user's options,
    loading the user's file), never around a whole run, so real bugs keep their traceback.
    """
    try:
        return fn(*args, **kwargs)
    except (ValueError, FileNotFoundError) as exc:
        raise UserError(str(exc)) from None
