"""A stock ROS 2 workspace, built in CI: ``colcon build`` (colcon-core and colcon-ros, from PyPI:
the dev dependencies) of the repository's ROS packages into a temporary workspace on top of this
venv's Jazzy wheels (``AMENT_PREFIX_PATH`` / ``CMAKE_PREFIX_PATH`` = the venv, as
``tools/setup_ros.sh`` builds msgs_schema), its ``install/setup.sh`` sourced; then every
``ros2 run`` executable, the launch file and the params files are found through
ament_index_python where ``ros2 run`` / ``ros2 launch`` look, in the workspace, and a 1 s
lockstep loop of the node executables ``ros2 run`` would start from that install (``lib/<pkg>/
<exe>``, the installed params files) ends with verdict OK.

Default: the six ament_python packages; msgs_schema (the interfaces) comes from the venv, where
``tools/setup_ros.sh`` built it with the same CMake build (a minute and more on these machines).
Slow (``-m slow``): the whole repository as a ROS user clones it into ``src/``, msgs_schema
built too, and ``--symlink-install`` (a copy of the packages that are their own folders, said in
one line each).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from blade_ros.ament_layout import PACKAGES, RosPackage, data_files
from tests.commands import BLADE

from .test_ros2_run import ros2_launch_lookup, ros2_run_lookup

pytestmark = pytest.mark.multiprocess

REPO = Path(__file__).resolve().parents[2]
VENV_BIN = Path(sys.prefix) / "bin"
PY_SITE = f"lib/python{sys.version_info.major}.{sys.version_info.minor}/site-packages"
#: The nodes of the loop: name -> (package, executable, params file of blade_bringup).
LOOP = {"blade_sim": ("blade_sim_node", "blade_sim", "plant.yaml"),
        "estimator": ("estimator_node", "estimator", "estimator.yaml"),
        "lqr": ("lqr_node", "lqr", "lqr.yaml")}
#: Packages whose folder is their Python package (package_dir "."): no symlink install.
OWN_FOLDER = ("blade_node_base", "blade_sim_node", "estimator_node", "lqr_node", "blade_bringup")


# -- the workspace --------------------------------------------------------------------------
def _copy_packages(src: Path) -> None:
    """The ament_python packages' folders (what colcon builds of them), under ``src``."""
    for pkg in PACKAGES:
        shutil.copytree(REPO / pkg.folder, src / pkg.folder,
                        ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))


def _clone(dst: Path) -> None:
    """The repository's tracked files (a clone of this checkout), under ``dst``."""
    res = subprocess.run(["git", "-C", str(REPO), "ls-files", "-z"], capture_output=True,
                         timeout=60, check=True)
    for name in res.stdout.decode().split("\0"):
        if name and (REPO / name).is_file():
            (dst / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / name, dst / name)


def _colcon_build(ws: Path, *args: str) -> str:
    """``colcon build ARGS`` in workspace ``ws`` on top of the venv; its output."""
    env = dict(os.environ, AMENT_PREFIX_PATH=sys.prefix, CMAKE_PREFIX_PATH=sys.prefix,
               PATH=f"{VENV_BIN}{os.pathsep}{os.environ.get('PATH', '')}")
    env.pop("PYTHONPATH", None)
    colcon = VENV_BIN / "colcon"
    assert colcon.is_file(), f"no {colcon}: colcon-core and colcon-ros are dev dependencies " \
        "(pip install -e '.[dev]')"
    res = subprocess.run([str(colcon), "build", *args], cwd=ws, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         timeout=1500, check=False)
    assert res.returncode == 0, res.stdout[-6000:]
    return res.stdout


def _sourced(ws: Path) -> dict[str, str]:
    """The environment after ``. install/setup.sh`` (POSIX sh), as a shell would have it."""
    res = subprocess.run(["sh", "-c", '. "$1/install/setup.sh" && env -0', "sh", str(ws)],
                         capture_output=True, timeout=60, check=True)
    pairs = (item.split("=", 1) for item in res.stdout.decode().split("\0") if "=" in item)
    return dict(pairs)


@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, str]]:
    """The six ament_python packages built with ``colcon build``; (workspace, sourced env)."""
    ws = tmp_path_factory.mktemp("colcon_ws")
    _copy_packages(ws / "src")
    t0 = time.monotonic()
    out = _colcon_build(ws)
    print(f"\ncolcon build of the six ament_python packages: {time.monotonic() - t0:.1f} s")
    assert "Summary: 6 packages finished" in out or out.count("Finished <<<") == 6, out[-3000:]
    return ws, _sourced(ws)


