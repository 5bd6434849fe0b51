r"""Message definitions as rosbag2 stores them in MCAP, and the RIHS01 type hashes.

The MCAP schema of a ROS 2 type is its ``.msg`` text followed, for every nested type not yet
written (recursively, in order of first appearance), by ``"\n" + "=" * 80 + "\nMSG: pkg/Type\n"``
and that type's ``.msg`` text — the format of rosbag2's ``LocalMessageDefinitionSource``.
Definitions are read from the installed interface packages (``<prefix>/share/<pkg>/msg/``,
searched in ``AMENT_PREFIX_PATH`` and then ``sys.prefix``), so the text is exactly the files
rosidl built the types from. The type hash is read from rosidl's ``<Type>.json`` next to them.
"""

from __future__ import annotations

import json
import os
import sys
from functools import cache
from pathlib import Path

__all__ = [
    "PRIMITIVE_TYPES",
    "find_interface_file",
    "full_definition",
    "type_hash",
]

#: Built-in field types of the .msg language (no definition needed).
PRIMITIVE_TYPES = frozenset(
    {
        "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
        "int32", "uint32", "int64", "uint64", "string", "wstring",
    }
)
_SEPARATOR = "=" * 80


def _prefixes() -> list[Path]:
    paths = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    paths.append(Path(sys.prefix))
    return paths


def _split_type(type_name: str) -> tuple[str, str]:
    parts = type_name.split("/")
    if len(parts) == 3 and parts[1] == "msg" and parts[0] and parts[2]:
        return parts[0], parts[2]
    if len(parts) == 2 and all(parts):
        return parts[0], parts[1]
    msg = f"ROS type {type_name!r} is neither 'pkg/msg/Type' nor 'pkg/Type'"
    raise ValueError(msg)


def find_interface_file(type_name: str, suffix: str = ".msg") -> Path:
    """Path of the installed interface file of ``type_name`` (``pkg/msg/Type``).

    Raises:
        FileNotFoundError: No prefix has ``share/<pkg>/msg/<Type><suffix>``.
    """
    pkg, name = _split_type(type_name)
    tried = []
    for prefix in _prefixes():
        path = prefix / "share" / pkg / "msg" / f"{name}{suffix}"
        if path.is_file():
            return path
        tried.append(str(path))
    msg = f"definition of {type_name} not found; looked for: {', '.join(tried)}"
    raise FileNotFoundError(msg)


def _dependencies(text: str, package: str) -> list[str]:
    """Nested type names of a .msg text, as rosbag2 writes them (``pkg/Type``)."""
    deps: list[str] = []
    for raw_line in text.splitlines():
        line = raw_line.split("#", 1)[0].strip()
        if not line:
            continue
        field_type = line.split()[0]
        base = field_type.split("[", 1)[0].split("<=", 1)[0]
        if base in PRIMITIVE_TYPES:
            continue
        parts = base.split("/")
        name = f"{parts[0]}/{parts[-1]}" if len(parts) > 1 else f"{package}/{base}"
        if name not in deps:
            deps.append(name)
    return deps


@cache
def full_definition(type_name: str) -> str:
    """The rosbag2 ``ros2msg`` schema text of ``type_name`` with all nested definitions.

    Args:
        type_name: ``pkg/msg/Type``.

    Raises:
        FileNotFoundError: A definition (root or nested) is not installed.
    """
    pkg, _ = _split_type(type_name)
    root = find_interface_file(type_name).read_text()
    parts = [root]
    seen: set[str] = set()

    def add_deps(text: str, package: str) -> None:
        for dep in _dependencies(text, package):
            if dep in seen:
                continue
            seen.add(dep)
            dep_pkg, dep_name = _split_type(dep)
            dep_text = find_interface_file(f"{dep_pkg}/msg/{dep_name}").read_text()
            parts.append(f"\n{_SEPARATOR}\nMSG: {dep}\n{dep_text}")
            add_deps(dep_text, dep_pkg)

    add_deps(root, pkg)
    return "".join(parts)


@cache
def type_hash(type_name: str) -> str:
    """The ``RIHS01_...`` type hash rosidl computed for ``type_name`` (``pkg/msg/Type``).

    Raises:
        FileNotFoundError: The type's ``.json`` type description is not installed.
        KeyError: The file has no hash for the type.
    """
    pkg, name = _split_type(type_name)
    full = f"{pkg}/msg/{name}"
    data = json.loads(find_interface_file(full, ".json").read_text())
    for entry in data.get("type_hashes", []):
        if entry.get("type_name") == full:
            return str(entry["hash_string"])
    msg = f"no type hash for {full} in its type description file"
    raise KeyError(msg)
