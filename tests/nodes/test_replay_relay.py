"""Authentic bytes from the wrong writer or the wrong run change nothing: a recording of one
run replayed into the next with the same key (started before and after the loop), and a
keyless relay that re-publishes the loop's own messages while nodes started by hand join.
Every tag is bound to its run and its writer's GID (`blade_node_base.auth`): nothing of
theirs is admitted or pinned, the loop is the undisturbed one bit for bit, and the run says
who was rejected. Real processes throughout."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from blade_bringup import LoopConfig, run_processes
from blade_node_base.auth import write_key

from ..commands import BLADE

REPO = Path(__file__).resolve().parents[2]


def _pins_are_the_loops_own(summary: Any) -> None:
    """Each input is pinned to the loop's writer of it, and none of those is banned."""
    sim, est, lqr = summary.sim, summary.estimator, summary.lqr
    assert sim["pinned_writers"]["actuator_command"] == lqr["writers"]["actuator_command"]
    assert est["pinned_writers"]["sensor_voltages"] == sim["writers"]["sensor_voltages"]
    assert lqr["pinned_writers"]["modal_estimate"] == est["writers"]["modal_estimate"]
    own = {g for c in (sim, est, lqr) for g in c["writers"].values()}
    assert not own & {g for c in (sim, est, lqr) for g in c["banned_writers"]}


@pytest.mark.slow
@pytest.mark.multiprocess
def test_a_recording_replayed_into_the_next_run_with_the_same_key(
        atr_design_file_default: Path, tmp_path: Path) -> None:
    key = write_key(tmp_path / "loop.key")
    bag = tmp_path / "earlier"
    earlier = run_processes(LoopConfig(str(atr_design_file_default), duration=2.0, seed=5,
                                       key_file=str(key), record=str(bag),
                                       record_estimates=True, log_level="warn"))
    assert earlier.verdict()[0] == "OK"
    cfg = LoopConfig(str(atr_design_file_default), duration=2.0, seed=6, key_file=str(key),
                     log_level="warn")
    clean = run_processes(cfg)
    replay = [BLADE, "replay", str(bag), "--rate", "0.5",
              "--topics", "sensor_voltages", "modal_estimate", "actuator_command"]
    before = subprocess.Popen(replay, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                              text=True)  # from before the loop starts to well into it
    after: list[subprocess.Popen[str]] = []

    def later() -> None:
        time.sleep(4.0)  # the loop has started by then
        after.append(subprocess.Popen(replay, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.PIPE, text=True))

    start_later = threading.Thread(target=later)
    start_later.start()
    try:
        attacked = run_processes(cfg)
    finally:
        start_later.join()
        for p in (before, *after):
            p.terminate()
            p.wait(timeout=30)
    s = attacked.sim
    print(f"\nrejected: plant {s['rejected']}, estimator {attacked.estimator['rejected']}, "
          f"lqr {attacked.lqr['rejected']}")
    assert s["steps"] == 2000
    for q in ("F", "M", "V", "Omega"):
        assert s["rms"][q] == clean.sim["rms"][q]  # bit for bit: nothing replayed entered
    _pins_are_the_loops_own(attacked)
    rejected = {r for c in attacked.nodes().values() for r in c["rejected"]}
    assert rejected & {"unauthenticated", "banned_writer"}
    verdict, reasons = attacked.verdict()
    assert verdict == "DEGRADED"
    assert any("writers banned" in r for r in reasons)


def _node(module: str, name: str, tmp: Path, params: dict[str, Any]) -> subprocess.Popen[str]:
    args = [sys.executable, "-m", module, "--ros-args"]
    for k, v in {**params, "summary_file": str(tmp / f"{name}.json")}.items():
        args += ["-p", f"{k}:={v}"]
    return subprocess.Popen(args, cwd=REPO, stdout=subprocess.DEVNULL,
                            stderr=open(tmp / f"{name}.log", "w"), text=True)


def _by_hand(design: Path, tmp: Path, steps: int, seed: int) -> Any:
    """The README's recipe: the plant, the estimator and the LQR started by hand, one process
    each, with a shared key and no run identity given (they take the plant's); the run's
    summary once the plant has finished."""
    from blade_bringup.summary import LoopSummary

    key = write_key(tmp / "loop.key")
    common = {"design_file": str(design), "auth_key_file": str(key)}
    procs = {"blade_sim": _node("blade_sim_node.main", "blade_sim", tmp,
                                {**common, "duration": steps / 1000, "seed": seed}),
             "estimator": _node("estimator_node.main", "estimator", tmp, common),
             "lqr": _node("lqr_node.main", "lqr", tmp, common)}
    try:
        assert procs["blade_sim"].wait(timeout=300) == 0, (tmp / "blade_sim.log").read_text()
        time.sleep(1.0)  # the others' last summaries
    finally:
        for p in procs.values():
            p.terminate()
        for p in procs.values():
            p.wait(timeout=30)
    s = {n: json.loads((tmp / f"{n}.json").read_text()) for n in procs}
    return LoopSummary(s["blade_sim"], s["estimator"], s["lqr"], 0.0)


@pytest.mark.slow
@pytest.mark.multiprocess
def test_a_keyless_relay_takes_no_pin_from_nodes_started_by_hand(
        atr_design_file_default: Path, tmp_path: Path) -> None:
    """The reference is the same recipe without the relay (the same launch: numpy's sums
    are bit for bit only along one process history)."""
    steps, seed = 1000, 7
    (tmp_path / "clean").mkdir()
    (tmp_path / "relayed").mkdir()
    clean = _by_hand(atr_design_file_default, tmp_path / "clean", steps, seed)
    relay = subprocess.Popen([sys.executable, "-m", "tests.nodes.relay", "--seconds", "90"],
                             cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
    try:
        time.sleep(2.0)  # the relay is in the graph first
        by_hand = _by_hand(atr_design_file_default, tmp_path / "relayed", steps, seed)
    finally:
        relay.terminate()
        out, _ = relay.communicate(timeout=30)
    print(f"\nrelayed {out.strip()}; rejected: "
          f"{ {n: c['rejected'] for n, c in by_hand.nodes().items()} }")
    assert sum(json.loads(out.strip().splitlines()[-1]).values()) > 0
    assert by_hand.sim["steps"] == steps
    for q in ("F", "M", "V", "Omega"):
        assert by_hand.sim["rms"][q] == clean.sim["rms"][q]
    _pins_are_the_loops_own(by_hand)
    assert by_hand.sim["run"] == by_hand.estimator["run"] == by_hand.lqr["run"]
    assert by_hand.sim["run"] != clean.sim["run"]  # the plant drew a new one
