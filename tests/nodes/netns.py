"""Two "hosts" on one machine for the multi-host tests: two network namespaces joined by a
veth pair (root and iproute2's ``ip`` needed; `unavailable` says why not).

`HostPair` creates ``blade-mh<pid>-a`` and ``blade-mh<pid>-b`` (the pid keeps parallel test
sessions apart; namespaces of a session that died are deleted before creating), one veth end
in each with ``10.77.0.1/24`` and ``10.77.0.2/24``, ``lo`` up in both, and deletes them again
(deleting a namespace destroys its veth end, and with it the pair). A process runs on a host
through its `Host.prefix` (``ip netns exec NAME``: iproute2 execs the command in place — same
pid, same process group, ``PR_SET_PDEATHSIG`` kept — so `blade_bringup.processes` signals the
node itself). `HostPair.link_down` / `HostPair.link_up` cut and restore the link (this kernel
has no netem).

The neighbour (ARP) entries are pinned (``nud permanent``) and pinned again after each
``link_up``: an administratively downed veth end loses its neighbour entries, even permanent
ones, and a neighbour left unresolved holds the first packets back until the next ARP retry
(``retrans_time``, 1 s). Pinned, the link carries data as soon as it is up, so what a test
measures after ``link_up`` is the loop's own recovery, not ARP's.

Run as a module, it is the tiny talker / listener of the discovery test:
``python -m tests.nodes.netns talk|listen SECONDS [ENOUGH]`` (a ``std_msgs/Int64`` every
10 ms on ``netns_probe``; see `_probe`).
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
import subprocess
import sys
import time

__all__ = ["SUBNET", "Host", "HostPair", "NetnsError", "unavailable"]

#: The /24 the two hosts share.
SUBNET = "10.77.0"
_PREFIX = "blade-mh"
_NAME = re.compile(rf"^{_PREFIX}(\d+)-[ab]$")


class NetnsError(RuntimeError):
    """An ``ip`` command failed (its command line and stderr are in the message)."""


def unavailable() -> str | None:
    """Why this machine cannot run the multi-host tests (None: it can, or it is worth trying:
    creating the namespaces may still fail, e.g. in a container without CAP_SYS_ADMIN)."""
    if shutil.which("ip") is None:
        return "iproute2's ip command is missing"
    if os.geteuid() != 0:
        return "network namespaces and veth pairs need root"
    return None


def ip(*args: str, check: bool = True) -> str:
    """Run ``ip ARGS``; its stdout.

    Raises:
        NetnsError: it failed and ``check`` is set.
    """
    res = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30,
                         check=False)
    if check and res.returncode != 0:
        msg = f"ip {' '.join(args)}: {res.stderr.strip() or f'exit code {res.returncode}'}"
        raise NetnsError(msg)
    return res.stdout


@dataclasses.dataclass(frozen=True)
class Host:
    """One end of the link.

    Attributes:
        netns: its network namespace.
        veth: its end of the veth pair.
        address: its IPv4 address (on ``veth``).
    """

    netns: str
    veth: str
    address: str

    def prefix(self) -> list[str]:
        """The command prefix that runs a process on this host (`LoopConfig.launch_prefix`)."""
        return ["ip", "netns", "exec", self.netns]

    def mac(self) -> str:
        """The MAC address of its veth end."""
        out = ip("-n", self.netns, "-o", "link", "show", self.veth)
        found = re.search(r"link/ether ([0-9a-f:]+)", out)
        if found is None:
            msg = f"no MAC address for {self.veth} in {self.netns}: {out.strip()}"
            raise NetnsError(msg)
        return found.group(1)

    def pids(self) -> list[int]:
        """The processes running in its namespace."""
        return [int(p) for p in ip("netns", "pids", self.netns, check=False).split()]


class HostPair:
    """Hosts `a` and `b` joined by a veth pair (see the module docstring); a context manager
    (`create` on entry, `delete` on exit, whatever happened)."""

    def __init__(self, tag: int | None = None) -> None:
        tag = os.getpid() if tag is None else tag
        self.a = Host(f"{_PREFIX}{tag}-a", f"bmh{tag}a", f"{SUBNET}.1")
        self.b = Host(f"{_PREFIX}{tag}-b", f"bmh{tag}b", f"{SUBNET}.2")
        self.link_changes: list[tuple[str, float, float]] = []  # (up|down, start, end) wall

    def __enter__(self) -> HostPair:
        self.create()
        return self

    def __exit__(self, *exc: object) -> None:
        self.delete()

    def create(self) -> None:
        """Delete leftovers (these names, and namespaces of dead sessions), then create the
        namespaces, the veth pair, the addresses, and bring everything up.

        Raises:
            NetnsError: an ``ip`` command failed (what was created is deleted again).
        """
        self.delete()
        _delete_stale()
        a, b = self.a, self.b
        try:
            ip("netns", "add", a.netns)
            ip("netns", "add", b.netns)
            ip("link", "add", a.veth, "netns", a.netns, "type", "veth", "peer", "name", b.veth,
               "netns", b.netns)
            for h in (a, b):
                ip("-n", h.netns, "addr", "add", f"{h.address}/24", "dev", h.veth)
                ip("-n", h.netns, "link", "set", "lo", "up")
                ip("-n", h.netns, "link", "set", h.veth, "up")
            self.pin_neighbours()
        except NetnsError:
            self.delete()
            raise

    def delete(self) -> None:
        """Delete both namespaces (and so the veth pair) if they exist; never raises."""
        for h in (self.a, self.b):
            ip("netns", "delete", h.netns, check=False)

    def pin_neighbours(self) -> None:
        """Pin each end's neighbour entry for the other (see the module docstring)."""
        for h, other in ((self.a, self.b), (self.b, self.a)):
            ip("-n", h.netns, "neigh", "replace", other.address, "lladdr", other.mac(), "dev",
               h.veth, "nud", "permanent")

    def link_down(self) -> tuple[float, float]:
        """Cut the link (``ip link set`` a's end ``down``); the wall-clock times (s) the
        command started and returned: the link went down in between."""
        t0 = time.time()
        ip("-n", self.a.netns, "link", "set", self.a.veth, "down")
        out = (t0, time.time())
        self.link_changes.append(("down", *out))
        return out

    def link_up(self) -> tuple[float, float]:
        """Restore the link (a's end ``up``, neighbours pinned again); the wall-clock times
        (s) the command started and the link was usable."""
        t0 = time.time()
        ip("-n", self.a.netns, "link", "set", self.a.veth, "up")
        self.pin_neighbours()
        out = (t0, time.time())
        self.link_changes.append(("up", *out))
        return out


