"""``ntsmc-gym sweep``: robustness as a measured curve — one knob over a list of values, every
policy at every value with the same seeds (docs/robustness.md)."""

from __future__ import annotations

import argparse

from ntsmc_gym.apps.errors import UserError, user_errors
from ntsmc_gym.apps.evaluation.predictors import set_trust_checkpoints
from ntsmc_gym.apps.evaluation.settings import EvalSettings
from ntsmc_gym.apps.evaluation.sweep import (
    BREAK_FACTOR,
    MULTIPLIERS,
    plan_sweep,
    resolve_sweep,
    sweep_command,
)
from ntsmc_gym.apps.outputs import OutputSet
from ntsmc_gym.envs.scenarios import SCENARIOS

from . import COMMANDS
from ._common import (
    EPISODES,
    add_agent_arguments,
    add_backend_arguments,
    add_env_arguments,
    add_env_option_argument,
    add_gains_argument,
    backend_options,
    command_line,
    csv_list,
    env_options,
    observer_help,
    policy_help,
    resolve_workers,
    scenario_help,
    short_repr,
)

NAME = "sweep"
HELP = COMMANDS[NAME][1]
DEFAULT_POLICIES = "pd,ctc,nn-ntsmc"
#: the longest value of ``--values`` (a number or a:b as typed)
MAX_VALUE_CHARS = 40


def value_list(text: str) -> list[str]:
    """``--values``: :func:`csv_list` (not empty, no value twice as typed), each value at
    most :data:`MAX_VALUE_CHARS` characters; the numbers are checked by the sweep's plan."""
    items = csv_list(text)
    long = [v for v in items if len(v) > MAX_VALUE_CHARS]
    if long:
        raise argparse.ArgumentTypeError(f"value {short_repr(long[0])} is longer than "
                                         f"{MAX_VALUE_CHARS} characters")
    return items


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--knob", required=True,
                   help="a numeric environment knob (payload_mass, link_mass_scale, "
                        "dist_step, measurement_delay, ...; README's knob table) or a "
                        "multiplier: " + "; ".join(f"{m} scales {', '.join(ks)}"
                                                   for m, ks in MULTIPLIERS.items()))
    p.add_argument("--values", required=True, type=value_list,
                   help="comma-separated values, run in ascending order: numbers; a range "
                        "knob also takes a:b (a number v means (v, v)); write --values=-1,2 "
                        "for a leading minus. The scenario's own value (1 for a multiplier) "
                        "is added as the reference if missing")
    p.add_argument("--policies", type=csv_list, default=csv_list(DEFAULT_POLICIES),
                   help=f"comma-separated (default {DEFAULT_POLICIES}); each " + policy_help())
    p.add_argument("--scenario", default="full",
                   help="the scenario whose defaults the values change; "
                        + scenario_help("full"))
    p.add_argument("--episodes", type=EPISODES, default=5,
                   help=f"episodes per value and policy, {EPISODES.text} (5)")
    p.add_argument("--observer", default="adaptive",
                   help="the one observer of every policy; " + observer_help())
    p.add_argument("--out", default="results/sweep",
                   help="output directory (results/sweep), replaced whole")
    add_gains_argument(p)
    add_agent_arguments(p)
    add_env_arguments(p)
    add_env_option_argument(p)
    add_backend_arguments(p)
    p.epilog = (f"A policy's breaking point is the smallest value at which it ends an episode "
                f"early or its mean RMSE exceeds {BREAK_FACTOR:g}x its RMSE at the reference. "
                "--env may set any knob but the swept ones.")


def run(args: argparse.Namespace) -> int:
    set_trust_checkpoints(args.trust_checkpoint)
    opts = backend_options(args)  # --backend/--address, checked before any work
    workers = resolve_workers(args.workers, opts["backend"])
    if args.scenario not in SCENARIOS:
        raise UserError(f"unknown scenario {args.scenario!r}: expected one of {list(SCENARIOS)}")
    swept = MULTIPLIERS.get(args.knob, (args.knob,))
    base = env_options(args.env, [args.scenario], reserved=swept)
    plan = user_errors(plan_sweep, args.knob, args.values, args.scenario,
                       episode_seconds=args.episode_seconds, env_options=base)
    settings = user_errors(EvalSettings, robot=args.robot, observer=args.observer,
                           episode_seconds=args.episode_seconds, gains=args.gains,
                           env_options=base, **({"delta": args.delta} if args.delta else {}))
    output = user_errors(OutputSet, args.out, command="sweep")  # checks the path
    seeds = list(range(args.seed, args.seed + args.episodes))
    resolved = user_errors(resolve_sweep, plan, args.policies, seeds, settings,
                           allow_mismatch=args.allow_agent_mismatch)
    sweep_command(plan, args.policies, args.episodes, args.seed, output, settings,
                  workers=workers, command=command_line(args.argv), resolved=resolved,
                  batch=args.batch, progress=not args.no_progress, **opts)
    return 0
