"""Argument types and options shared by several subcommands."""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
from collections.abc import Callable, Sequence
from typing import Any

from ntsmc_gym.apps.errors import UserError, user_errors
from ntsmc_gym.apps.jobs import check_backend
from ntsmc_gym.apps.limits import (
    DEFAULT_BATCH,
    MAX_BATCH_SECONDS,
    MAX_SEED,
    MAX_SEEDS,
    max_n_envs,
    max_workers,
)
from ntsmc_gym.apps.ray_backend import import_ray
from ntsmc_gym.apps.registry import AGENTS, CONTROLLERS, OBSERVERS, ROBOTS, SCENARIOS
from ntsmc_gym.envs.scenarios import FLAT_KNOBS, ArmTrackingConfig

__all__ = ["ACTION_REPEAT", "BATCH", "BUDGET", "DELTA", "EPISODES", "EPISODE_SECONDS", "MAX_SEEDS",
           "N_ENVS", "RATE", "REPEATS", "SEED", "STEP_COUNT", "TIMED_STEPS", "TIMESTEPS",
           "WORKERS", "Ranged", "UniqueList",
           "OWN_FLAGS", "add_agent_arguments", "add_backend_arguments", "add_batch_argument",
           "add_env_arguments", "add_progress_argument",
           "add_env_option_argument", "env_option", "env_options", "observer_help",
           "policy_help", "robot_help", "scenario_help",
           "add_gains_argument",
           "backend_options", "command_line", "csv_list",
           "nonnegative_int", "positive_float", "positive_int", "resolve_workers"]


def csv_list(text: str) -> list[str]:
    """``"a,b"`` -> ``["a", "b"]``; an empty list or a name given twice is an error."""
    items = [s.strip() for s in text.split(",") if s.strip()]
    if not items:
        raise argparse.ArgumentTypeError(f"expected a comma-separated list, got {text!r}")
    twice = sorted({s for s in items if items.count(s) > 1})
    if twice:
        raise argparse.ArgumentTypeError(f"{', '.join(map(repr, twice))} listed twice in "
                                          f"{text!r}: give each name once")
    return items


