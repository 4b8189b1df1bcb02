"""One module per ``ntsmc-gym`` subcommand.

Each module defines ``NAME`` (the subcommand), ``HELP`` (one line), ``add_arguments(parser)``
and ``run(args) -> int``. ``run`` validates every input *before* any work and raises
:class:`~ntsmc_gym.apps.errors.UserError` for bad input (exit 2, no traceback).
"""

#: subcommand -> its module in this package, in the order ``ntsmc-gym --help`` lists them
COMMANDS: dict[str, str] = {
    "evaluate": "evaluate",
    "compare": "compare",
    "sweep": "sweep",
    "train": "train",
    "export-baseline": "export_baseline",
    "tune-ukf": "tune_ukf",
    "tune-policy": "tune_policy",
    "compare-estimators": "compare_estimators",
    "bench": "bench",
    "list": "list_names",
}
