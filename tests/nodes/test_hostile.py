"""Hostile peers as real rclpy publishers in another process (`tests.nodes.hostile`): forged
commands, a poisoned step index, foreign designs, a flood — against a three-node lockstep
run. Nothing applied, no node exits, every step runs, the result is the undisturbed run's,
and the verdict says the loop was attacked."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from blade_bringup import LoopConfig, run_processes
from blade_model.designfile import load_design
from blade_node_base.auth import write_key

REPO = Path(__file__).resolve().parents[2]


def _norm(v: list[float]) -> float:
    return float(sum(x * x for x in v) ** 0.5)


# slow since the default run's 6 min budget; covered there by
# tests/nodes/test_inprocess.py::test_hostile_writer_is_rejected_and_the_loop_is_unaffected
@pytest.mark.slow
@pytest.mark.multiprocess
def test_hostile_peer_changes_nothing_and_is_reported(atr_design_file_default: Path,
                                                      tmp_path: Path) -> None:
    steps, seed = 3000, 3
    clean = run_processes(LoopConfig(str(atr_design_file_default), duration=steps / 1000, seed=seed,
                                     log_level="warn"))
    key = write_key(tmp_path / "loop.key")
    cfg = LoopConfig(str(atr_design_file_default), duration=steps / 1000, seed=seed,
                     log_level="warn", key_file=str(key))
    intruder = subprocess.Popen(
        [sys.executable, "-m", "tests.nodes.hostile", "--digest",
         load_design(atr_design_file_default).digest, "--key", str(key), "--flood", "20000",
         "--flood-seconds", "2"],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        attacked = run_processes(cfg)
    finally:
        out, err = intruder.communicate(timeout=60)
    assert intruder.returncode == 0, err
    sent = json.loads(out.strip().splitlines()[-1])
    s, est, lqr = attacked.sim, attacked.estimator, attacked.lqr
    assert est is not None
    assert lqr is not None
    print(f"\nintruder sent {sent}; rejected: plant {s['rejected']}, estimator "
          f"{est['rejected']}, lqr {lqr['rejected']}; {s['steps_per_s']:.0f} steps/s "
          f"(undisturbed {clean.sim['steps_per_s']:.0f})")
    # one forged answer per sensor step seen while forging (1 s, then the poison and the
    # flood while the 3000-step loop still runs: a quiet host runs ~900 steps/s, a loaded
    # one ~50-200)
    assert sent["forged"] >= 20
    assert sent["flood"] == 20000
    assert sent["flood_seconds"] < 4.0
    # every step ran; no node exited (run_processes raises otherwise)
    assert s["steps"] == steps
    # nothing forged was applied: the run is the undisturbed one, bit for bit
    for q in ("F", "M"):
        assert _norm(s["rms"][q]) == pytest.approx(_norm(clean.sim["rms"][q]), rel=0.10)
        assert s["rms"][q] == clean.sim["rms"][q]
    assert s["clamp_count"] == 0
    assert s["slew_count"] == 0
    # the forged commands: one unauthenticated, then its writer banned
    assert s["rejected"]["unauthenticated"] == 1
    assert s["rejected"]["unauthenticated"] + s["rejected"]["banned_writer"] >= 0.9 * sent[
        "forged"]
    # the keyed foreign-design command and the flood: another writer than the pinned lqr
    assert s["rejected"]["foreign_writer"] > 1000
    # the poisoned and foreign-design sensor messages
    assert est["rejected"].get("foreign_writer") == 2, est["rejected"]
    assert est["resyncs"] == 0
    assert est["predict_only"] == 0
    verdict, reasons = attacked.verdict()
    assert verdict == "DEGRADED"
    assert any("another participant" in r for r in reasons), reasons
    assert clean.verdict() == ("OK", [])
