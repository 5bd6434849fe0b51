"""The project's structure: package and module imports form no cycle, node packages do not
import each other, only blade_ros touches CDR and MCAP, only blade_ros.rcl_compat touches
rclpy's and rcl's internals, nobody uses another package's private names, one version
everywhere, and the README's layout table lists the tree."""

from __future__ import annotations

import ast
import re
import sys
import tomllib
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())
PACKAGES = tuple(sorted(p.rstrip("*") for p in
                        PYPROJECT["tool"]["setuptools"]["packages"]["find"]["include"]))
NODE_PACKAGES = ("blade_sim_node", "estimator_node", "lqr_node")
#: Third-party modules that read or write CDR / MCAP: only blade_ros may import them.
STORAGE_MODULES = ("mcap", "mcap_ros2", "rosbags")


@dataclass(frozen=True)
class Import:
    """One import statement of a project module (TYPE_CHECKING-only imports excluded)."""

    source: str  # importing module, dotted
    target: str  # imported module, dotted (absolute)
    names: tuple[str, ...]  # names imported from it (``from X import a, b``)
    line: int


def _module_name(path: Path) -> str:
    rel = path.relative_to(REPO).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((REPO / pkg).rglob("*.py")):
            out[_module_name(path)] = path
    return out


MODULES = _modules()


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _walk(body: list[ast.stmt]) -> Iterator[ast.stmt]:
    """Every statement, recursively, except the bodies of ``if TYPE_CHECKING:``."""
    for node in body:
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            yield from _walk(node.orelse)
            continue
        yield node
        for field in ("body", "orelse", "finalbody", "handlers"):
            sub = getattr(node, field, None)
            if isinstance(sub, list):
                yield from _walk([s for s in sub if isinstance(s, ast.stmt)] +
                                 [s for h in sub if isinstance(h, ast.ExceptHandler)
                                  for s in h.body])