# -- what ros2 run / ros2 launch find -------------------------------------------------------
def _check_lookups(ws: Path, env: dict[str, str], packages: tuple[RosPackage, ...],
                   monkeypatch: pytest.MonkeyPatch) -> None:
    """Every package of ``packages`` is the workspace's: its prefix, its executables (shebang:
    this venv's python), its share files (the repository's bytes), the launch file; and the
    packages' Python code imports from the install."""
    from ament_index_python.packages import get_package_prefix

    assert env["AMENT_PREFIX_PATH"].split(os.pathsep)[-1] == sys.prefix  # the underlay
    monkeypatch.setenv("AMENT_PREFIX_PATH", env["AMENT_PREFIX_PATH"])
    install = ws / "install"
    for pkg in packages:
        prefix = install / pkg.name
        assert Path(get_package_prefix(pkg.name)) == prefix, pkg.name
        for exe in pkg.executables:
            path = ros2_run_lookup(pkg.name, exe.name)
            assert path == prefix / "lib" / pkg.name / exe.name
            assert path.read_text().splitlines()[0] == f"#!{VENV_BIN / 'python'}"
        for dest, sources in data_files(pkg):
            for source in sources:
                installed = prefix / dest / Path(source).name
                assert installed.read_bytes() == (REPO / pkg.folder / source).read_bytes(), (
                    installed)
    bringup = install / "blade_bringup" / "share" / "blade_bringup"
    assert ros2_launch_lookup("blade_bringup", "loop.launch.py") == \
        bringup / "launch" / "loop.launch.py"
    assert sorted(p.name for p in (bringup / "params").iterdir()) == \
        ["estimator.yaml", "lqr.yaml", "plant.yaml", "recorder.yaml"]
    code = [p.name for p in packages if p.name in OWN_FOLDER]
    res = subprocess.run(
        [sys.executable, "-c", "import importlib, json, sys; print(json.dumps({m: "
         "importlib.import_module(m).__file__ for m in sys.argv[1:]}))", *code],
        cwd=ws, env=env, capture_output=True, text=True, timeout=60, check=False)
    assert res.returncode == 0, res.stderr
    for module, file in json.loads(res.stdout.splitlines()[-1]).items():
        assert Path(file) == install / module / PY_SITE / module / "__init__.py", module


def test_colcon_build_installs_what_ros2_run_and_ros2_launch_look_up(
        workspace: tuple[Path, dict[str, str]], monkeypatch: pytest.MonkeyPatch) -> None:
    ws, env = workspace
    _check_lookups(ws, env, PACKAGES, monkeypatch)


# -- a loop from the install ----------------------------------------------------------------
def _loop_from_install(ws: Path, env: dict[str, str], design: Path, tmp: Path,
                       monkeypatch: pytest.MonkeyPatch) -> Any:
    """The plant, the estimator and the LQR started as ``ros2 run`` starts them from the
    workspace's install (its executables, its params files), 1 s in lockstep, with a key of
    ``blade keygen``; each must exit 0 by itself (the estimator and the LQR once the plant has
    left the graph); the run's summary from their summary files."""
    from ament_index_python.packages import get_package_share_directory

    from blade_bringup.summary import LoopSummary
    from blade_ros.session import loop_environment

    monkeypatch.setenv("AMENT_PREFIX_PATH", env["AMENT_PREFIX_PATH"])
    key = tmp / "loop.key"
    res = subprocess.run([BLADE, "keygen", str(key)], capture_output=True, text=True,
                         timeout=60, check=False)
    assert res.returncode == 0, res.stderr
    params = Path(get_package_share_directory("blade_bringup")) / "params"
    assert params.is_relative_to(ws / "install")
    # a private domain of this run (other runs on this host stay out), the key named here
    run_env = loop_environment({k: v for k, v in env.items()
                                if k not in ("BLADE_LOOP_KEY_FILE", "ROS_DOMAIN_ID")})
    procs: dict[str, subprocess.Popen[bytes]] = {}
    t0 = time.monotonic()
    try:
        for name, (package, executable, file) in LOOP.items():
            args = [str(ros2_run_lookup(package, executable)), "--ros-args",
                    "--params-file", str(params / file), "-p", f"design_file:={design}",
                    "-p", f"auth_key_file:={key}", "-p", f"summary_file:={tmp / name}.json"]
            if name == "blade_sim":
                args += ["-p", "duration:=1.0"]  # plant.yaml's 10 s: the run of the launch
            with (tmp / f"{name}.log").open("wb") as log:
                procs[name] = subprocess.Popen(args, cwd=tmp, env=run_env,
                                               stdout=log, stderr=subprocess.STDOUT)
        codes = {name: p.wait(timeout=300) for name, p in procs.items()}
        wall = time.monotonic() - t0
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait(timeout=30)
    logs = {name: (tmp / f"{name}.log").read_text()[-3000:] for name in LOOP}
    assert codes == dict.fromkeys(LOOP, 0), (codes, logs)
    counters = {n: json.loads((tmp / f"{n}.json").read_text()) for n in LOOP}
    return LoopSummary(counters["blade_sim"], counters["estimator"], counters["lqr"], wall)


