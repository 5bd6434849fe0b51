"""The nodes' manual's by-hand recipe, run as it is written (each ``ros2 run PKG EXE`` as the
executable ``ros2 run`` starts: the ament index's ``lib/PKG/EXE``): the lockstep loop completes
with verdict OK and every node exits 0 by itself. And three nodes started at once without a
design file compute the design once."""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
MANUAL = REPO / "docs" / "nodes.md"


def _recipe() -> list[str]:
    text = MANUAL.read_text()
    block = text.split("<!-- by-hand recipe -->", 1)[1].split("```sh\n", 1)[1]
    return [line for line in block.split("```", 1)[0].splitlines() if line.strip()]


def _executable(package: str, name: str) -> str:
    from ament_index_python.packages import get_package_prefix

    return str(Path(get_package_prefix(package)) / "lib" / package / name)


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.pop("BLADE_LOOP_KEY_FILE", None)  # the recipe names its key
    env["PATH"] = os.pathsep.join([str(Path(sys.prefix) / "bin"), env.get("PATH", "")])
    return env


# slow since the default run's 6 min budget; covered there by the node executables:
# test_multiprocess.py::test_ros2_run_executables_take_ros_args_and_report_bad_parameters
@pytest.mark.slow
@pytest.mark.multiprocess
def test_the_manuals_by_hand_recipe_runs_as_written(tmp_path: Path) -> None:
    from blade_bringup.summary import LoopSummary

    lines = _recipe()
    assert lines[-1] == "wait"
    background: list[tuple[str, subprocess.Popen[bytes]]] = []
    for line in lines[:-1]:
        words = shlex.split(line.rstrip("&"))
        if words[:2] == ["ros2", "run"]:
            words = [_executable(words[2], words[3]), *words[4:]]
        if line.endswith("&"):
            log = (tmp_path / f"{Path(words[0]).name}.log").open("wb")
            background.append((line, subprocess.Popen(words, cwd=tmp_path, env=_env(),
                                                      stdout=log, stderr=log)))
        else:
            res = subprocess.run(words, cwd=tmp_path, env=_env(), capture_output=True,
                                 text=True, timeout=600, check=False)
            assert res.returncode == 0, f"{line}: {res.stderr[-2000:]}"
    codes = {line: p.wait(timeout=300) for line, p in background}  # `wait`: each by itself
    logs = {p.stem: p.read_text() for p in tmp_path.glob("*.log")}
    assert all(c == 0 for c in codes.values()), (codes, logs)
    s = {n: json.loads((tmp_path / f"{n}.json").read_text())
         for n in ("blade_sim", "estimator", "lqr")}
    summary = LoopSummary(s["blade_sim"], s["estimator"], s["lqr"], 0.0)
    assert summary.sim["steps"] == 1000
    assert summary.verdict() == ("OK", [])
    assert summary.sim["run"] == summary.estimator["run"] == summary.lqr["run"]
    # each node said what it did, with its part of the verdict
    for name in ("blade_sim", "estimator", "lqr"):
        assert re.search(r"finished: .*this node's part of the verdict: OK", logs[name]), name


@pytest.mark.slow
@pytest.mark.multiprocess
def test_three_nodes_without_a_design_file_compute_it_once(tmp_path: Path) -> None:
    """The plant, the estimator and the LQR started together with the same design
    parameters and no design file: one of them computes, the others find it cached."""
    cache = tmp_path / "cache"
    env = {**_env(), "BLADE_DESIGN_CACHE": str(cache)}
    key = tmp_path / "loop.key"
    subprocess.run([str(Path(sys.prefix) / "bin" / "blade"), "keygen", str(key)], check=True,
                   env=env, capture_output=True)
    common = ["-p", f"auth_key_file:={key}", "-p", "structural_damping:=0.008"]
    procs = {}
    for pkg, exe in (("blade_sim_node", "blade_sim"), ("estimator_node", "estimator"),
                     ("lqr_node", "lqr")):
        extra = ["-p", "duration:=0.2"] if exe == "blade_sim" else []
        log = (tmp_path / f"{exe}.log").open("wb")
        procs[exe] = subprocess.Popen([_executable(pkg, exe), "--ros-args", *common, *extra],
                                      env=env, stdout=log, stderr=log)
    codes = {n: p.wait(timeout=600) for n, p in procs.items()}
    logs = {n: (tmp_path / f"{n}.log").read_text() for n in procs}
    computed = [n for n, text in logs.items() if "computing the design" in text]
    print(f"\ncomputed by {computed}; exit codes {codes}")
    assert codes == {"blade_sim": 0, "estimator": 0, "lqr": 0}, logs
    assert len(computed) == 1
    assert len(list(cache.glob("*.npz"))) == 1
