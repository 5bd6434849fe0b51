"""blade_bringup.launch_checks: what loop.launch.py checks before a node starts (every file an
argument names exists, the run's key); and the launch file, loaded with stand-ins of `launch`
and `launch_ros` (not installable here; the file was run by hand with the stock tools, README),
runs them before its nodes."""

from __future__ import annotations

import importlib.util
import stat
import sys
import types
from pathlib import Path
from typing import Any

import pytest

from blade_bringup.launch_checks import (
    PARAMS_FILES,
    LaunchFileError,
    check_files,
    params_files,
    remove_run_key,
    run_key,
)
from blade_node_base.auth import KEY_ENV, read_key, write_key

PARAMS = Path(__file__).resolve().parents[2] / "blade_bringup" / "params"
LAUNCH_FILE = PARAMS.parent / "launch" / "loop.launch.py"


def _config(**over: str) -> dict[str, str]:
    """The launch configurations as loop.launch.py's defaults leave them (lockstep)."""
    return {"params_dir": str(PARAMS), "topology": "three-node", "record": "true",
            "design_file": "", "auth_key_file": "", **over}


def test_the_example_files_pass() -> None:
    check_files(_config(), environ={})
    assert set(params_files(_config()).values()) == {PARAMS / f for f in PARAMS_FILES.values()}


def test_only_the_files_of_the_nodes_started_are_needed(tmp_path: Path) -> None:
    (tmp_path / "plant.yaml").write_text("blade_sim: {ros__parameters: {seed: 2}}\n")
    (tmp_path / "lqr.yaml").write_text("lqr: {ros__parameters: {topology: fused}}\n")
    config = _config(params_dir=str(tmp_path), topology="fused", record="false")
    assert sorted(params_files(config)) == ["blade_sim", "lqr"]
    check_files(config, environ={})
    with pytest.raises(LaunchFileError) as err:
        check_files({**config, "record": "True"}, environ={})
    assert str(err.value) == (f"loop.launch.py: params_dir:={tmp_path}: recorder.yaml does not "
                              f"exist ({tmp_path / 'recorder.yaml'})")


def test_every_missing_file_is_named(tmp_path: Path) -> None:
    design = tmp_path / "missing.npz"
    key = tmp_path / "no.key"
    with pytest.raises(LaunchFileError) as err:
        check_files(_config(params_dir=str(tmp_path), design_file=str(design),
                            auth_key_file=str(key)), environ={})
    text = str(err.value)
    for name in PARAMS_FILES.values():
        assert f"{name} does not exist ({tmp_path / name})" in text
    assert f"design_file:={design}: no such file" in text
    assert f"auth_key_file:={key}: loop key {key}:" in text


def test_the_key_of_the_environment_is_checked_too(tmp_path: Path) -> None:
    key = write_key(tmp_path / "loop.key")
    check_files(_config(), environ={KEY_ENV: str(key)})
    key.chmod(0o644)
    with pytest.raises(LaunchFileError, match=rf"\${KEY_ENV}={key}: .*chmod 600"):
        check_files(_config(), environ={KEY_ENV: str(key)})


def test_a_new_key_only_when_none_is_given(tmp_path: Path) -> None:
    given = write_key(tmp_path / "loop.key")
    assert run_key(_config(auth_key_file=str(given)), environ={}) is None
    assert run_key(_config(), environ={KEY_ENV: str(given)}) is None
    key, other = run_key(_config(), environ={}), run_key(_config(), environ={})
    assert key is not None
    assert other is not None
    try:
        assert len(read_key(key)) == 32  # a valid key, readable by its owner only
        assert stat.S_IMODE(key.parent.stat().st_mode) == 0o700
        assert key.parent != other.parent  # a new one per run
        assert read_key(key) != read_key(other)
    finally:
        remove_run_key(key)
        remove_run_key(other)
    assert not key.parent.exists()
    remove_run_key(given)  # not a directory of run_key's: left alone
    assert given.is_file()


# -- the launch file calls them before its nodes (launch itself stood in for) ----------------
class _Entity:
    """A stand-in of every `launch` / `launch_ros` class: its constructor's arguments."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.args, self.kwargs = args, kwargs


def _stand_in(name: str) -> types.ModuleType:
    module = types.ModuleType(name)
    classes: dict[str, type] = {}

    def attribute(attr: str) -> type:
        if attr.startswith("__"):
            raise AttributeError(attr)
        return classes.setdefault(attr, type(attr, (_Entity,), {}))

    module.__getattr__ = attribute  # type: ignore[method-assign]
    return module


@pytest.fixture
def launch_file(monkeypatch: pytest.MonkeyPatch) -> Any:
    """``launch/loop.launch.py`` loaded with stand-ins of `launch` and `launch_ros`."""
    for name in ("launch", "launch.actions", "launch.conditions", "launch.event_handlers",
                 "launch.events", "launch.events.process", "launch.substitutions",
                 "launch_ros", "launch_ros.actions", "launch_ros.parameter_descriptions",
                 "launch_ros.substitutions"):
        monkeypatch.setitem(sys.modules, name, _stand_in(name))
    spec = importlib.util.spec_from_file_location("loop_launch", LAUNCH_FILE)
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _checks(launch_file: Any) -> Any:
    """The launch description's check function; it comes before every node."""
    entities = launch_file.generate_launch_description().args[0]
    kinds = [type(e).__name__ for e in entities]
    checks = [i for i, e in enumerate(entities) if type(e).__name__ == "OpaqueFunction"]
    nodes = [i for i, kind in enumerate(kinds) if kind == "Node"]
    assert len(nodes) == 4
    assert len(checks) == 1
    assert checks[0] < min(nodes)
    return entities[checks[0]].kwargs["function"]


def test_the_launch_file_refuses_a_missing_file_before_any_node(launch_file: Any,
                                                               tmp_path: Path) -> None:
    context = types.SimpleNamespace(launch_configurations=_config(
        params_dir=str(tmp_path), design_file=str(tmp_path / "no.npz")))
    with pytest.raises(LaunchFileError, match=r"plant\.yaml does not exist.*no\.npz: no such"):
        _checks(launch_file)(context)


def test_the_launch_file_makes_the_runs_key_and_removes_it_at_shutdown(
        launch_file: Any, monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv(KEY_ENV, raising=False)
    config = _config()
    actions = _checks(launch_file)(types.SimpleNamespace(launch_configurations=config))
    key = Path(config["auth_key_file"])  # what every node's auth_key_file substitutes
    assert len(read_key(key)) == 32
    assert [type(a).__name__ for a in actions] == ["LogInfo", "RegisterEventHandler"]
    assert str(key) in actions[0].kwargs["msg"]
    (on_shutdown,) = actions[1].args[0].kwargs["on_shutdown"]
    on_shutdown.kwargs["function"](None)
    assert not key.parent.exists()
    given = _config(auth_key_file=str(write_key(tmp_path / "loop.key")))  # none made then
    assert _checks(launch_file)(types.SimpleNamespace(launch_configurations=given)) == []
