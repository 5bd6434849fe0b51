"""Real-time scheduling of a loop process: SCHED_FIFO at a chosen priority.

On a machine whose cores are shared with other work, the loop's latency is mostly waiting to be
scheduled: a node whose message has arrived waits behind whatever else holds the core. With
``SCHED_FIFO`` the node's threads (the DDS threads it starts afterwards inherit the policy)
preempt every normal process the moment they become ready. This is what ROS 2 control
deployments do for their control loops. Linux's real-time throttling
(``/proc/sys/kernel/sched_rt_runtime_us``, by default 95 % of each second) keeps a runaway
real-time process from locking the machine up.

Allowed for a process with ``CAP_SYS_NICE`` (root in most containers) or an ``RLIMIT_RTPRIO``
(``ulimit -r``) of at least the priority; otherwise `realtime_priority` raises
`SchedulingError` naming both remedies: a requested priority is never silently dropped.
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Iterator
from pathlib import Path

from blade_ros.errors import BladeRosError

__all__ = ["RT_PRIORITY_ENV", "SchedulingError", "current_priority", "priority_from_env",
           "realtime_priority"]

#: Environment variable giving a loop process's SCHED_FIFO priority (unset or 0: the
#: default scheduler). ``blade loop --rt-priority`` sets it for the node processes.
RT_PRIORITY_ENV = "BLADE_RT_PRIORITY"


class SchedulingError(BladeRosError, RuntimeError):
    """The requested real-time priority is invalid or not permitted (the message says why)."""


def priority_from_env() -> int:
    """``$BLADE_RT_PRIORITY`` as an integer (0 when unset or empty).

    Raises:
        SchedulingError: not an integer.
    """
    text = os.environ.get(RT_PRIORITY_ENV, "").strip()
    if not text:
        return 0
    try:
        return int(text)
    except ValueError:
        msg = f"${RT_PRIORITY_ENV}={text!r}: expected an integer SCHED_FIFO priority (0: off)"
        raise SchedulingError(msg) from None


def current_priority() -> int:
    """The calling thread's SCHED_FIFO priority (0 under any other policy)."""
    if os.sched_getscheduler(0) != os.SCHED_FIFO:
        return 0
    return int(os.sched_getparam(0).sched_priority)


def _threads() -> list[int]:
    """Thread ids of this process (Linux /proc), the calling thread first."""
    own = threading.get_native_id()
    try:
        tids = [int(t.name) for t in Path("/proc/self/task").iterdir()]
    except OSError:
        tids = []
    return [own] + [t for t in tids if t != own]


@contextlib.contextmanager
def realtime_priority(priority: int | None = None) -> Iterator[int]:
    """Run this process under SCHED_FIFO at ``priority`` inside the block: every thread it
    has (libraries start some at import) and every thread started there (they inherit the
    policy), restoring each thread's previous policy afterwards.

    Args:
        priority: 1 .. ``sched_get_priority_max(SCHED_FIFO)`` (99 on Linux); 0: no change;
            None: `priority_from_env`.

    Yields:
        the priority in effect (0: the default scheduler).

    Raises:
        SchedulingError: out of range, or the kernel refused it.
    """
    prio = priority_from_env() if priority is None else int(priority)
    if prio == 0:
        yield 0
        return
    lo = os.sched_get_priority_min(os.SCHED_FIFO)
    hi = os.sched_get_priority_max(os.SCHED_FIFO)
    if not lo <= prio <= hi:
        msg = f"real-time priority {prio}: expected {lo}..{hi} (SCHED_FIFO) or 0 (off)"
        raise SchedulingError(msg)
    changed: list[tuple[int, int, os.sched_param]] = []
    try:
        for tid in _threads():
            try:
                old = (os.sched_getscheduler(tid), os.sched_getparam(tid))
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(prio))
            except ProcessLookupError:  # a thread that has just ended
                continue
            changed.append((tid, *old))
    except PermissionError:
        _restore(changed)
        msg = (f"SCHED_FIFO priority {prio} refused by the kernel: the process needs "
               f"CAP_SYS_NICE (e.g. root) or an RLIMIT_RTPRIO >= {prio} (ulimit -r); "
               f"use priority 0 for the default scheduler")
        raise SchedulingError(msg) from None
    try:
        yield prio
    finally:
        _restore(changed)


def _restore(changed: list[tuple[int, int, os.sched_param]]) -> None:
    for tid, policy, param in changed:
        with contextlib.suppress(ProcessLookupError):
            os.sched_setscheduler(tid, policy, param)
