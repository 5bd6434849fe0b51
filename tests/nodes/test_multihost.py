"""Multi-host runs: the plant on one "host", the estimator and the LQR on another — two network
namespaces joined by a veth pair (`tests.nodes.netns`), discovery by static peers with
multicast off — started by the project's own runner (`blade_bringup.processes.run_processes`
with ``LoopConfig.launch_prefix`` and ``LoopConfig.node_env``).

- The discovery recipe: which ``ROS_AUTOMATIC_DISCOVERY_RANGE`` / ``ROS_STATIC_PEERS``
  combinations find a participant across the link (Jazzy's rmw_fastrtps).
- Realtime (a d = 2 design, `atr_design_file_d2_zs008`), the link cut for 2 s and restored:
  the LQR's watchdog and the plant's safe state trip, the loop resumes within 1 s of the
  link's return, every process ends, and the verdict says what happened.
- Lockstep across the link: every step, and the numbers of run_direct.

Root and iproute2's ``ip`` are needed (skipped otherwise, with the reason). Domains 200-219.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from blade_bringup.config import LoopConfig
from blade_bringup.processes import run_processes
from blade_bringup.summary import LoopSummary
from blade_loop.realtime import CATCH_UP_STEPS
from blade_ros.session import loop_environment
from lqr_node.node import LQR_PARAMETERS

from ..rosenv import fifo_allowed
from . import netns
from .helpers import reference_in_child

_SKIP = netns.unavailable()
pytestmark = [pytest.mark.multiprocess,
              pytest.mark.skipif(_SKIP is not None, reason=f"multi-host tests: {_SKIP}")]

#: The domain of this session's multi-host runs (200-219; the namespaces' own network stacks
#: keep them apart from every other run on the machine anyway).
DOMAIN = 200 + os.getpid() % 17
ROS_KEYS = ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS")
#: Seconds a listener of the discovery test waits for messages (its first message came
#: 0.003-2.7 s after it started, on a busy machine).
LISTEN = 8.0
#: The realtime cut: this long after the plant starts stepping, for this long (s).
CUT_AT = 2.5
CUT_LENGTH = 2.0
#: Simulated (= wall) seconds of the realtime run: 2.5 s after the link's return.
DURATION = 7.0
#: The loop must be closed again this soon after the link's return (s).
RESUME_MAX = 1.0
#: The LQR's realtime watchdog decides at most this many steps per timer tick.
CATCH_UP = CATCH_UP_STEPS
#: SCHED_FIFO priority of the realtime run's nodes when this process may use it. Measured
#: across the link on these 2-core machines (three-node, realtime): with it 99.7 % of the
#: commands arrive within 2 periods, without it 88-96 % within 8 (and the stability monitor
#: tripped in 3 of 3 runs of the d = 2 design); within 1 period 17-65 % with it, 0.2-24 %
#: without — too few for a d = 1 design (`atr_design_file_d2_zs008`).
RT_PRIORITY = 50
_LOG_LINE = re.compile(r"^\[(\w+)\] \[(\d+\.\d+)\] \[[^\]]+\]: (.*)$")
_REPO = Path(__file__).resolve().parents[2]


#: The realtime run's design is `atr_design_file_d2_zs008` (tests/conftest.py): delay-aware
#: with d = 2 (zeta_s = 0.008). Three nodes across the link deliver 17-65 % of the commands
#: within one period, so a d = 1 design runs with a step more delay than it was designed for
#: and grows until the actuators saturate (measured: sensor RMS 20 x run_direct's, the LQR
#: voltage-limited 52357 times and the plant clamping 227 times in 2.5 s; the stability
#: monitor saw a ratio of 1.4 only, its reference learnt while the loop was already
#: growing); with d = 2 (99.7 % within two periods) the loop stays at run_direct's level.


@pytest.fixture
def hosts() -> Iterator[netns.HostPair]:
    """Hosts a (10.77.0.1) and b (10.77.0.2), deleted afterwards whatever happened."""
    pair = netns.HostPair()
    try:
        pair.create()
    except netns.NetnsError as exc:
        pytest.skip(f"cannot create the network namespaces: {exc}")
    try:
        yield pair
    finally:
        pair.delete()


def host_environment(peer: netns.Host, domain: int = DOMAIN) -> dict[str, str]:
    """The ROS environment of a node whose peer host is ``peer``: the verified recipe,
    ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (no multicast) plus ``ROS_STATIC_PEERS``
    (``OFF`` would disable discovery altogether, static peers included)."""
    env = loop_environment({}, domain=domain, discovery="localhost", peers=[peer.address])
    return {k: env[k] for k in ROS_KEYS}


def across(hosts: netns.HostPair) -> dict[str, Any]:
    """The ``LoopConfig`` fields of the split: the plant on host a, estimator and LQR on b."""
    a, b = hosts.a, hosts.b
    return {"launch_prefix": {"blade_sim": a.prefix(), "estimator": b.prefix(),
                              "lqr": b.prefix()},
            "node_env": {"blade_sim": host_environment(b), "estimator": host_environment(a),
                         "lqr": host_environment(a)}}


def log_lines(path: Path) -> list[tuple[float, str]]:
    """(wall-clock time in s, message) of each line of a node's log."""
    out = []
    for line in path.read_text(errors="replace").splitlines():
        m = _LOG_LINE.match(line)
        if m:
            out.append((float(m.group(2)), m.group(3)))
    return out


