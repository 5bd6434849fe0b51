"""The Fast DDS setting that keeps a process's memory bounded whatever a peer sends.

rmw_fastrtps (8.4, Jazzy) gives every data reader the history memory policy
PREALLOCATED_WITH_REALLOC, whose payloads grow to the largest sample they held and keep that
size: a peer's oversized messages cost the process their size for good, once per history
slot they passed through (``bench/bench_oversized.py`` measures it). The profiles file
`PROFILES_FILE` (``fastdds_profiles.xml`` beside this module) gives readers the DYNAMIC
policy instead, which frees each payload once its sample is taken, and otherwise what
rmw_fastrtps sets itself; rmw_fastrtps honours it only with ``RMW_FASTRTPS_USE_QOS_FROM_XML=1``
(it then leaves the history memory policy, the publication mode and data sharing to the
profiles).

`dds_memory_environment` adds both variables to an environment unless the user configured
Fast DDS themselves (`USER_SETTINGS`: a profiles file of their own, the XML switch, or a
publication mode, which the XML switch would silently override): their settings are
honoured, and then the readers' memory is theirs to bound.
`blade_bringup.processes.child_environment` applies it to the node processes' environment,
`apply_to_this_process` to this process's before rclpy starts DDS in it
(`blade_ros.session.ros_session`: the nodes however started, ``ros2 run`` included, the
recorder, replay; `blade_bringup.run_in_process` in a process that has not imported rclpy
yet, as ``blade loop --in-process``).

Fast DDS reads the profiles file once per process, when the process's first participant is
created; rmw_fastrtps reads the switch at every participant. The switch without the profiles
loaded would give every endpoint Fast DDS's own default (PREALLOCATED at the type's size:
no loop message fits), so `apply_to_this_process` changes nothing in a process that already
has a DDS participant (`has_participant`).
"""

from __future__ import annotations

import os
import sys
from collections.abc import MutableMapping
from pathlib import Path

__all__ = ["DDS_PORT_BASE", "PROFILES_ENV", "PROFILES_FILE", "QOS_FROM_XML_ENV", "USER_SETTINGS",
           "apply_to_this_process", "bound_udp_ports", "dds_memory_environment",
           "has_participant"]

#: Fast DDS's variable naming an XML profiles file.
PROFILES_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"
#: rmw_fastrtps's switch: "1" takes the history memory policy, publication mode and data
#: sharing from the profiles instead of setting them itself.
QOS_FROM_XML_ENV = "RMW_FASTRTPS_USE_QOS_FROM_XML"
#: The project's profiles (readers: DYNAMIC).
PROFILES_FILE = Path(__file__).with_name("fastdds_profiles.xml")
#: Variables that mean the user configured Fast DDS: any of them set, nothing is changed.
USER_SETTINGS = (PROFILES_ENV, QOS_FROM_XML_ENV, "RMW_FASTRTPS_PUBLICATION_MODE")


def dds_memory_environment(env: MutableMapping[str, str]) -> bool:
    """Set `PROFILES_ENV` to `PROFILES_FILE` and `QOS_FROM_XML_ENV` to ``1`` in ``env`` (e.g.
    ``os.environ`` before rclpy starts, or a child's environment) unless one of
    `USER_SETTINGS` is there already; whether it set them."""
    if any(v in env for v in USER_SETTINGS):
        return False
    env[PROFILES_ENV] = str(PROFILES_FILE)
    env[QOS_FROM_XML_ENV] = "1"
    return True


#: The first UDP port of the DDS port mapping (domain 0's discovery multicast port).
DDS_PORT_BASE = 7400


def has_participant() -> bool:
    """Whether this process holds what a Fast DDS participant opens (Linux /proc): a UDP
    socket on a port of the DDS mapping (>= 7400) or a Fast DDS shared-memory file
    (``/dev/shm/fastrtps_*``, ``/dev/shm/fast_datasharing*``). True when /proc cannot be
    read (assume the worst)."""
    sockets: set[str] = set()
    try:
        for fd in os.scandir("/proc/self/fd"):
            try:
                target = os.readlink(fd.path)
            except OSError:
                continue
            if target.startswith("socket:["):
                sockets.add(target[8:-1])
            elif target.startswith(("/dev/shm/fastrtps_", "/dev/shm/fast_datasharing")):
                return True
    except OSError:
        return True
    if not sockets:
        return False
    return any(port >= DDS_PORT_BASE and inode in sockets for port, inode in bound_udp_ports())


def bound_udp_ports() -> list[tuple[int, str]]:
    """(local port, socket inode) of every UDP socket on this host (``/proc/net/udp`` and
    ``udp6``; empty where they cannot be read)."""
    out = []
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            rows = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for row in rows:
            fields = row.split()
            if len(fields) > 9 and ":" in fields[1]:
                out.append((int(fields[1].rsplit(":", 1)[1], 16), fields[9]))
    return out


def apply_to_this_process(*, fresh_only: bool = False) -> bool:
    """`dds_memory_environment` on ``os.environ``, unless this process has a DDS participant
    already (`has_participant`: then the profiles could not be loaded any more) or, with
    ``fresh_only``, has imported rclpy at all (a participant may have come and gone: its
    profiles were read then); whether it set them. Call it before rclpy creates the
    process's first node: at the entry point of a process (`blade_ros.session.ros_session`),
    or ``fresh_only`` where the process may have run other ROS code before (the in-process
    loop)."""
    if (fresh_only and "rclpy" in sys.modules) or has_participant():
        return False
    return dds_memory_environment(os.environ)

