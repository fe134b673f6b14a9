"""`trackfuse experiments <suite>`: regenerate the tables and plots of a part of the library.

Each suite is a module with `register(subparsers)` adding its own sub-subcommand; add a suite by
appending (name, module) to SUITES (e.g. ("association", "trackfuse.experiments.association")).
A suite whose module is not built yet is skipped.
"""

from __future__ import annotations

import argparse
import importlib

# (sub-subcommand, module exposing register(subparsers))
SUITES: list[tuple[str, str]] = [
    ("predictor", "trackfuse.experiments.predictor"),
    ("association", "trackfuse.experiments.association"),
    ("recovery", "trackfuse.experiments.recovery"),
]


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "experiments",
        help="run the experiment protocols and write their tables and plots",
        description="Run an experiment suite; each writes Markdown, JSON and plots under --out.",
    )
    sub = p.add_subparsers(dest="suite", metavar="SUITE")
    for _name, module_name in SUITES:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name is None or not module_name.startswith(exc.name):
                raise
            continue  # a suite not built yet
        module.register(sub)
    p.set_defaults(handler=lambda args: (p.print_help(), 2)[1])
