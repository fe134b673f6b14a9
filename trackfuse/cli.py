"""The `trackfuse` command line. Each subcommand lives in its own module under
trackfuse/commands/ and exposes `register(subparsers)`; its handler receives the parsed
arguments and returns an exit code. The library itself never sees an argparse Namespace.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# (module under trackfuse.commands) — each registers one or more subcommands.
COMMAND_MODULES: tuple[str, ...] = (
    "simulate",
    "convert",
    "track",
    "evaluate",
    "train",
    "experiments",
    "demo",
)


def build_parser() -> argparse.ArgumentParser:
    from trackfuse import __version__

    parser = argparse.ArgumentParser(
        prog="trackfuse",
        description=(
            "Track people by camera and keep them through occlusions with the phones they carry "
            "(IMU + Wi-Fi FTM): simulate scenes, track, match phones, fill gaps, evaluate."
        ),
    )
    parser.add_argument("--version", action="version", version=f"trackfuse {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(f"trackfuse.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"trackfuse.commands.{name}":
                raise
            continue  # a command not built yet
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "handler", None):
        parser.print_help()
        return 2
    try:
        return int(args.handler(args) or 0)
    except (ValueError, FileNotFoundError, KeyError) as exc:
        print(f"trackfuse {args.command}: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