def processes_with(marker: str) -> list[int]:
    """The live processes whose command line contains ``marker``."""
    pids = []
    for p in Path("/proc").iterdir():
        if not p.name.isdigit():
            continue
        try:
            cmd = (p / "cmdline").read_bytes()
        except OSError:
            continue
        if marker.encode() in cmd:
            pids.append(int(p.name))
    return pids


class LinkCutter(threading.Thread):
    """Cuts the link ``at`` seconds after the plant starts stepping (its ready file) for
    ``length`` seconds; the link is always restored (`finish`)."""

    def __init__(self, hosts: netns.HostPair, ready: Path, at: float, length: float) -> None:
        super().__init__(name="link-cutter", daemon=True)
        self.hosts, self.ready, self.at, self.length = hosts, ready, at, length
        self.stop = threading.Event()
        self.down: tuple[float, float] | None = None
        self.up: tuple[float, float] | None = None
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            while not self.ready.exists():
                if self.stop.wait(0.005):
                    return
            if self.stop.wait(self.at):
                return
            self.down = self.hosts.link_down()
            self.stop.wait(self.length)
            self.up = self.hosts.link_up()
        except (netns.NetnsError, OSError) as exc:
            self.error = exc
        finally:
            if self.down is not None and self.up is None:
                try:
                    self.up = self.hosts.link_up()
                except netns.NetnsError as exc:
                    self.error = exc

    def finish(self) -> None:
        """Stop waiting, restore the link if it is down, join."""
        self.stop.set()
        self.join(timeout=30)
        assert not self.is_alive(), "the link cutter did not finish"


def _cut_figures(summary: LoopSummary, wd: Path, cut: LinkCutter) -> dict[str, Any]:
    """What the realtime cut did, from the counters, the node logs and the cutter's times."""
    assert cut.down is not None, "the link was not cut"
    assert cut.up is not None, "the link was not restored"
    sim, est, lqr = summary.sim, summary.estimator, summary.lqr
    assert est is not None
    assert lqr is not None
    dt = 1e-3
    plant_log = log_lines(wd / "blade_sim.log")
    lqr_log = log_lines(wd / "lqr.log")
    # the plant's step at a wall-clock time: step 0 runs one period after its "starting" line
    t_start = next(t for t, m in plant_log if m.startswith("starting:"))

    def plant_step(t: float) -> int:
        return int((t - t_start) / dt) - 1

    k_down, k_up = plant_step(cut.down[0]), plant_step(cut.up[0])
    # the watchdog trip of the cut: the longest trip that starts around the cut
    pairs = [(t, r) for t, r in zip(lqr["trip_steps"], lqr["recover_steps"], strict=False)
             if k_down - 50 <= t <= k_up]
    assert pairs, (f"no LQR watchdog trip around the cut (plant steps {k_down}..{k_up}): "
                   f"trips {lqr['trip_steps']}, recoveries {lqr['recover_steps']}")
    trip, recover = max(pairs, key=lambda p: p[1] - p[0])
    trip_at, last = next((t, int(m.group(1))) for t, line in lqr_log
                         if (m := re.match(rf"watchdog tripped at step {trip}: no estimate "
                                           r"since step (\d+)", line)))
    recovered_at = next(t for t, line in lqr_log
                        if line.startswith(f"watchdog recovered at step {recover}:"))
    safe = [(t, m) for t, m in plant_log
            if cut.down[0] <= t <= cut.up[0] and m.startswith("no fresh command")]
    back = [(t, m) for t, m in plant_log
            if t >= cut.up[0] and m.startswith("commands are back")]
    return {
        "trip_step": trip, "last_estimate": last, "trip_delay_periods": trip - last,
        # wall clock: the trip against the plant's nominal time of the last estimated step
        "trip_delay_wall_ms": 1e3 * (trip_at - t_start - (last + 1) * dt),
        "recover_step": recover, "plant_step_at_link_up": k_up,
        "resume_ms": 1e3 * dt * (recover - k_up),
        # skipped periods (the plant moved its time grid) make the wall-clock step too high
        "resume_bound_ms": 1e3 * dt * (recover - k_up + sim["skipped_periods"]),
        "resume_wall_ms": 1e3 * (recovered_at - cut.up[0]),
        "plant_safe_at_cut": [m for _, m in safe[:1]],
        "plant_back_after_up_ms": 1e3 * (back[0][0] - cut.up[0]) if back else None,
        "link_down_ms": 1e3 * (cut.down[1] - cut.down[0]),
        "link_up_ms": 1e3 * (cut.up[1] - cut.up[0]),
        "steps": sim["steps"], "safe_trips": sim["safe_trips"], "safe_steps": sim["safe_steps"],
        "skipped_periods": sim["skipped_periods"], "on_time": sim["on_time_fraction"],
        "watchdog_trips": lqr["watchdog_trips"], "lqr_resyncs": lqr["resyncs"],
        "estimator_resyncs": est["resyncs"], "estimator_restarts": est["restarts"],
        "monitor_trip_step": lqr["monitor_trip_step"],
    }


