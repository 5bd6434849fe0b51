"""One rclpy session per process: a private Context, SIGINT/SIGTERM turned into a stop flag.

The recorder, replay and the loop nodes all run this way: rclpy's own signal handlers are
off (``SignalHandlerOptions.NO``) so that a signal only sets ``stop["signal"]`` and the
owner's spin loop can finalize its work (close a recording, drain, report) before the
context is shut down. The previous handlers are restored on exit.
"""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator, Sequence
from types import FrameType
from typing import Any


@contextlib.contextmanager
def stop_on_signals() -> Iterator[dict[str, int]]:
    """A stop flag for a spin loop (``with ... as stop``).

    SIGINT/SIGTERM set ``stop["signal"]`` to the signal number instead of interrupting; the
    previous handlers are restored on exit.
    """
    stop = {"signal": 0}

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        stop["signal"] = signum

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)


@contextlib.contextmanager
def ros_session(args: Sequence[str]) -> Iterator[tuple[Any, dict[str, int]]]:
    """One process's rclpy session (``with ... as (context, stop)``).

    Initialises rclpy on a new Context with ``args`` (ROS arguments included);
    ``stop["signal"]`` becomes the signal number on SIGINT/SIGTERM; rclpy is shut down (if
    still running) and handlers restored on exit.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    context = Context()
    rclpy.init(args=list(args), context=context, signal_handler_options=SignalHandlerOptions.NO)
    try:
        with stop_on_signals() as stop:
            yield context, stop
    finally:
        if context.ok():
            rclpy.shutdown(context=context)
