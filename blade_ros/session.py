"""One rclpy session per process: a private Context, SIGINT/SIGTERM turned into a stop flag;
the isolated ROS environment of a loop run (`loop_environment`).

The recorder, replay and the loop nodes all run this way: rclpy's own signal handlers are
off (``SignalHandlerOptions.NO``) so that a signal only sets ``stop["signal"]`` and the
owner's spin loop can finalize its work (close a recording, drain, report) before the
context is shut down. The previous handlers are restored on exit.
"""

from __future__ import annotations

import contextlib
import secrets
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
    still running) and handlers restored on exit. Before that, the process's environment gets
    the Fast DDS profiles that free every reader's payloads once taken
    (`blade_ros.dds_memory.apply_to_this_process`: unless the user configured Fast DDS, or
    the process has a DDS participant already).
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    from .dds_memory import apply_to_this_process

    apply_to_this_process()

    context = Context()
    rclpy.init(args=list(args), context=context, signal_handler_options=SignalHandlerOptions.NO)
    try:
        with stop_on_signals() as stop:
            yield context, stop
    finally:
        if context.ok():
            rclpy.shutdown(context=context)


#: ``--discovery`` values and the ``ROS_AUTOMATIC_DISCOVERY_RANGE`` each sets. ``peers``: no
#: multicast; unicast discovery of the ``ROS_STATIC_PEERS`` hosts (``--peers``) and of this
#: host. (Not ``OFF``: rmw_fastrtps then ignores the static peers — verified across a veth
#: pair, tests/nodes/test_multihost.py.)
DISCOVERY_RANGES = {"subnet": "SUBNET", "localhost": "LOCALHOST", "peers": "LOCALHOST"}
#: The private domains a run picks from when ``ROS_DOMAIN_ID`` is not set (never 0, the
#: domain every stock ROS 2 process joins; 232 is the last Fast DDS's port mapping allows).
PRIVATE_DOMAINS = range(1, 233)
_DOMAIN_GAIN = 250  # the DDS port mapping: domain d uses DDS_PORT_BASE + 250 d + ...


def domains_in_use() -> set[int]:
    """The ROS domains with a DDS participant on this host: those whose UDP ports (the DDS
    port mapping, 250 per domain from 7400) a process has bound (``/proc/net/udp*``; empty
    where that cannot be read)."""
    from .dds_memory import DDS_PORT_BASE, bound_udp_ports

    top = DDS_PORT_BASE + _DOMAIN_GAIN * PRIVATE_DOMAINS.stop
    return {(port - DDS_PORT_BASE) // _DOMAIN_GAIN for port, _ in bound_udp_ports()
            if DDS_PORT_BASE <= port < top}


def private_domain() -> int:
    """A domain of `PRIVATE_DOMAINS` chosen at random among those no participant on this
    host uses (any of them when all are taken): not guessable from the process id."""
    used = domains_in_use()
    free = [d for d in PRIVATE_DOMAINS if d not in used]
    return secrets.choice(free or list(PRIVATE_DOMAINS))


def loop_environment(base: dict[str, str], *, domain: int | None = None,
                     discovery: str | None = None, peers: Sequence[str] = ()
                     ) -> dict[str, str]:
    """The ROS environment of a loop run: ``base`` with its domain and discovery settled.

    Isolation by default: without an explicit ``domain`` or a ``ROS_DOMAIN_ID`` in ``base``
    the run gets a private domain (`private_domain`: a free one, at random); without an
    explicit ``discovery`` or ``ROS_AUTOMATIC_DISCOVERY_RANGE`` in ``base`` discovery stays
    on this host (``LOCALHOST``). Settings the user exported are honoured, as ROS users
    expect. ``peers`` (host names or addresses) become ``ROS_STATIC_PEERS`` and imply
    ``discovery="peers"`` unless another range is given.

    Raises:
        ValueError: a domain outside 0..232 or an unknown discovery value.
    """
    env = dict(base)
    if domain is not None:
        if not 0 <= domain <= 232:
            msg = f"--domain {domain}: a ROS domain id is 0..232 (Fast DDS port mapping)"
            raise ValueError(msg)
        env["ROS_DOMAIN_ID"] = str(domain)
    elif not env.get("ROS_DOMAIN_ID"):
        env["ROS_DOMAIN_ID"] = str(private_domain())
    if discovery is None and peers:
        discovery = "peers"
    if discovery is not None:
        if discovery not in DISCOVERY_RANGES:
            msg = (f"--discovery {discovery!r}: expected one of "
                   f"{', '.join(DISCOVERY_RANGES)}")
            raise ValueError(msg)
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = DISCOVERY_RANGES[discovery]
    elif not env.get("ROS_AUTOMATIC_DISCOVERY_RANGE"):
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if peers:
        env["ROS_STATIC_PEERS"] = ";".join(peers)
    return env
