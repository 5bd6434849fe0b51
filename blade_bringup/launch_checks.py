"""What ``launch/loop.launch.py`` checks before it starts a node, without `launch` itself.

launch_ros only warns about a parameter file that does not exist ("Parameter file path is not a
file") and starts the node on its built-in defaults, and the loop nodes find a missing design
file or key only once they run. So the launch file calls :func:`check_files` first: every file
a launch argument names, or that the launch takes from ``params_dir``, must exist, else the
launch ends with one error naming each missing file, before any node starts.
:func:`run_key` gives the run's loop key: ``auth_key_file``, else ``$BLADE_LOOP_KEY_FILE``, else
a new key for this run in a private directory (as `blade loop` makes one per run).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Mapping
from pathlib import Path

from blade_node_base.auth import KEY_ENV, read_key, write_key
from blade_node_base.errors import NodeConfigError

from .errors import LoopConfigError

__all__ = ["PARAMS_FILES", "LaunchFileError", "check_files", "params_files", "remove_run_key",
           "run_key"]

#: The parameter file of each node the launch starts, in ``params_dir``.
PARAMS_FILES = {"blade_sim": "plant.yaml", "estimator": "estimator.yaml", "lqr": "lqr.yaml",
                "blade_recorder": "recorder.yaml"}
_KEY_DIR_PREFIX = "blade-launch-key-"


class LaunchFileError(LoopConfigError):
    """A file a launch argument names does not exist (the message names each one)."""


def _true(text: str) -> bool:
    return text.strip().lower() in ("true", "1")


def params_files(config: Mapping[str, str]) -> dict[str, Path]:
    """The parameter file of each node the launch starts with these launch configurations
    (``params_dir``, ``topology``, ``record``): node name -> path."""
    nodes = ["blade_sim", "lqr"]
    if config["topology"] == "three-node":
        nodes.insert(1, "estimator")
    if _true(config["record"]):
        nodes.append("blade_recorder")
    return {node: Path(config["params_dir"]) / PARAMS_FILES[node] for node in nodes}


def check_files(config: Mapping[str, str], environ: Mapping[str, str] = os.environ) -> None:
    """Every file the launch will hand a node exists: the parameter files of
    :func:`params_files`, ``design_file`` (when given) and the loop key (``auth_key_file``,
    else ``$BLADE_LOOP_KEY_FILE``, when either is set; it must also be a valid key).

    Raises:
        LaunchFileError: Naming every missing file and the argument that names it.
    """
    problems = [f"params_dir:={config['params_dir']}: {path.name} does not exist ({path})"
                for path in params_files(config).values() if not path.is_file()]
    design = config["design_file"]
    if design and not Path(design).is_file():
        problems.append(f"design_file:={design}: no such file")
    key = config["auth_key_file"]
    source = "auth_key_file:=" if key else f"${KEY_ENV}="
    key = key or environ.get(KEY_ENV, "")
    if key:
        try:
            read_key(key)
        except NodeConfigError as exc:
            problems.append(f"{source}{key}: {exc}")
    if problems:
        msg = "loop.launch.py: " + "; ".join(problems)
        raise LaunchFileError(msg)


def run_key(config: Mapping[str, str], environ: Mapping[str, str] = os.environ) -> Path | None:
    """The run's loop key when neither ``auth_key_file`` nor ``$BLADE_LOOP_KEY_FILE`` gives
    one: a new key in a new private directory (remove it with :func:`remove_run_key`); None
    when one is given."""
    if config["auth_key_file"] or environ.get(KEY_ENV):
        return None
    directory = tempfile.mkdtemp(prefix=_KEY_DIR_PREFIX)  # mode 0700
    return write_key(Path(directory) / "loop.key")


def remove_run_key(key: Path) -> None:
    """Remove a key of :func:`run_key` and its directory."""
    if key.parent.name.startswith(_KEY_DIR_PREFIX):
        shutil.rmtree(key.parent, ignore_errors=True)
