"""Subcommands of the `trackfuse` command line (one module each, see trackfuse/cli.py)."""