class UniqueList(argparse.Action):
    """``nargs="+"`` action refusing a value given twice (``--methods mcss mcss``)."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: Any, option_string: str | None = None) -> None:
        items = list(values)
        twice = [v for i, v in enumerate(items) if v in items[:i]]
        if twice:
            raise argparse.ArgumentError(self, f"{twice[0]!r} given twice in {items}: give "
                                               "each value once")
        setattr(namespace, self.dest, items)


# ------------------------------------------------------------------ ranged numbers
class Ranged:
    """argparse type: an ``int`` or a finite ``float`` inside ``[lo, hi]`` (``lo`` excluded
    with ``lo_open``); the range is in the error (``argument --x: expected ...``) and in
    :attr:`text`, for the help. ``why`` says where an upper bound comes from."""

    def __init__(self, cast: type, lo: float, hi: float, *, lo_open: bool = False,
                 unit: str = "", why: str = "") -> None:
        self.cast, self.lo, self.hi, self.lo_open, self.unit = cast, lo, hi, lo_open, unit
        self.why = why
        self.__name__ = "integer" if cast is int else "number"  # argparse's fallback label

    @property
    def text(self) -> str:
        """The range as the help and the README say it, e.g. ``1 to 1000``."""
        unit = f" {self.unit}" if self.unit else ""
        lo, hi = _fmt_bound(self.lo), _fmt_bound(self.hi)
        if self.lo_open:
            return f"> {lo} and <= {hi}{unit}"
        return f"{lo} to {hi}{unit}"

    def __call__(self, text: str) -> int | float:
        kind = "an integer" if self.cast is int else "a number"
        why = f" ({self.why})" if self.why else ""
        try:
            v = self.cast(text)
        except (ValueError, OverflowError):
            v = None
        ok = v is not None and (self.cast is int or math.isfinite(v)) and (
            (v > self.lo if self.lo_open else v >= self.lo) and v <= self.hi)
        if not ok:
            where = self.text if self.lo_open else f"from {self.text}"
            raise argparse.ArgumentTypeError(f"expected {kind} {where}{why}, got "
                                             f"{short_repr(text)}")
        return v + 0.0 if self.cast is float else v  # -0.0 -> 0.0


def _fmt_bound(x: float) -> str:
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e16 else f"{x:g}"


def short_repr(text: str, limit: int = 60) -> str:
    """``repr(text)``, cut to ``limit`` characters (a 5000-digit number is not echoed)."""
    r = repr(text)
    return r if len(r) <= limit else f"{r[:limit - 5]}...{r[-1]} ({len(text)} characters)"


def _workers_type() -> Ranged:
    hi, why = max_workers()
    return Ranged(int, 1, hi, why=why)


def _n_envs_type() -> Ranged:
    hi, why = max_n_envs()
    return Ranged(int, 1, hi, why=why)


#: control steps per second of every command's env (the env's default ``control_freq``)
CONTROL_FREQ = 500
#: longest episode of any command: each evaluated or recorded episode keeps its trace in
#: memory (about 3 kB per control step: 600 s = 300 000 steps, about 1 GB per worker)
MAX_EPISODE_SECONDS = 600.0

#: episode length, s: at least one control period, at most :data:`MAX_EPISODE_SECONDS`
EPISODE_SECONDS = Ranged(float, 1.0 / CONTROL_FREQ, MAX_EPISODE_SECONDS, unit="s",
                         why="one control period to 10 minutes of simulated time")
#: episodes per policy and scenario (every episode's metrics are kept)
EPISODES = Ranged(int, 1, MAX_SEEDS)
#: a seed (:data:`~ntsmc_gym.apps.limits.MAX_SEED`: 31 bits)
SEED = Ranged(int, 0, MAX_SEED)
#: optimizer evaluations of the tuners
BUDGET = Ranged(int, 4, 100_000)
#: agent steps of a training run
TIMESTEPS = Ranged(int, 1, 10**9)
#: a count of steps between periodic events (0: never)
STEP_COUNT = Ranged(int, 0, 10**9)
#: control steps per agent decision (also at most one episode's steps, checked by ``train``)
ACTION_REPEAT = Ranged(int, 1, 1000)
#: settling band, rad
DELTA = Ranged(float, 0.0, 1.0, lo_open=True, unit="rad")
#: benchmarks: timed steps per repeat, repeats, rates of the simulator and the filter
TIMED_STEPS = Ranged(int, 1, 1_000_000)
REPEATS = Ranged(int, 1, 100)
RATE = Ranged(int, 1, 100_000, unit="Hz")
#: episodes stepped in lockstep per process (rows of one vector env)
BATCH = Ranged(int, 1, 256, why="episodes in lockstep per process")
#: parallel processes: 4 per CPU core
WORKERS = _workers_type()
#: parallel training environments: 4 per CPU core, within the open-file limit
N_ENVS = _n_envs_type()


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
    p.add_argument("--robot", default="puma560", help=robot_help())
    p.add_argument("--episode-seconds", type=EPISODE_SECONDS, default=None,
                   help=f"episode length, {EPISODE_SECONDS.text} (default: the scenario's, "
                        "4 s)")
    p.add_argument("--seed", type=SEED, default=0,
                   help=f"first episode seed, {SEED.text} (0)")
    p.add_argument("--workers", type=WORKERS, default=None,
                   help=f"parallel processes, {WORKERS.text} (1; 2 with compare --quick); "
                        "results do not depend on it")
    p.add_argument("--delta", type=DELTA, default=None,
                   help=f"settling band, {DELTA.text} (0.01)")
    add_batch_argument(p)
    add_progress_argument(p)


def add_progress_argument(p: argparse.ArgumentParser) -> None:
    """``--no-progress`` (every command with a progress bar)."""
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_agent_arguments(p: argparse.ArgumentParser) -> None:
    """``--trust-checkpoint --allow-agent-mismatch`` (commands that run RL agents)."""
    p.add_argument("--trust-checkpoint", action="store_true",
                   help="allow loading checkpoint formats that can run code (SB3 pickles, "
                        "VecNormalize .pkl); only for files you trust (README)")
    p.add_argument("--allow-agent-mismatch", action="store_true",
                   help="run an RL agent trained on another robot or with another observer "
                        "than this run's (refused otherwise); the report warns")


def add_batch_argument(p: argparse.ArgumentParser) -> None:
    """``--batch B`` (evaluate, compare, compare-estimators): episodes of one policy and
    scenario stepped in lockstep per process; results do not depend on it."""
    p.add_argument("--batch", type=BATCH, default=DEFAULT_BATCH,
                   help="episodes of one policy and scenario stepped in lockstep per process, "
                        f"{BATCH.text} ({DEFAULT_BATCH}; fewer when B x episode length would "
                        f"exceed {MAX_BATCH_SECONDS:g} s of simulated time, for memory); "
                        "results do not depend on it")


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

    backend, address = user_errors(check_backend, args.backend, args.address)
    if backend == "ray":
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


# ------------------------------------------------------------------ --env KNOB=VALUE
#: knobs with a flag of their own (``--env`` refuses them and names the flag)
OWN_FLAGS = {"robot": "--robot", "scenario": "--scenario(s)",
             "episode_seconds": "--episode-seconds"}


def env_option(text: str) -> tuple[str, Any]:
    """``KNOB=VALUE`` (``--env``) -> ``(KNOB, value)``. KNOB is a keyword of
    :data:`ntsmc_gym.envs.scenarios.FLAT_KNOBS`; VALUE is JSON (``0.05``, ``true``,
    ``[0.001, 0.003]``), else a comma-separated pair of numbers (a range, ``0.001,0.003``),
    else a plain string. The value itself is checked by :func:`env_options`."""

    name, sep, value = text.partition("=")
    name = name.strip()
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"expected KNOB=VALUE, got {text!r}")
    if name in OWN_FLAGS:
        raise argparse.ArgumentTypeError(f"{name!r} has its own flag: use {OWN_FLAGS[name]}")
    if name not in FLAT_KNOBS:
        near = [k for k in FLAT_KNOBS if name.split("_")[0] in k][:6]
        raise argparse.ArgumentTypeError(
            f"unknown environment knob {name!r}" + (f" (did you mean {near}?)" if near else "")
            + "; the knobs are listed in the README (`ntsmc_gym.envs.FLAT_KNOBS`)")
    try:
        parsed: Any = json.loads(value)
    except json.JSONDecodeError:
        parts = [p.strip() for p in value.split(",")]
        try:
            parsed = tuple(float(p) for p in parts) if len(parts) > 1 else value
        except ValueError:
            parsed = value
    if isinstance(parsed, list):
        parsed = tuple(parsed)
    return name, parsed


def add_env_option_argument(p: argparse.ArgumentParser) -> None:
    """``--env KNOB=VALUE`` (repeatable): any environment knob."""
    p.add_argument("--env", type=env_option, action="append", default=[], metavar="KNOB=VALUE",
                   help="set an environment knob for every episode (repeatable), e.g. --env "
                        "dist_step=0.05 --env payload_mass=2; any keyword of "
                        "ntsmc_gym.envs.FLAT_KNOBS (the README lists them), checked like "
                        "gym.make's keywords and recorded in the results")


def env_options(pairs: Sequence[tuple[str, Any]], scenarios: Sequence[str],
                reserved: Sequence[str] = ()) -> tuple[tuple[str, Any], ...]:
    """The ``--env`` pairs, checked against every scenario they will run in (before any
    work): :class:`~ntsmc_gym.apps.errors.UserError` naming the knob and value for a bad
    value, a knob given twice, or one in ``reserved`` (set by another option of this
    command)."""

    seen: dict[str, Any] = {}
    for name, value in pairs:
        if name in seen:
            raise UserError(f"--env {name} given twice ({seen[name]!r} and {value!r})")
        if name in reserved:
            raise UserError(f"--env {name}: this command sets {name!r} from its own option")
        seen[name] = value
    for name, value in seen.items():
        for sc in scenarios:
            try:
                ArmTrackingConfig.from_scenario(sc, **{name: value})
            except (ValueError, TypeError) as exc:
                raise UserError(f"--env {name}={json.dumps(value, default=str)}: {exc}"
                                ) from None
    for sc in scenarios if seen else ():  # together (a knob may constrain another)
        try:
            ArmTrackingConfig.from_scenario(sc, **seen)
        except (ValueError, TypeError) as exc:
            raise UserError(f"--env options on scenario {sc!r}: {exc}") from None
    return tuple(seen.items())


# ------------------------------------------------------------------ help from the registry
def _names(table: Any, default: str | None = None) -> str:
    return ", ".join(f"{n} (default)" if n == default else n for n in table)


def policy_help(default: str | None = None) -> str:
    """Help text naming every registered policy (``ntsmc-gym list`` says what each is)."""
    return (f"a controller ({_names(CONTROLLERS, default)}), a shipped agent "
            f"({_names(AGENTS, default)}) or an SB3 checkpoint path; `ntsmc-gym list` "
            "describes each")


def observer_help(default: str | None = "adaptive") -> str:
    """Help text naming every registered observer."""
    return (f"state observer: {_names(OBSERVERS, default)}, or a tuned-covariance .json "
            "(tune-ukf)")


def scenario_help(default: str | None = None) -> str:
    """Help text naming every registered scenario."""
    return f"scenario: {_names(SCENARIOS, default)}"


def robot_help(default: str | None = "puma560") -> str:
    """Help text naming the built-in robots."""
    return f"robot: {_names(ROBOTS, default)}, or a URDF path"
