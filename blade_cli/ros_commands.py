"""`blade record` and `blade replay`: MCAP recording and replay of the loop topics.

The heavy imports (rclpy, mcap) happen inside the commands, so `blade --help` stays fast.
"""

from __future__ import annotations

import argparse
from typing import Any

from blade_ros.cli import (
    add_record_arguments,
    add_replay_arguments,
    record_command,
    replay_command,
)

__all__ = ["register"]


def _record(args: argparse.Namespace) -> int:
    """``blade record``: the recorder with the nodes' checks (`blade_node_base.recording`)."""
    from blade_node_base.recording import admission

    return record_command(args, admission)


def register(subparsers: Any) -> None:
    """Add the ``record`` and ``replay`` subcommands to the `blade` parser."""
    rec: argparse.ArgumentParser = subparsers.add_parser(
        "record",
        help="record the loop topics to a rosbag2 bag folder",
        description=(
            "Record the loop topics (raw CDR) to a rosbag2 bag folder (or FILE.mcap) until "
            "SIGINT or SIGTERM; --recover repairs a recording whose recorder was killed."
        ),
        epilog="Exit codes: 0 the file is finalized; 1 it could not be finalized (incomplete: "
        "--recover reads it); 2 bad arguments, or the output cannot be created (no space for "
        "it at the start); 3 a write error (a full disk) stopped the recording early: the "
        "recorder stops by itself, the file is complete with everything written before the "
        "error, and stderr names the step and the error.",
    )
    add_record_arguments(rec)
    rec.set_defaults(func=_record)
    rep: argparse.ArgumentParser = subparsers.add_parser(
        "replay",
        help="publish a recording back with its original timing",
        description="Publish a recording (bag folder or .mcap) back with its original timing "
        "(scaled by --rate).",
    )
    add_replay_arguments(rep)
    rep.set_defaults(func=replay_command)
