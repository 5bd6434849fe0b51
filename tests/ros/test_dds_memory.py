"""The Fast DDS memory settings (`blade_ros.dds_memory`) and the nodes' resident memory
(`blade_ros.memory`): who gets the profiles, when a process may still take them, what a
status file reads as."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from blade_ros import dds_memory
from blade_ros.memory import resident_mb


def test_the_environment_gets_the_profiles_unless_the_user_set_fast_dds_up() -> None:
    env: dict[str, str] = {"PATH": "/bin"}
    assert dds_memory.dds_memory_environment(env)
    assert env[dds_memory.PROFILES_ENV] == str(dds_memory.PROFILES_FILE)
    assert env[dds_memory.QOS_FROM_XML_ENV] == "1"
    assert dds_memory.PROFILES_FILE.is_file()
    assert "<historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>" in (
        dds_memory.PROFILES_FILE.read_text())
    for var in dds_memory.USER_SETTINGS:
        mine = {var: "x"}
        assert not dds_memory.dds_memory_environment(mine)
        assert mine == {var: "x"}


def test_the_node_processes_get_the_profiles(monkeypatch: pytest.MonkeyPatch) -> None:
    from blade_bringup.processes import child_environment

    for var in dds_memory.USER_SETTINGS:
        monkeypatch.delenv(var, raising=False)
    env = child_environment()
    assert env[dds_memory.PROFILES_ENV] == str(dds_memory.PROFILES_FILE)
    assert env[dds_memory.QOS_FROM_XML_ENV] == "1"
    monkeypatch.setenv(dds_memory.QOS_FROM_XML_ENV, "0")
    assert dds_memory.PROFILES_ENV not in child_environment()


def test_fresh_only_refuses_a_process_that_imported_rclpy(
        monkeypatch: pytest.MonkeyPatch) -> None:
    env: dict[str, str] = {}
    monkeypatch.setattr(dds_memory.os, "environ", env)
    monkeypatch.setitem(sys.modules, "rclpy", sys.modules.get("rclpy") or sys)
    monkeypatch.setattr(dds_memory, "has_participant", lambda: False)
    assert not dds_memory.apply_to_this_process(fresh_only=True)
    assert env == {}
    assert dds_memory.apply_to_this_process()  # without fresh_only: no participant, so set
    assert env[dds_memory.QOS_FROM_XML_ENV] == "1"
    monkeypatch.setattr(dds_memory, "has_participant", lambda: True)
    env.clear()
    assert not dds_memory.apply_to_this_process()  # too late: the profiles were read
    assert env == {}


@pytest.mark.multiprocess
def test_has_participant_sees_a_fast_dds_participant() -> None:
    """In a process of its own: none before rclpy creates a node, one after."""
    pytest.importorskip("rclpy")
    code = (
        "import json, os\n"
        "os.environ['ROS_DOMAIN_ID'] = '213'\n"
        "os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'\n"
        "from blade_ros.dds_memory import has_participant\n"
        "before = has_participant()\n"
        "import rclpy\n"
        "rclpy.init()\n"
        "node = rclpy.create_node('dds_memory_probe')\n"
        "print(json.dumps([before, has_participant()]))\n"
        "node.destroy_node()\n"
        "rclpy.shutdown()\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True, cwd=Path(__file__).resolve().parents[2])
    assert json.loads(out.stdout.strip().splitlines()[-1]) == [False, True]


def test_resident_memory_from_a_status_file(tmp_path: Path) -> None:
    status = tmp_path / "status"
    status.write_text("Name:\tpython\nVmHWM:\t  200000 kB\nVmRSS:\t  150000 kB\n")
    assert resident_mb(status) == {"rss_mb": 153.6, "peak_rss_mb": 204.8}
    assert resident_mb(tmp_path / "missing") == {"rss_mb": None, "peak_rss_mb": None}
    status.write_text("VmRSS:\n")
    assert resident_mb(status) == {"rss_mb": None, "peak_rss_mb": None}
    own = resident_mb()
    assert own["rss_mb"] is not None
    assert own["peak_rss_mb"] is not None
    assert own["peak_rss_mb"] >= own["rss_mb"] > 0