def test_a_lockstep_loop_from_the_colcon_install_is_ok(
        workspace: tuple[Path, dict[str, str]], atr_design_file_default: Path, tmp_path: Path,
        monkeypatch: pytest.MonkeyPatch) -> None:
    ws, env = workspace
    summary = _loop_from_install(ws, env, atr_design_file_default, tmp_path, monkeypatch)
    print(f"\nloop from the colcon install: {summary.sim['steps']} steps in "
          f"{summary.wall_time_s:.1f} s (plant start to end)")
    assert summary.sim["steps"] == 1000
    assert summary.sim["mode"] == "lockstep"
    assert summary.verdict() == ("OK", [])


# -- slow: the whole repository, and --symlink-install ---------------------------------------
@pytest.mark.slow
def test_the_cloned_repository_builds_whole_and_runs_the_loop(
        tmp_path: Path, atr_design_file_default: Path,
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The README's route: the repository in ``src/``, ``colcon build`` of all seven packages
    (msgs_schema with CMake, on the venv's rosidl wheels), every lookup, the interfaces
    imported from the workspace, and the loop on them."""
    ws = tmp_path / "ws"
    _clone(ws / "src" / "active-blade-loop")
    out = _colcon_build(ws, "--cmake-args", f"-DPython3_EXECUTABLE={VENV_BIN / 'python'}",
                        "-DBUILD_TESTING=OFF")
    assert out.count("Finished <<<") == 7, out[-3000:]
    env = _sourced(ws)
    _check_lookups(ws, env, PACKAGES, monkeypatch)
    res = subprocess.run([sys.executable, "-c", "import msgs_schema.msg as m; print(m.__file__)"],
                         cwd=ws, env=env, capture_output=True, text=True, timeout=60,
                         check=False)
    assert res.returncode == 0, res.stderr
    assert Path(res.stdout.strip()).is_relative_to(ws / "install" / "msgs_schema")
    run = tmp_path / "run"
    run.mkdir()
    summary = _loop_from_install(ws, env, atr_design_file_default, run, monkeypatch)
    assert summary.sim["steps"] == 1000
    assert summary.verdict() == ("OK", [])


@pytest.mark.slow
def test_symlink_install_says_in_one_line_per_package_that_it_copies(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``colcon build --symlink-install``: the packages that are their own folders cannot be
    linked; each installs a copy and says so in one line, blade_recorder links; every lookup
    as in the copy install."""
    ws = tmp_path / "ws"
    _copy_packages(ws / "src")
    out = _colcon_build(ws, "--symlink-install")
    lines = out.splitlines()
    for name in OWN_FOLDER:
        note = [line for line in lines if line.startswith(f"{name}: colcon build "
                                                          "--symlink-install cannot link")]
        assert note == [f"{name}: colcon build --symlink-install cannot link this package "
                        "(its folder is the Python package itself): installed as a copy; "
                        "rebuild it after an edit"], name
        init = ws / "install" / name / PY_SITE / name / "__init__.py"
        assert init.is_file()
        assert not init.is_symlink()
    assert not any(line.startswith("blade_recorder: ") for line in lines)
    assert (ws / "install" / "blade_recorder" / "share" / "blade_recorder" /
            "package.xml").is_symlink()
    _check_lookups(ws, _sourced(ws), PACKAGES, monkeypatch)
