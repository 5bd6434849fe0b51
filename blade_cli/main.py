"""`blade` — the project's single command-line entry point.

Each job is a subcommand. A subcommand module exposes ``register(subparsers)``, which adds its
parser and sets ``func`` (called with the parsed namespace, returns an exit code).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

# Subcommand modules, in the order they appear in `blade --help`.
_COMMAND_MODULES = (
    "blade_cli.model_commands",
    "blade_cli.simulate_commands",
    "blade_cli.design_commands",
    "blade_cli.ros_commands",
    "blade_cli.loop_commands",
    "blade_cli.analyze_commands",
    "blade_cli.study_commands",
    "blade_cli.main_job",
)


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser with every available subcommand registered."""
    parser = argparse.ArgumentParser(
        prog="blade",
        description="Intrinsic-beam model, control design and ROS 2 loop for active blades.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in _COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            continue  # optional command group not present in this checkout
        module.register(sub)
    return parser


#: Exit code when the reader of standard output went away (``blade ... | head``): what a
#: shell reports for a process killed by SIGPIPE (128 + 13).
EXIT_BROKEN_PIPE = 141


#: Exit code when `blade_ros.rcl_compat` refuses the installed rclpy / rmw (a usage error).
EXIT_INCOMPATIBLE_ROS = 2


def main(argv: Sequence[str] | None = None) -> int:
    """Run the `blade` command line; returns the process exit code."""
    from blade_ros.errors import RclCompatError

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code: int = args.func(args)
        sys.stdout.flush()
    except RclCompatError as exc:  # a subcommand needing rclpy's internals: one line
        print(f"blade {args.command}: {exc}", file=sys.stderr)
        return EXIT_INCOMPATIBLE_ROS
    except BrokenPipeError:
        # The reader closed the pipe: stop quietly, and keep Python's own flush at exit from
        # failing again on the dead descriptor.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    return code


if __name__ == "__main__":
    sys.exit(main())