# slow since the default run's 6 min budget; covered there by
# test_lockstep_across_hosts_is_run_direct (its peers find each other the same way)
@pytest.mark.slow
def test_static_peers_find_each_other_across_the_link(hosts: netns.HostPair) -> None:
    """Jazzy's rmw_fastrtps, a talker on host a and a listener on b (each pair in its own
    domain, all at once; the listeners start once the talkers publish and listen for
    `LISTEN` s): LOCALHOST + ROS_STATIC_PEERS (the other host's address) discovers across
    the link; OFF + ROS_STATIC_PEERS does not (OFF disables discovery, static peers
    included); LOCALHOST alone does not (no multicast)."""
    a, b = hosts.a, hosts.b
    cases = {"LOCALHOST+peers": ("LOCALHOST", True, True), "OFF+peers": ("OFF", True, False),
             "LOCALHOST alone": ("LOCALHOST", False, False)}

    def probe(i: int, rng: str, peers: bool, host: netns.Host, peer: netns.Host,
              *args: str) -> subprocess.Popen[str]:
        env = {k: v for k, v in os.environ.items() if k not in ROS_KEYS}
        env.update(ROS_DOMAIN_ID=str(DOMAIN + i), ROS_AUTOMATIC_DISCOVERY_RANGE=rng,
                   **({"ROS_STATIC_PEERS": peer.address} if peers else {}))
        return subprocess.Popen([*host.prefix(), sys.executable, "-m", "tests.nodes.netns",
                                 *args], cwd=_REPO, env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)

    procs: list[subprocess.Popen[str]] = []
    results: dict[str, dict[str, Any]] = {}
    try:
        talkers = [probe(i, rng, peers, a, b, "talk", "120")
                   for i, (rng, peers, _) in enumerate(cases.values())]
        procs += talkers
        for t in talkers:
            assert t.stdout is not None
            assert json.loads(t.stdout.readline() or "{}").get("ready"), t.stderr
        listeners = {name: probe(i, rng, peers, b, a, "listen", str(LISTEN), "50")
                     for i, (name, (rng, peers, _)) in enumerate(cases.items())}
        procs += listeners.values()
        for name, p in listeners.items():
            out, err = p.communicate(timeout=60)
            assert p.returncode == 0, err
            results[name] = json.loads(out.strip().splitlines()[-1])
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.wait()
    print(f"\nacross the link (50 messages are enough): {results}")
    for name, (_, _, discovers) in cases.items():
        if discovers:
            assert results[name]["received"] >= 50, (name, results)
        else:
            assert results[name]["received"] == 0, (name, results)


