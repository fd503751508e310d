"""Subcommands of the `cugro` command, one module each.

Each module defines `NAME`, `HELP`, `add_arguments(parser)` and `run(args) -> int`; it imports
its heavy dependencies inside `run` so that `cugro --help` stays fast.
"""

# Order shown in `cugro --help`. Add a module here to add a subcommand.
COMMAND_MODULES = [
    "tasks",
    "collect",
    "dataset",
    "replay",
    "train",
    "evaluate",
    "benchmark_continual",
    "results_summary",
    "results_compare",
    "parameter_tables",
    "pipeline",
    "pump_turbine",
    "agent_benchmark",
]
