"""blade_bringup.launch_checks: what loop.launch.py checks before a node starts (every file an
argument names exists, the run's key), tested without `launch` (not installed here; the launch
file itself was run by hand with the stock tools, README)."""

from __future__ import annotations

import stat
from pathlib import Path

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
