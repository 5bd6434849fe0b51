"""What a peer may change in a running loop: nothing through the parameter services (every
set refused and counted, the run DEGRADED naming the nodes), and a tripped stability monitor
re-arms only on the operator's authenticated request (`blade rearm --key`), counted and
named in the verdict. Real processes: the loop (`run_processes`), a keyless peer
(`tests.nodes.peer`) and `blade rearm`."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from blade_bringup import LoopConfig, run_processes
from blade_node_base.auth import write_key

from ..commands import BLADE

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.slow
@pytest.mark.multiprocess
def test_parameters_are_read_only_and_only_the_operator_rearms(atr_design_file_paper: Path,
                                                               tmp_path: Path) -> None:
    key = write_key(tmp_path / "loop.key")
    # the paper's controller on the full plant at zeta_s = 0 grows: the monitor trips within
    # ~2 s of loop time, again after a re-arm
    cfg = LoopConfig(str(atr_design_file_paper), duration=20.0, seed=1, log_level="warn",
                     key_file=str(key), sim={"allow_unstable": True})
    found: dict[str, object] = {}

    def peer_and_operator() -> None:
        peer = subprocess.Popen([sys.executable, "-m", "tests.nodes.peer", "--seconds", "15"],
                                cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
        answers = []
        end = time.monotonic() + 60
        while time.monotonic() < end:  # until the monitor has tripped and is re-armed
            res = subprocess.run([BLADE, "rearm", "--key", str(key), "--timeout", "5"],
                                 capture_output=True, text=True, timeout=60, check=False)
            answers.append((res.returncode, res.stdout.strip(), res.stderr[-300:]))
            if res.returncode == 0:
                break
            time.sleep(0.5)
        out, err = peer.communicate(timeout=60)
        found.update(peer=json.loads(out.strip().splitlines()[-1]) if out.strip() else err,
                     answers=answers)

    helper = threading.Thread(target=peer_and_operator)
    helper.start()
    try:
        summary = run_processes(cfg)
    finally:
        helper.join(timeout=120)
    peer, answers = found["peer"], found["answers"]
    print(f"\npeer: {peer}\nrearm answers: {answers}")
    assert isinstance(peer, dict), peer
    assert isinstance(answers, list)
    for name in ("blade_sim", "estimator", "lqr"):
        assert peer[name]["declared"] >= 15  # type: ignore[index]
        assert peer[name]["tried"] > peer[name]["declared"]  # type: ignore[index]
        assert peer[name]["succeeded"] == 0  # type: ignore[index]
    assert answers[-1][0] == 0
    assert "rearm: done" in answers[-1][1]
    lqr = summary.lqr
    assert lqr is not None
    assert lqr["operator_requests"] == {"rearm": 1}
    assert len(lqr["monitor_rearm_steps"]) == 1  # the operator's, none from the peer
    assert lqr["monitor_trips"] >= 1
    for c in (summary.sim, summary.estimator, lqr):
        assert c is not None
        assert c["rejected"].get("parameter_set", 0) > 0
    verdict, reasons = summary.verdict()
    assert verdict == "DEGRADED"
    assert any("parameter changes refused" in r for r in reasons)
    assert any("re-armed by an operator" in r for r in reasons)


def test_a_set_parameters_call_is_refused_and_counted(context: object,
                                                      atr_design_file_default: Path) -> None:
    """In one process (the fast twin of the test above): every parameter of a running node,
    and use_sim_time, refuse a set with a reason; each attempt is a hostile rejection."""
    from rclpy.parameter import Parameter

    from lqr_node.node import LqrNode

    node = LqrNode(context, parameter_overrides=[
        Parameter(k, value=v)  # type: ignore[no-untyped-call]
        for k, v in {"design_file": str(atr_design_file_default), "authenticate": False}.items()])
    try:
        names = [*node.values, "use_sim_time"]
        params = [Parameter(n, value=node.get_parameter(n).value)  # type: ignore[no-untyped-call]
                  for n in names]
        results = node.set_parameters(params)
        assert [r.successful for r in results] == [False] * len(names)
        assert all(r.reason for r in results)
        assert node.rejections.counts == {"parameter_set": len(names)}
        assert node.status()[0] == 2  # ERROR: someone tries to change a running loop
    finally:
        node.destroy_node()


def test_a_replayed_or_unsigned_request_is_refused() -> None:
    """The request guard: each request at most once (a replay of captured bytes is refused)
    and only while fresh."""
    from blade_node_base.auth import RequestGuard

    g = RequestGuard(window=30.0)
    now = 1_000 * 10**9
    assert g.admit(5, now, now) == ""
    assert "replay" in g.admit(5, now, now)
    assert "replay" in g.admit(4, now, now)
    assert "from this node's clock" in g.admit(6, now - 31 * 10**9, now)
    assert g.admit(7, now - 29 * 10**9, now) == ""