# slow since the default run's 6 min budget; covered there by the link itself:
# test_lockstep_across_hosts_is_run_direct; the watchdog's trip: tests/loop
@pytest.mark.slow
def test_link_cut_trips_the_watchdog_and_the_loop_resumes(
        hosts: netns.HostPair, atr_design_file_d2_zs008: Path, tmp_path: Path) -> None:
    """Realtime, three-node, the plant on host a, estimator and LQR on b; the link cut
    for 2 s mid-run (`CUT_AT`).

    (a) the LQR's watchdog trips at the step ``watchdog_periods`` + 1 after the newest
    estimate (+ one catch-up batch of the watchdog's timer: a tick that comes late decides
    the steps since at once, the trip at the first of them) and the plant applies its own
    safe state for the length of the cut; (b) the loop is closed again (the watchdog
    recovered on a fresh estimate) within `RESUME_MAX` of the link's return, the plant's step
    at that moment taken from the wall clock, and the filters resynchronised; (c) every
    process ends and none is left; (d) the verdict is DEGRADED and names the watchdog, the
    safe state and the resynchronisation."""
    rt = RT_PRIORITY if fifo_allowed() else 0
    cfg = LoopConfig(str(atr_design_file_d2_zs008), mode="realtime", duration=DURATION,
                     topology="three-node", rt_priority=rt, timeout=90.0, **across(hosts))
    periods = int(LQR_PARAMETERS["watchdog_periods"].default)  # not set: the default
    cutter = LinkCutter(hosts, tmp_path / "blade_sim.ready", CUT_AT, CUT_LENGTH)
    cutter.start()
    t0 = time.monotonic()
    try:
        summary = run_processes(cfg, str(tmp_path))
    finally:
        cutter.finish()
    ended = time.time()
    wall = time.monotonic() - t0
    assert cutter.error is None, cutter.error
    verdict, reasons = summary.verdict()
    finished = next(t for t, m in log_lines(tmp_path / "blade_sim.log")
                    if m.startswith("finished"))
    on_time = summary.sim["on_time_fraction"]
    print(f"\nlink cut across hosts (SCHED_FIFO {rt}), {wall:.1f} s wall, stop "
          f"{ended - finished:.1f} s, {100 * on_time:.1f} % of the commands on time\n"
          f"verdict {verdict}: {reasons}")
    # (c) nothing hung: all steps, the nodes stopped on SIGINT well within the 15 s grace
    # before SIGKILL, no process left
    assert summary.sim["steps"] == round(DURATION / 1e-3), summary.sim
    assert ended - finished < 10.0
    assert not processes_with(str(tmp_path / "run_params.yaml"))
    assert not hosts.a.pids()
    assert not hosts.b.pids()
    # (d) the summary says what happened
    assert verdict == "DEGRADED"
    text = " ".join(reasons)
    for what in ("watchdog tripped", "safe state", "resynchronised"):
        assert what in text, (what, reasons)
    # (a) and (b) are bounds in periods and wall time: they mean something only when the
    # loop kept its 1 kHz outside the cut (on these VMs a host stall of seconds happens; CI
    # measured 0.1-15 % on time across the veth link on such a host)
    kept = (DURATION - CUT_LENGTH) / DURATION - 0.1
    if on_time < kept:
        pytest.skip(f"the host kept {100 * on_time:.1f} % of the commands on time "
                    f"(< {100 * kept:.0f} %: the rest of the run was late too): the watchdog "
                    "and resume timing bounds are not judged on it; (c) and (d) held")
    fig = _cut_figures(summary, tmp_path, cutter)
    print(json.dumps(fig))
    # (a) the watchdog and the plant's safe state
    assert fig["trip_delay_periods"] <= periods + CATCH_UP, fig
    assert fig["plant_safe_at_cut"], (
        "the plant did not apply its own safe state while the link was down (its commands "
        "aged out of the few it keeps, and the safe state is only checked against a command "
        f"at hand: blade_loop.plant_step PlantStep._safe_state): {fig}")
    assert fig["safe_steps"] >= 0.9 * CUT_LENGTH / 1e-3, fig
    # (b) closed again within RESUME_MAX of the link's return
    assert fig["resume_bound_ms"] <= 1e3 * RESUME_MAX, fig
    assert fig["resume_wall_ms"] <= 1e3 * RESUME_MAX, fig
    assert fig["recover_step"] - fig["trip_step"] >= 0.9 * CUT_LENGTH / 1e-3, fig
    assert fig["estimator_resyncs"] >= 1, fig  # 2000 steps lost > max_step_jump (1000)
    assert fig["estimator_restarts"] >= 1, fig
    if rt:  # closed loop again, not the stability monitor's safe state (see RT_PRIORITY)
        assert fig["monitor_trip_step"] is None, fig


def test_lockstep_across_hosts_is_run_direct(
        hosts: netns.HostPair, atr_design_file_d1_zs008: Path, tmp_path: Path) -> None:
    """Lockstep, three-node, across the link (no cut): every step, an OK verdict, no
    rejection, and run_direct's numbers (node-6 RMS to 1e-12)."""
    steps, seed = 1000, 3
    cfg = LoopConfig(str(atr_design_file_d1_zs008), mode="lockstep", duration=steps * 1e-3,
                     seed=seed, topology="three-node", timeout=120.0, **across(hosts))
    t0 = time.monotonic()
    summary = run_processes(cfg, str(tmp_path))
    print(f"\nlockstep across hosts: {time.monotonic() - t0:.1f} s wall, "
          f"{summary.sim['steps_per_s']:.0f} steps/s, verdict {summary.verdict()}")
    assert summary.verdict() == ("OK", [])
    assert summary.sim["steps"] == steps
    assert all(not c["rejected"] for c in summary.nodes().values())
    assert summary.lqr is not None
    assert summary.lqr["watchdog_trips"] == 0
    assert not processes_with(str(tmp_path / "run_params.yaml"))
    ref = reference_in_child(atr_design_file_d1_zs008, steps, seed, tmp_path / "ref.npz")
    for key in ("F", "M", "V", "Omega"):
        np.testing.assert_allclose(summary.sim["rms"][key], ref[key], rtol=1e-12)
