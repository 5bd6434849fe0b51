"""Command-line options of ``blade record`` / ``blade replay`` and their ``ros2 run`` twins.

`record_main` and `replay_main` are the process entry points of ``ros2 run blade_recorder
record|replay`` (`blade_ros.ament_layout`). Only the standard library is imported at module
level; rclpy, mcap, `blade_ros.recorder` and `blade_ros.replay` load when a command runs (so
``blade --help`` stays fast), and they import nothing of this module.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = [
    "add_record_arguments",
    "add_replay_arguments",
    "record_command",
    "record_main",
    "replay_command",
    "replay_main",
]


def add_record_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``blade record`` (each also a recorder ROS parameter)."""
    parser.add_argument("-o", "--output", type=Path, default=None, metavar="BAG",
                        help="output: a rosbag2 bag folder NAME (NAME/metadata.yaml + "
                             "NAME/NAME_0.mcap) or a single FILE.mcap (with --recover: the "
                             "repaired recording)")
    parser.add_argument("--topics", nargs="+", default=None, metavar="TOPIC",
                        help="topics to record (default: every topic of blade_ros.topics)")
    parser.add_argument("--compression", choices=("none", "zstd", "lz4"), default=None,
                        help="MCAP chunk compression (default zstd)")
    parser.add_argument("--chunk-size", type=int, default=None, metavar="BYTES",
                        help="uncompressed chunk size (default 786432)")
    parser.add_argument("--clock", choices=("auto", "sim", "wall"), default=None,
                        help="log times: sim (the plant's stamps), wall (receive times), auto "
                             "(default: sim for a lockstep loop, wall in realtime)")
    parser.add_argument("--flush-period", type=float, default=None, metavar="S",
                        help="close and flush the open chunk every S seconds: a SIGKILL loses "
                             "at most the last S seconds of messages (default 0.25)")
    parser.add_argument("--meta", action="append", default=None, metavar="KEY=VALUE",
                        help="run metadata stored in the file (repeatable)")
    parser.add_argument("--attach", action="append", default=None, metavar="FILE",
                        help="attach a file, e.g. the blade file (repeatable)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="stop after S seconds (default: until SIGINT/SIGTERM)")
    parser.add_argument("--force", action="store_true", help="overwrite the output file")
    parser.add_argument("--no-node-parameters", action="store_true",
                        help="do not store the other nodes' parameters at the end")
    parser.add_argument("--key", type=Path, default=None, metavar="KEY_FILE",
                        help="the run's key file (blade keygen; blade loop --key): record "
                             "only loop messages with a valid tag from the pinned writer of "
                             "their topic, count the others per reason (without a key every "
                             "message is recorded, unauthenticated)")
    parser.add_argument("--run", default=None, metavar="RUN",
                        help="with --key: the run's identity (hex, the nodes' run_nonce; "
                             "default: the first authentic message's)")
    parser.add_argument("--rejected-output", type=Path, default=None, metavar="BAG",
                        help="with --key: keep the rejected messages in this bag folder or "
                             ".mcap file")
    parser.add_argument("--recover", type=Path, default=None, metavar="BAG",
                        help="rewrite a recording whose recorder was killed (or that is "
                             "damaged) as a complete one, keeping what it can read (default "
                             "-o: BAG.recovered, FILE.recovered.mcap for a file), then exit")
    parser.add_argument("--ros-args", nargs=argparse.REMAINDER, default=[],
                        help="ROS arguments (-p name:=value, -r from:=to, --params-file F)")


def record_command(args: argparse.Namespace, admission: Any = None) -> int:
    """Run ``blade record`` from parsed options; returns the exit code (`admission`: the
    checks of the recorded messages, `blade_ros.recorder.Recorder`)."""
    if args.recover is not None:
        return _recover(args)
    overrides: dict[str, Any] = {}
    for key, value in (
        ("output", None if args.output is None else str(args.output)),
        ("topics", args.topics),
        ("compression", args.compression),
        ("chunk_size", args.chunk_size),
        ("flush_period", args.flush_period),
        ("clock", args.clock),
        ("metadata", args.meta),
        ("attachments", None if args.attach is None else [str(p) for p in args.attach]),
        ("auth_key_file", None if args.key is None else str(args.key)),
        ("run_nonce", args.run),
        ("rejected_output", None if args.rejected_output is None else
         str(args.rejected_output)),
    ):
        if value is not None:
            overrides[key] = value
    if args.force:
        overrides["overwrite"] = True
    if args.no_node_parameters:
        overrides["node_parameters"] = False
    from blade_ros.recorder import run_recorder

    argv = ["blade_record"] + (["--ros-args", *args.ros_args] if args.ros_args else [])
    return run_recorder(argv, overrides, duration=args.duration, admission=admission)


def _recover(args: argparse.Namespace) -> int:
    """``blade record --recover BAG|FILE [-o OUT] [--force]``: `blade_ros.bag_recover.recover`.

    The output is a complete recording (summary, indexes, footer) that rosbags, mcap_ros2 and
    ``mcap info`` open: a bag folder ``BAG.recovered`` (with ``metadata.yaml``) for a bag
    folder, ``FILE.recovered.mcap`` for a file, or ``-o``. Exit 2: the input cannot be read;
    1: the output cannot be written.
    """
    from blade_ros.bag_recover import recover
    from blade_ros.errors import BladeRosError, McapReadError

    src: Path = args.recover
    default = (src.with_name(src.name + ".recovered") if src.is_dir()
               else src.with_name(src.stem + ".recovered.mcap"))
    dst: Path = args.output or default
    try:
        counts = recover(src, dst, overwrite=args.force)
    except McapReadError as exc:  # the input: a usage error
        print(f"blade record --recover: {exc}", file=sys.stderr)
        return 2
    except BladeRosError as exc:
        print(f"blade record --recover: {exc}", file=sys.stderr)
        return 1
    total = sum(counts.values())
    print(f"blade record --recover: wrote {total} messages ({counts}) to {dst}, a complete "
          "file", file=sys.stderr)
    return 0


def add_replay_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``blade replay``."""
    parser.add_argument("file", type=Path, help="recording: a bag folder or its .mcap file")
    speed = parser.add_mutually_exclusive_group()
    speed.add_argument("--rate", type=float, default=1.0, help="time scale (default 1.0)")
    speed.add_argument("--fast", action="store_true", help="publish as fast as possible")
    parser.add_argument("--topics", nargs="+", default=None, metavar="TOPIC",
                        help="topics to replay (default all)")
    parser.add_argument("--remap", action="append", default=[], metavar="FROM:=TO",
                        help="publish topic FROM as TO (repeatable)")
    parser.add_argument("--clock", action="store_true",
                        help="publish /clock from the recording's time line")
    parser.add_argument("--delay", type=float, default=0.5, metavar="S",
                        help="seconds to wait after creating the publishers (default 0.5)")
    parser.add_argument("--wait-subscribers", type=float, default=0.0, metavar="S",
                        help="wait up to S seconds for a subscriber on every topic")
    parser.add_argument("--ros-args", nargs=argparse.REMAINDER, default=[],
                        help="ROS arguments for the replay node")


def replay_command(args: argparse.Namespace) -> int:
    """Run ``blade replay`` from parsed options; returns the exit code."""
    from blade_ros.errors import BladeRosError
    from blade_ros.replay import parse_remaps, replay

    try:
        stats = replay(
            args.file, rate=args.rate, fast=args.fast, topics=args.topics,
            remap=parse_remaps(args.remap), clock=args.clock, delay=args.delay,
            wait_subscribers=args.wait_subscribers,
            ros_args=["--ros-args", *args.ros_args] if args.ros_args else [],
        )
    except (BladeRosError, ImportError, ValueError) as exc:
        print(f"blade replay: {exc}", file=sys.stderr)
        return 2
    print(f"blade replay: {stats.summary()}", file=sys.stderr)
    return 0


def record_main(argv: Sequence[str] | None = None, admission: Any = None) -> int:
    """``ros2 run blade_recorder record [options] [--ros-args ...]`` (options as ``blade
    record``; ``argv`` default: ``sys.argv[1:]``; the executable calls it through
    `blade_node_base.recording.record_main`, with its checks)."""
    parser = argparse.ArgumentParser(prog="record", description="Record the loop topics.")
    add_record_arguments(parser)
    return record_command(parser.parse_args(sys.argv[1:] if argv is None else list(argv)),
                          admission)


def replay_main(argv: Sequence[str] | None = None) -> int:
    """``ros2 run blade_recorder replay FILE [options] [--ros-args ...]`` (options as ``blade
    replay``; ``argv`` default: ``sys.argv[1:]``)."""
    parser = argparse.ArgumentParser(prog="replay", description="Replay a recording.")
    add_replay_arguments(parser)
    return replay_command(parser.parse_args(sys.argv[1:] if argv is None else list(argv)))


