"""One module per ``ntsmc-gym`` subcommand.

Each module defines ``NAME`` (the subcommand), ``HELP`` (one line), ``add_arguments(parser)``
and ``run(args) -> int``. ``run`` validates every input *before* any work and raises
:class:`~ntsmc_gym.apps.errors.UserError` for bad input (exit 2, no traceback).
"""

#: subcommand modules, in the order ``ntsmc-gym --help`` lists them
COMMAND_MODULES = (
    "evaluate",
    "compare",
    "train",
    "export_baseline",
    "tune_ukf",
    "tune_policy",
    "compare_estimators",
    "bench",
)
