"""`blade loop` option defaults that protect the loop (no ROS needed)."""

from __future__ import annotations

import pytest

from blade_cli.loop_commands import _compression
from blade_cli.main import build_parser


@pytest.mark.parametrize(("argv", "expected"), [
    ([], "zstd"),                                              # lockstep: no deadlines
    (["--mode", "realtime"], "none"),                          # composed into the plant
    (["--mode", "realtime", "--in-process"], "none"),          # one process
    (["--mode", "realtime", "--recorder", "process"], "zstd"),  # off the plant's process
    (["--mode", "realtime", "--compression", "zstd"], "zstd"),  # asked for: honoured
    (["--compression", "none"], "none"),
])
def test_auto_compression_keeps_it_out_of_the_realtime_plant(argv: list[str],
                                                             expected: str) -> None:
    args = build_parser().parse_args(["loop", *argv])
    assert _compression(args) == expected
