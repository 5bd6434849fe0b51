"""`ros2 run` layout: packages found by ament_index_python, executables run with ROS args."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from blade_ros.ament_layout import PACKAGES, data_files
from blade_ros.bag_reader import Recording
from tests.commands import BLADE

REPO = Path(__file__).resolve().parents[2]


def ros2_run_lookup(package: str, executable: str) -> Path:
    """What `ros2 run PKG EXE` does: package prefix, then the executable files in lib/PKG."""
    from ament_index_python.packages import get_package_prefix

    lib = Path(get_package_prefix(package)) / "lib" / package
    matches = [
        p for p in lib.rglob("*")
        if p.is_file() and os.access(p, os.X_OK) and p.name == executable
    ]
    assert len(matches) == 1, f"{package}/{executable}: {matches}"
    return matches[0]


@pytest.mark.parametrize("pkg", PACKAGES, ids=lambda p: p.name)
def test_packages_are_in_the_ament_index(pkg: object) -> None:
    from ament_index_python.packages import get_package_prefix, get_package_share_directory

    name = pkg.name  # type: ignore[attr-defined]
    assert Path(get_package_prefix(name)) == Path(sys.prefix)
    share = Path(get_package_share_directory(name))
    assert f"<name>{name}</name>" in (share / "package.xml").read_text()
    for exe in pkg.executables:  # type: ignore[attr-defined]
        path = ros2_run_lookup(name, exe.name)
        assert path.read_text().splitlines()[0] == f"#!{sys.prefix}/bin/python"


def _record_until_stopped(cmd: list[str], out: Path) -> dict[str, str]:
    """Start a recorder process, SIGINT it once its file exists; its ``blade_run`` record."""
    from tests.ros.helpers import wait_until

    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_until(out.exists, 30, "the recorder to create its file")
    finally:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    run: dict[str, str] = Recording(out).metadata()["blade_run"]
    return run


@pytest.mark.multiprocess
def test_recorder_executable_takes_ros_args_and_params_file(tmp_path: Path) -> None:
    out = tmp_path / "r.mcap"
    params = tmp_path / "p.yaml"
    params.write_text(
        "foo:\n  ros__parameters:\n    compression: zstd\n"
        "/**:\n  ros__parameters:\n    chunk_size: 65536\n    flush_period: 0.5\n"
    )
    path = ros2_run_lookup("blade_recorder", "record")
    run = _record_until_stopped(
        [str(path), "--no-node-parameters", "--ros-args", "-r", "__node:=foo",
         "-p", f"output:={out}", "--params-file", str(params), "-p", "flush_period:=0.25",
         "-p", "x:=1", "-p", "use_sim_time:=true"], out)
    assert run["recorder.node"] == "/foo"
    import json

    params_used = json.loads(run["recorder.parameters"])
    assert params_used["compression"] == "zstd"  # node-specific section of the file
    assert params_used["chunk_size"] == 65536  # /** section
    assert params_used["flush_period"] == 0.25  # a later -p wins over the file
    assert str(out) == params_used["output"]
    assert run["recorder.use_sim_time"] == "true"


@pytest.mark.multiprocess
def test_blade_help_lists_record_and_replay() -> None:
    res = subprocess.run([BLADE, "--help"],
                         capture_output=True, text=True, timeout=30, check=False)
    assert res.returncode == 0
    assert "record" in res.stdout
    assert "replay" in res.stdout
    res = subprocess.run(
        [sys.executable, "-c",
         "import sys, blade_cli.main as m; m.build_parser(); print('rclpy' in sys.modules)"],
        capture_output=True, text=True, timeout=30, check=False,
    )
    assert res.stdout.strip() == "False", res.stderr


@pytest.mark.multiprocess
def test_recorder_module_is_a_plain_ros_process(tmp_path: Path) -> None:
    """``python -m blade_ros.recorder --ros-args --params-file F``: node blade_recorder, its
    section of the file; exit 0 after SIGINT, 2 for a bad configuration or stray arguments."""
    import json

    out = tmp_path / "m.mcap"
    params = tmp_path / "run.yaml"
    params.write_text(
        "blade_sim:\n  ros__parameters:\n    compression: lz4\n"
        f"blade_recorder:\n  ros__parameters:\n    output: {out}\n    compression: zstd\n"
        "    node_parameters: false\n    metadata: [loop.mode=lockstep]\n"
    )
    cmd = [sys.executable, "-m", "blade_ros.recorder", "--ros-args", "--params-file",
           str(params)]
    run = _record_until_stopped(cmd, out)
    assert run["recorder.node"] == "/blade_recorder"
    used = json.loads(run["recorder.parameters"])
    assert used["compression"] == "zstd"
    assert used["node_parameters"] is False
    assert run["user.loop.mode"] == "lockstep"
    for args, says in (([], "no output file"), (["-o", str(out)], "unexpected arguments")):
        res = subprocess.run([sys.executable, "-m", "blade_ros.recorder", *args],
                             capture_output=True, text=True, timeout=60, check=False)
        assert res.returncode == 2, res.stderr
        assert says in res.stderr


@pytest.mark.multiprocess
def test_activation_puts_the_venv_on_the_ament_prefix_path() -> None:
    """``source .venv/bin/activate`` alone (no AMENT_PREFIX_PATH exported) is enough for
    ament_index_python to find the node packages (tools/setup_ros.sh patches activate)."""
    env = {k: v for k, v in os.environ.items() if k not in ("AMENT_PREFIX_PATH",
                                                             "VIRTUAL_ENV")}
    code = ("from ament_index_python import get_package_prefix; "
            "print(get_package_prefix('lqr_node'))")
    res = subprocess.run(["bash", "-c", f"source '{sys.prefix}/bin/activate' && python -c "
                          f"\"{code}\" && echo \"$AMENT_PREFIX_PATH\""],
                         env=env, capture_output=True, text=True, timeout=60, check=False)
    assert res.returncode == 0, res.stderr
    prefix, path = res.stdout.split()
    assert prefix == sys.prefix
    assert path.split(":")[0] == sys.prefix


def ros2_launch_lookup(package: str, file_name: str) -> Path:
    """What `ros2 launch PKG FILE` does (ros2launch.api.get_share_file_path_from_package): the
    one file of that name anywhere below the package's share directory."""
    from ament_index_python.packages import get_package_share_directory

    share = Path(get_package_share_directory(package))
    matches = [Path(root) / file_name for root, _, files in os.walk(share) if file_name in files]
    assert len(matches) == 1, f"{package}/{file_name}: {matches}"
    return matches[0]


