"""Command-line interface (typer + rich). Thin: every command parses its options, calls the
library and prints.

One module per group of commands: :mod:`~ipgsim.cli.tables` (bench, report),
:mod:`~ipgsim.cli.datasets` (generate), :mod:`~ipgsim.cli.runs` (run, demo),
:mod:`~ipgsim.cli.sweeps` (sweep), :mod:`~ipgsim.cli.plots` (plot), :mod:`~ipgsim.cli.files`
(scenarios, cache, schema, validate); :mod:`~ipgsim.cli.common` holds the typer ``app`` and
what the commands share, :mod:`~ipgsim.cli.entry` the console script's ``main``.
"""

from __future__ import annotations

from ipgsim.cli.common import REPORT_FILES, RUN_FILES, UsageError, app
from ipgsim.cli.datasets import generate
from ipgsim.cli.entry import main
from ipgsim.cli.files import cache, list_scenarios, schema, schema_text, validate
from ipgsim.cli.plots import plot
from ipgsim.cli.runs import demo, run_cmd
from ipgsim.cli.sweeps import sweep
from ipgsim.cli.tables import bench, report

# the commands, in the order the help lists them
for _command, _name in (
    (bench, None),
    (report, None),
    (generate, None),
    (demo, None),
    (run_cmd, "run"),
    (sweep, None),
    (plot, None),
    (list_scenarios, "scenarios"),
    (cache, None),
    (schema, None),
    (validate, None),
):
    app.command(_name)(_command)

__all__ = [
    "REPORT_FILES",
    "RUN_FILES",
    "UsageError",
    "app",
    "bench",
    "cache",
    "demo",
    "generate",
    "list_scenarios",
    "main",
    "plot",
    "report",
    "run_cmd",
    "schema",
    "schema_text",
    "sweep",
    "validate",
]