def _delete_stale() -> None:
    """Delete the namespaces of test sessions whose process is gone."""
    for line in ip("netns", "list", check=False).splitlines():
        name = line.split()[0] if line.split() else ""
        found = _NAME.match(name)
        if found is None:
            continue
        pid = int(found.group(1))
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            ip("netns", "delete", name, check=False)
        except PermissionError:  # alive, another user's
            continue


def _probe(role: str, seconds: float, enough: int = 0) -> None:
    """The talker or listener of the discovery test (see the module docstring): the talker
    prints ``{"ready": true}`` once it publishes; the listener stops after ``seconds`` or
    after ``enough`` messages (0: never early) and prints ``{"received": N, "first_s": T}``
    (T: seconds from its start to the first message, None if none came)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Int64  # type: ignore[import-untyped]

    rclpy.init()
    node = rclpy.create_node(f"netns_{role}")
    qos = QoSProfile(depth=10,  # type: ignore[no-untyped-call]
                     reliability=ReliabilityPolicy.BEST_EFFORT)
    start = time.monotonic()
    received: list[float] = []
    if role == "talk":
        pub = node.create_publisher(Int64, "netns_probe", qos)
        count = [0]

        def tick() -> None:
            count[0] += 1
            pub.publish(Int64(data=count[0]))

        node.create_timer(0.01, tick)
        print(json.dumps({"ready": True}), flush=True)
    else:
        def on_message(_msg: Int64) -> None:
            received.append(time.monotonic() - start)

        node.create_subscription(Int64, "netns_probe", on_message, qos)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    end = start + seconds
    while time.monotonic() < end and not (enough and len(received) >= enough):
        executor.spin_once(timeout_sec=0.05)
    if role == "listen":
        print(json.dumps({"received": len(received),
                          "first_s": round(received[0], 3) if received else None}), flush=True)
    os._exit(0)  # a probe: no rclpy teardown needed


if __name__ == "__main__":
    _probe(sys.argv[1], float(sys.argv[2]), int(sys.argv[3]) if len(sys.argv) > 3 else 0)
