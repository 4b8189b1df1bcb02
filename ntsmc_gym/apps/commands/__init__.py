"""One module per ``ntsmc-gym`` subcommand.

Each module defines ``NAME`` (the subcommand), ``HELP`` (one line), ``add_arguments(parser)``
and ``run(args) -> int``. ``run`` validates every input *before* any work and raises
:class:`~ntsmc_gym.apps.errors.UserError` for bad input (exit 2, no traceback).
"""

#: subcommand -> (its module in this package, its one-line help), in the order
#: ``ntsmc-gym --help`` lists them. The help lives here (each module's ``HELP`` reads it) so
#: that ``ntsmc-gym --help`` imports no command module.
COMMANDS: dict[str, tuple[str, str]] = {
    "evaluate": ("evaluate",
                 "run one policy over seeds on one scenario (table, report, plots)"),
    "compare": ("compare",
                "every policy on every scenario with the same seeds (Markdown report, plots)"),
    "sweep": ("sweep", "one knob over a list of values for every policy: robustness curves, "
                       "breaking points"),
    "train": ("train",
              "train an SB3 baseline (PPO, SAC, TD3; pure torque or residual on a controller)"),
    "export-baseline": ("export_baseline", "copy a training run's model (for inference) and "
                                           "statistics to a baseline directory"),
    "tune-ukf": ("tune_ukf", "tune the UKF's Q/R with MCSS on recorded episodes"),
    "tune-policy": ("tune_policy", "tune a controller's gains with MCSS on training seeds"),
    "compare-estimators": ("compare_estimators", "compare a tuned UKF with the adaptive, "
                                                 "oracle and mis-scaled filters"),
    "bench": ("bench", "list the benchmarks, or run one: ntsmc-gym bench NAME [its options]"),
    "list": ("list_names",
             "the controllers, RL agents, observers, scenarios and robots, with what each is"),
}