@pytest.mark.parametrize("pkg", PACKAGES, ids=lambda p: p.name)
def test_share_directory_holds_what_setup_py_installs(pkg: Any) -> None:
    """The venv's share/ and resource index hold each package's data files (those of its
    setup.py, tests/ros/test_packaging.py), current: the repository's bytes."""
    from ament_index_python.packages import get_package_share_directory

    assert Path(get_package_share_directory(pkg.name)) == Path(sys.prefix) / "share" / pkg.name
    for dest, sources in data_files(pkg):
        for source in sources:
            installed = Path(sys.prefix) / dest / Path(source).name
            assert installed.is_file(), installed
            assert installed.read_bytes() == (REPO / pkg.folder / source).read_bytes(), (
                f"{installed} is stale: run tools/setup_ros.sh {sys.prefix}")


def test_the_launch_file_and_every_params_file_are_where_ros2_looks() -> None:
    """Acceptance: get_package_share_directory('blade_bringup') holds launch/loop.launch.py and
    every params file, and nothing else there (a file removed from the repository goes)."""
    from ament_index_python.packages import get_package_share_directory

    share = Path(get_package_share_directory("blade_bringup"))
    assert ros2_launch_lookup("blade_bringup", "loop.launch.py") == \
        share / "launch" / "loop.launch.py"
    repo_params = sorted(p.name for p in (REPO / "blade_bringup" / "params").glob("*.yaml"))
    assert repo_params == ["estimator.yaml", "lqr.yaml", "plant.yaml", "recorder.yaml"]
    assert sorted(p.name for p in (share / "params").iterdir()) == repo_params
    assert sorted(p.name for p in (share / "launch").iterdir()) == ["loop.launch.py"]
    for name in repo_params:  # what the launch file's params_dir default resolves to
        assert (share / "params" / name).read_bytes() == \
            (REPO / "blade_bringup" / "params" / name).read_bytes()


def test_layout_replaces_the_data_folders(tmp_path: Path) -> None:
    """A second install over a prefix with a stale params file leaves only the current ones."""
    from blade_ros.ament_layout import install_layout

    bringup = next(p for p in PACKAGES if p.name == "blade_bringup")
    stale = tmp_path / "share" / "blade_bringup" / "params" / "old.yaml"
    stale.parent.mkdir(parents=True)
    stale.write_text("old: {}\n")
    written = install_layout(tmp_path, sys.executable, [bringup])
    assert not stale.exists()
    assert (tmp_path / "share" / "blade_bringup" / "launch" / "loop.launch.py") in written
    marker = tmp_path / "share" / "ament_index" / "resource_index" / "packages" / "blade_bringup"
    assert marker.is_file()
    assert marker.read_text() == ""