def _imports(module: str, path: Path) -> Iterator[Import]:
    tree = ast.parse(path.read_text(), str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in _walk(tree.body):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield Import(module, alias.name, (), node.lineno)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join([*base, *([node.module] if node.module else [])])
            else:
                target = node.module or ""
            names = tuple(a.name for a in node.names)
            # ``from pkg import module`` imports the submodule
            subs = [f"{target}.{n}" for n in names if f"{target}.{n}" in MODULES]
            yield Import(module, target, tuple(n for n in names if f"{target}.{n}" not in MODULES),
                         node.lineno)
            for sub in subs:
                yield Import(module, sub, (), node.lineno)


IMPORTS = [imp for mod, path in MODULES.items() for imp in _imports(mod, path)]


def _top(name: str) -> str:
    return name.split(".", maxsplit=1)[0]


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one member (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    sys.setrecursionlimit(10_000)

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_walker_sees_the_project() -> None:
    assert "blade_model.control" in MODULES
    assert any(i.source == "lqr_node.node" and i.target == "blade_node_base.node"
               for i in IMPORTS)


def test_no_import_cycle_between_packages() -> None:
    graph: dict[str, set[str]] = {}
    for i in IMPORTS:
        a, b = _top(i.source), _top(i.target)
        if a != b and b in PACKAGES:
            graph.setdefault(a, set()).add(b)
    assert _cycles(graph) == []


def test_no_import_cycle_between_modules() -> None:
    graph: dict[str, set[str]] = {}
    for i in IMPORTS:
        target = i.target
        while target and target not in MODULES:
            target = target.rpartition(".")[0]
        if not target or target == i.source:
            continue
        # importing a package runs its __init__: that is an edge to the package module
        graph.setdefault(i.source, set()).add(target)
    # a package's __init__ re-exporting its submodules is not a cycle of its own
    pruned = {a: {b for b in bs if not (a.startswith(b + ".") and
                                        MODULES[b].name == "__init__.py")}
              for a, bs in graph.items()}
    assert _cycles(pruned) == []


def test_node_packages_do_not_import_each_other() -> None:
    bad = [f"{i.source}:{i.line} imports {i.target}" for i in IMPORTS
           if _top(i.source) in NODE_PACKAGES and _top(i.target) in NODE_PACKAGES
           and _top(i.source) != _top(i.target)]
    assert bad == []


def test_the_loop_layer_has_no_transport() -> None:
    """blade_loop is the loop's semantics without transport: it imports neither rclpy nor
    the ROS side of the project, and the core imports nothing above it."""
    ros = ("rclpy", "blade_ros", "blade_node_base", "blade_bringup", *NODE_PACKAGES,
           *STORAGE_MODULES)
    bad = [f"{i.source}:{i.line} imports {i.target}" for i in IMPORTS
           if _top(i.source) == "blade_loop" and _top(i.target) in ros]
    core = [f"{i.source}:{i.line} imports {i.target}" for i in IMPORTS
            if _top(i.source) == "blade_model" and _top(i.target) in PACKAGES
            and _top(i.target) != "blade_model"]
    assert bad == []
    assert core == []


#: Size limits (lines): the node modules are adapters between DDS and the loop layer.
NODE_MODULE_LINES = {"blade_sim_node.node": 300, "lqr_node.node": 300,
                     "estimator_node.node": 150}
MODULE_LINES = 700


def test_node_modules_are_adapters_and_no_module_is_too_long() -> None:
    lines = {m: len(p.read_text().splitlines()) for m, p in MODULES.items()}
    assert {m: lines[m] for m, n in NODE_MODULE_LINES.items() if lines[m] > n} == {}
    assert {m: n for m, n in lines.items() if n > MODULE_LINES} == {}


def test_only_blade_ros_touches_cdr_and_mcap() -> None:
    bad = [f"{i.source}:{i.line} imports {i.target}" for i in IMPORTS
           if _top(i.target) in STORAGE_MODULES and _top(i.source) != "blade_ros"]
    cdr = [f"{i.source}:{i.line} imports {i.target}" for i in IMPORTS
           if i.target in ("blade_ros.cdr", "struct") and _top(i.source) not in
           ("blade_ros", "blade_node_base")]
    assert bad == []
    assert cdr == []


#: The one module allowed to use rclpy's / rcl's private names.
RCL_COMPAT = "blade_ros.rcl_compat"
#: Attributes that reach into rclpy's internals: an entity's C handle, the subscription's
#: callback kind, the handles' methods.
RCLPY_PRIVATE_ATTRIBUTES = frozenset({
    "handle", "_callback_type", "call_timer", "is_timer_ready", "service_take_request",
    "_rclpy", "rclpy_implementation", "implementation_singleton", "_rclpy_pybind11"})
#: Modules of rclpy's C extension.
RCLPY_PRIVATE_MODULES = ("implementation_singleton", "_rclpy_pybind11")
#: A native ROS library named in a string (a ctypes load of rcl, rcutils or rmw).
ROS_LIBRARY = re.compile(r"\blib(rcl|rcutils|rmw)\w*\.so|^(lib)?(rcl|rcutils|rmw)$")


def _rclpy_internals(tree: ast.AST) -> Iterator[tuple[int, str]]:
    """(line, what) of every use of rclpy's / rcl's private names in ``tree``."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and node.attr in RCLPY_PRIVATE_ATTRIBUTES:
            yield node.lineno, f".{node.attr}"
        elif isinstance(node, ast.Name) and node.id == "_rclpy":
            yield node.lineno, node.id
        elif isinstance(node, ast.ImportFrom | ast.Import):
            modules = [a.name for a in node.names]
            if isinstance(node, ast.ImportFrom):
                modules = [f"{node.module or ''}.{m}" for m in modules]
            modules += [a.asname for a in node.names if a.asname]
            for m in modules:
                if any(p in m.split(".") for p in (*RCLPY_PRIVATE_MODULES, "_rclpy")):
                    yield node.lineno, f"import {m}"
        elif (isinstance(node, ast.Constant) and isinstance(node.value, str)
              and ROS_LIBRARY.search(node.value)):
            yield node.lineno, repr(node.value)


def test_rclpy_internals_are_used_in_rcl_compat_only() -> None:
    bad = [f"{mod}:{line} uses {what}" for mod, path in MODULES.items() if mod != RCL_COMPAT
           for line, what in _rclpy_internals(ast.parse(path.read_text(), str(path)))]
    assert bad == [], ("rclpy / rcl internals belong in blade_ros/rcl_compat.py (add a "
                       "public function there): " + "; ".join(bad))
    # the scanner sees them where they are
    found = {what for _, what in _rclpy_internals(ast.parse(MODULES[RCL_COMPAT].read_text()))}
    assert {".handle", "._callback_type", ".call_timer", "'librcl.so'", "'librcutils.so'",
            "import rclpy.impl.implementation_singleton.rclpy_implementation",
            "import _rclpy"} <= found, found


def test_no_private_name_of_another_package_is_used() -> None:
    bad = []
    for i in IMPORTS:
        if _top(i.target) == _top(i.source):
            continue
        private = [p for p in i.target.split(".") if _private(p)]
        names = [n for n in i.names if _private(n)]
        if private or names:
            bad.append(f"{i.source}:{i.line} uses {i.target} {names}")
    # attribute access on an imported module: ``import blade_ros.recorder as r; r._x``
    for mod, path in MODULES.items():
        tree = ast.parse(path.read_text())
        aliases = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                for a in node.names:
                    if f"{node.module}.{a.name}" in MODULES:
                        aliases[a.asname or a.name] = f"{node.module}.{a.name}"
            elif isinstance(node, ast.Import):
                for a in node.names:
                    aliases[a.asname or a.name.split(".")[0]] = a.name
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and node.attr.startswith("_")
                    and not node.attr.startswith("__") and isinstance(node.value, ast.Name)
                    and node.value.id in aliases
                    and _top(aliases[node.value.id]) != _top(mod)):
                bad.append(f"{mod}:{node.lineno} uses {aliases[node.value.id]}.{node.attr}")
    assert bad == []


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def test_one_version_everywhere() -> None:
    """pyproject.toml is the version; every ROS package.xml repeats it (the format needs a
    literal) and the code reads it from the installed metadata."""
    from blade_model import __version__

    version = PYPROJECT["project"]["version"]
    xmls = [*sorted(REPO.glob("*/package.xml")),
            *sorted(REPO.glob("blade_ros/packaging/*/package.xml"))]
    assert len(xmls) >= 6
    for xml in xmls:
        assert ET.parse(xml).getroot().findtext("version") == version, xml
    assert __version__ == version
    pattern = re.compile(r"""__version__\s*=\s*["']""")
    assert [p for p in MODULES.values() if pattern.search(p.read_text())] == []


def test_every_package_is_typed() -> None:
    data = PYPROJECT["tool"]["setuptools"].get("package-data", {})
    for pkg in PACKAGES:
        assert (REPO / pkg / "py.typed").is_file(), pkg
        assert "py.typed" in data.get(pkg, []), pkg


def _layout_rows() -> dict[str, str]:
    text = (REPO / "README.md").read_text()
    section = text.split("## Layout", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 2 and cells[0].startswith("`"):
            for path in re.findall(r"`([^`]+)`", cells[0]):
                rows[path.rstrip("/")] = cells[1]
    return rows


@pytest.mark.multiprocess
def test_readme_layout_table_matches_the_tree() -> None:
    rows = _layout_rows()
    folders = {p.name for p in REPO.iterdir() if p.is_dir() and not p.name.startswith(".")
               and p.name not in ("out", "build") and any(p.iterdir())
               and (REPO / ".git").exists()}
    tracked = {f.split("/")[0] for f in _tracked()}
    folders &= tracked
    assert set(rows) == folders
    # every core module the table names exists, and every core module is named
    core = rows["blade_model"]
    named = set(re.findall(r"`([a-z0-9_]+\.py)`", core))
    have = {p.name for p in (REPO / "blade_model").glob("*.py")} - {"__init__.py"}
    assert named == have


def _tracked() -> list[str]:
    import subprocess

    out = subprocess.run(["git", "-C", str(REPO), "ls-files"], capture_output=True, text=True,
                         check=False)
    if out.returncode != 0:
        pytest.skip("not a git checkout")
    return out.stdout.splitlines()


#: Files of tests/core that check the core as a whole against an outside reference (named by
#: it, as the README's Tests section says) rather than one module.
CORE_REFERENCE_TESTS = {"test_closed_forms.py", "test_python_control_crosscheck.py"}


def test_core_tests_are_named_after_the_module_they_test() -> None:
    """tests/core/test_<module>.py (or test_<module>_<topic>.py) for blade_model/<module>.py,
    apart from the reference checks the README names."""
    modules = {p.stem for p in (REPO / "blade_model").glob("*.py")} - {"__init__"}
    stray = []
    for path in sorted((REPO / "tests" / "core").glob("test_*.py")):
        stem = path.stem.removeprefix("test_")
        if path.name not in CORE_REFERENCE_TESTS and not any(
                stem == m or stem.startswith(f"{m}_") for m in modules):
            stray.append(path.name)
    assert stray == [], f"tests/core files named after no blade_model module: {stray}"
