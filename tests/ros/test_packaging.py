"""Packages a stock ROS 2 workspace builds: each ament_python package has its
setuptools build (setup.py, setup.cfg, resource marker) with the executables of the venv's
ament layout, a package.xml that declares what its code imports (every dependency resolvable),
and blade_bringup a launch file and example parameter files the nodes accept."""

from __future__ import annotations

import ast
import importlib
import importlib.util
import inspect
import json
import re
import subprocess
import sys
import tomllib
import xml.etree.ElementTree as ET
from collections.abc import Iterator, Mapping
from functools import cache
from pathlib import Path
from typing import Any

import pytest
import yaml

from blade_ros.ament_layout import PACKAGES as AMENT_PACKAGES
from blade_ros.ament_layout import data_files as layout_data_files
from blade_ros.params import ParamSpec

REPO = Path(__file__).resolve().parents[2]
#: The ament_python packages: name -> folder (holding setup.py and package.xml).
PACKAGE_DIRS = {
    "blade_node_base": "blade_node_base",
    "blade_sim_node": "blade_sim_node",
    "estimator_node": "estimator_node",
    "lqr_node": "lqr_node",
    "blade_bringup": "blade_bringup",
    "blade_recorder": "blade_ros/packaging/blade_recorder",
}
#: The Python package each one's code is (blade_recorder's is the blade_ros library).
CODE = {**{name: name for name in PACKAGE_DIRS}, "blade_recorder": "blade_ros"}
#: ROS packages of this repository (the six above and the msgs_schema interfaces).
REPO_PACKAGES = {ET.parse(p).getroot().findtext("name"): p.parent
                 for p in [*REPO.glob("*/package.xml"),
                           *REPO.glob("blade_ros/packaging/*/package.xml")]}
#: Libraries of the active-blade-loop distribution (pip) that are no ROS package.
PIP_LIBRARIES = ("blade_model", "blade_loop", "blade_ros")
#: rosdep keys used here -> the Python modules they provide.
ROSDEP_MODULES = {
    "python3-numpy": ("numpy",),
    "python3-yaml": ("yaml",),
    "python3-scipy": ("scipy",),
    "python3-numba": ("numba",),
    "mcap-ros2-support": ("mcap_ros2", "mcap"),  # a pip rosdep key; mcap comes with it
}
ROSDEP_KEY = {module: key for key, modules in ROSDEP_MODULES.items() for module in modules}
#: ROS packages only a launch file needs; not installed in this venv.
LAUNCH_PACKAGES = ("launch", "launch_ros", "ros2launch")
BRINGUP = REPO / "blade_bringup"
LAUNCH_FILE = BRINGUP / "launch" / "loop.launch.py"
#: (package, executable) pairs the launch file starts.
LAUNCHED = {("blade_sim_node", "blade_sim"), ("estimator_node", "estimator"),
            ("lqr_node", "lqr"), ("blade_recorder", "record")}
#: The example parameter file of each launched executable.
EXAMPLE_FILES = {"blade_sim_node/blade_sim": "plant.yaml",
                 "estimator_node/estimator": "estimator.yaml", "lqr_node/lqr": "lqr.yaml",
                 "blade_recorder/record": "recorder.yaml"}


def _pkg_dir(name: str) -> Path:
    return REPO / PACKAGE_DIRS[name]


def _manifest(name: str) -> ET.Element:
    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))
    return ET.parse(_pkg_dir(name) / "package.xml", parser).getroot()


def _exec_depends(name: str) -> list[str]:
    return [e.text or "" for e in _manifest(name).iter("exec_depend")]


def _comments(name: str) -> list[str]:
    return [e.text or "" for e in _manifest(name).iter(ET.Comment)]  # type: ignore[arg-type]


def _depends_closure(name: str) -> set[str]:
    """``name``'s exec_depends and, through the repository's packages, theirs."""
    out: set[str] = set()
    todo = [name]
    while todo:
        for dep in _exec_depends(todo.pop()):
            if dep not in out:
                out.add(dep)
                if dep in PACKAGE_DIRS:
                    todo.append(dep)
    return out


def _is_ros_package(name: str) -> bool:
    return (name in REPO_PACKAGES or name in LAUNCH_PACKAGES
            or (Path(sys.prefix) / "share" / name / "package.xml").is_file())


# -- imports of the code (ast) ---------------------------------------------------------------
def _optional(node: ast.Try) -> bool:
    """``try: import x`` / ``except ImportError:``: x is optional."""
    return any(h.type is not None and {"ImportError", "ModuleNotFoundError"}
               & {n.id for n in ast.walk(h.type) if isinstance(n, ast.Name)}
               for h in node.handlers)


def _statements(body: list[ast.stmt]) -> Iterator[ast.stmt]:
    """Every statement, recursively, but for ``if TYPE_CHECKING:`` blocks and the bodies of
    ``try`` blocks that catch ImportError (optional imports)."""
    for node in body:
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            yield from _statements(node.orelse)
            continue
        if isinstance(node, ast.Try) and _optional(node):
            yield from _statements([*node.orelse, *node.finalbody])
            for handler in node.handlers:
                yield from _statements(handler.body)
            continue
        yield node
        for field in ("body", "orelse", "finalbody", "handlers"):
            for sub in getattr(node, field, None) or []:
                if isinstance(sub, ast.ExceptHandler):
                    yield from _statements(sub.body)
                elif isinstance(sub, ast.stmt):
                    yield from _statements([sub])


def _imports(path: Path, module: str) -> Iterator[str]:
    """Every module ``path`` (module ``module``) imports, absolute (``from a import b``: a and
    a.b, which may be a module)."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in _statements(ast.parse(path.read_text()).body):
        if isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            target = node.module or ""
            if node.level:
                parts = package.split(".")
                target = ".".join([*parts[: len(parts) - node.level + 1],
                                   *([node.module] if node.module else [])])
            yield target
            yield from (f"{target}.{alias.name}" for alias in node.names)


def _module_file(module: str) -> Path | None:
    base = REPO.joinpath(*module.split("."))
    for path in (base / "__init__.py", base.with_suffix(".py")):
        if path.is_file():
            return path
    return None


def _code_files(name: str) -> dict[str, Path]:
    """The modules of package ``name``'s code (not its setup.py)."""
    code = CODE[name]
    return {(code if p.stem == "__init__" else f"{code}.{p.stem}"): p
            for p in sorted((REPO / code).glob("*.py")) if p.name != "setup.py"}


def _top(module: str) -> str:
    return module.partition(".")[0]


@cache
def _reached(name: str) -> tuple[frozenset[str], frozenset[str]]:
    """Top-level modules package ``name``'s code imports: (directly, and through the pip-only
    libraries it imports, module by module)."""
    own = CODE[name]
    direct: set[str] = set()
    indirect: set[str] = set()
    todo = [(m, p, True) for m, p in _code_files(name).items()]
    seen: set[str] = set()
    while todo:
        module, path, is_own = todo.pop()
        if module in seen:
            continue
        seen.add(module)
        for target in _imports(path, module):
            top = _top(target)
            if top in sys.stdlib_module_names or top == "__future__":
                continue
            if top in PIP_LIBRARIES or top == own:
                parts = target.split(".")
                for i in range(1, len(parts) + 1):
                    sub = ".".join(parts[:i])
                    file = _module_file(sub)
                    if file is not None:
                        todo.append((sub, file, is_own and top == own))
            if top != own:
                (direct if is_own else indirect).add(top)
    return frozenset(direct), frozenset(indirect - direct)


def _requirement_modules() -> set[str]:
    """Import names of the distribution's requirements (pyproject.toml)."""
    names = {"pyyaml": "yaml", "mcap-ros2-support": "mcap_ros2"}
    out = set()
    for req in tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]:
        dist = re.split(r"[<>=!~;\[ ]", req, maxsplit=1)[0].lower()
        out.add(names.get(dist, dist.replace("-", "_")))
    return out


# -- setup.py as setuptools sees it -----------------------------------------------------------
_INTROSPECT = """
import json, setuptools
from distutils.core import run_setup
d = run_setup("setup.py", script_args=["--name"], stop_after="init")
print(json.dumps({"packages": d.packages, "package_dir": d.package_dir,
                  "package_data": d.package_data, "data_files": d.data_files,
                  "entry_points": d.entry_points or {}}))
"""


@cache
def _setup_options(name: str) -> dict[str, Any]:
    res = subprocess.run([sys.executable, "-c", _INTROSPECT], cwd=_pkg_dir(name),
                         capture_output=True, text=True, timeout=60, check=False)
    assert res.returncode == 0, res.stderr
    out: dict[str, Any] = json.loads(res.stdout.strip().splitlines()[-1])
    return out


def _console_scripts(name: str) -> dict[str, str]:
    scripts = _setup_options(name)["entry_points"].get("console_scripts", [])
    return dict(tuple(part.strip() for part in s.split("=", 1)) for s in scripts)


# -- (a) each package ---------------------------------------------------------------------------
@pytest.mark.parametrize("name", PACKAGE_DIRS)
def test_setup_files_of_a_stock_ament_python_package(name: str) -> None:
    folder = _pkg_dir(name)
    assert (folder / "setup.py").is_file()
    cfg = (folder / "setup.cfg").read_text().split()
    assert cfg == ["[develop]", f"script_dir=$base/lib/{name}",
                   "[install]", f"install_scripts=$base/lib/{name}"]
    marker = folder / "resource" / name
    assert marker.is_file()
    assert marker.read_text() == ""


@pytest.mark.multiprocess
@pytest.mark.parametrize("name", PACKAGE_DIRS)
def test_setup_py_name_is_the_package_name(name: str) -> None:
    res = subprocess.run([sys.executable, "setup.py", "--name"], cwd=_pkg_dir(name),
                         capture_output=True, text=True, timeout=60, check=False)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip().splitlines()[-1] == name


@pytest.mark.multiprocess
@pytest.mark.parametrize("name", PACKAGE_DIRS)
def test_setup_installs_the_modules_index_entry_manifest_and_executables(name: str) -> None:
    opts = _setup_options(name)
    folder = _pkg_dir(name)
    if name == "blade_recorder":  # its code, blade_ros, comes with the pip distribution
        assert opts["packages"] == []
    else:  # the folder is the package
        assert opts["packages"] == [name]
        assert opts["package_dir"] == {name: "."}
        assert (folder / "__init__.py").is_file()
        assert "py.typed" in opts["package_data"][name]
    data = dict(opts["data_files"])
    assert data["share/ament_index/resource_index/packages"] == [f"resource/{name}"]
    assert data[f"share/{name}"] == ["package.xml"]
    for sources in data.values():
        for source in sources:
            assert (folder / source).is_file(), source
    if name == "blade_bringup":
        assert data["share/blade_bringup/launch"] == ["launch/loop.launch.py"]
        assert data["share/blade_bringup/params"] == sorted(
            f"params/{p.name}" for p in (BRINGUP / "params").glob("*.yaml"))
    # the venv's ament layout installs the same files (share/ the same everywhere)
    layout = next(p for p in AMENT_PACKAGES if p.name == name)
    assert REPO / layout.folder == folder
    assert [(dest, list(sources)) for dest, sources in opts["data_files"]] == \
        layout_data_files(layout)
    # the executables: those of the venv's ament layout (`ros2 run` the same everywhere)
    scripts = _console_scripts(name)
    assert scripts == {exe.name: exe.target for exe in layout.executables}
    for target in scripts.values():
        module, _, function = target.partition(":")
        assert callable(getattr(importlib.import_module(module), function)), target


@pytest.mark.parametrize("name", PACKAGE_DIRS)
def test_package_xml_is_format_3_and_names_the_package(name: str) -> None:
    root = _manifest(name)
    assert root.tag == "package"
    assert root.get("format") == "3"
    assert root.findtext("name") == name
    assert root.findtext("export/build_type") == "ament_python"
    layout = next(p for p in AMENT_PACKAGES if p.name == name)
    assert REPO / layout.package_xml == _pkg_dir(name) / "package.xml"


@pytest.mark.parametrize("name", PACKAGE_DIRS)
def test_every_exec_depend_resolves(name: str) -> None:
    """A package of this repository, a ROS package importable here, a rosdep key whose modules
    import, or a launch package the package's launch files need."""
    deps = _exec_depends(name)
    assert deps
    assert len(deps) == len(set(deps)), deps
    launch_imports = {_top(t) for f in sorted((_pkg_dir(name) / "launch").glob("*.launch.py"))
                      for t in _imports(f, "launch_file")}
    for dep in deps:
        if dep in REPO_PACKAGES:
            continue
        if dep in ROSDEP_MODULES:
            for module in ROSDEP_MODULES[dep]:
                importlib.import_module(module)
        elif dep in LAUNCH_PACKAGES:  # ros2launch: the `ros2 launch` command
            assert dep in launch_imports or (dep == "ros2launch" and bool(launch_imports)), dep
        else:
            assert importlib.util.find_spec(dep) is not None, f"{name}: {dep} not importable"
            assert _is_ros_package(dep), f"{name}: {dep} is no ROS package"


@pytest.mark.parametrize("name", PACKAGE_DIRS)
def test_package_xml_declares_what_the_code_imports(name: str) -> None:
    """Direct imports: exec_depends of the package itself (rosdep keys for Python libraries);
    the pip-only libraries in an XML comment; what those import: ROS packages through the
    dependencies, Python libraries with the distribution's requirements."""
    deps = set(_exec_depends(name))
    closure = _depends_closure(name)
    direct, indirect = _reached(name)
    pip_comments = [c for c in _comments(name) if "pip-only" in c and "active-blade-loop" in c]
    missing = []
    for top in sorted(direct):
        if top in PIP_LIBRARIES:
            if not any(top in c for c in pip_comments):
                missing.append(f"{top} (a pip-only comment naming it)")
        elif top in CODE.values() or _is_ros_package(top):
            package = next((n for n, c in CODE.items() if c == top), top)
            if package not in deps:
                missing.append(package)
        elif ROSDEP_KEY.get(top) not in deps:
            missing.append(f"{ROSDEP_KEY.get(top, '?')} for import {top}")
    requirements = _requirement_modules()
    for top in sorted(indirect - set(PIP_LIBRARIES)):  # the distribution has them all
        if _is_ros_package(top) or top in CODE.values():
            package = next((n for n, c in CODE.items() if c == top), top)
            if package not in closure and package != name:
                missing.append(f"{package} (imported through {PIP_LIBRARIES})")
        elif top not in requirements and ROSDEP_KEY.get(top) not in closure:
            missing.append(f"{top} (neither a requirement of the distribution nor declared)")
    assert missing == [], f"{name}/package.xml lacks {missing}"


def test_the_import_scan_sees_the_code() -> None:
    direct, indirect = _reached("lqr_node")
    assert {"blade_node_base", "blade_loop", "blade_model"} <= direct
    assert "estimator_node" not in direct  # node packages import none of the others
    assert {"rclpy", "scipy", "numpy"} <= indirect | direct
    direct, _ = _reached("blade_recorder")
    assert {"rclpy", "mcap", "yaml", "blade_model"} <= direct
    assert "blade_ros" not in direct


# -- the nodes: code names and declared parameters ----------------------------------------------
@cache
def _nodes() -> dict[str, tuple[str, Mapping[str, ParamSpec]]]:
    """(package, executable) -> (node name in the code, its declared parameters)."""
    from blade_node_base.design import DESIGN_PARAMETERS
    from blade_ros import recorder
    from blade_sim_node.node import SIM_PARAMETERS, BladeSimNode
    from estimator_node.node import ESTIMATOR_PARAMETERS, EstimatorNode
    from lqr_node.node import LQR_PARAMETERS, LqrNode

    def name(cls: type) -> str:
        default: str = inspect.signature(cls).parameters["name"].default
        return default

    return {
        "blade_sim_node/blade_sim": (name(BladeSimNode), {**DESIGN_PARAMETERS, **SIM_PARAMETERS}),
        "estimator_node/estimator": (name(EstimatorNode),
                                     {**DESIGN_PARAMETERS, **ESTIMATOR_PARAMETERS}),
        "lqr_node/lqr": (name(LqrNode), {**DESIGN_PARAMETERS, **LQR_PARAMETERS}),
        "blade_recorder/record": (recorder.NODE_NAME, recorder.PARAMETERS),
    }


# -- (b) the launch file --------------------------------------------------------------------------
def _launch_tree() -> ast.Module:
    return ast.parse(LAUNCH_FILE.read_text(), str(LAUNCH_FILE))


def _calls(tree: ast.AST, function: str) -> list[ast.Call]:
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call)
            and isinstance(n.func, ast.Name) and n.func.id == function]


def _launched_nodes() -> dict[tuple[str, str], dict[str, Any]]:
    """Per (package, executable) of a ``Node(...)``: its name, parameter files, and the keys
    of its parameter dictionaries."""
    out: dict[tuple[str, str], dict[str, Any]] = {}
    for call in _calls(_launch_tree(), "Node"):
        kw = {k.arg: k.value for k in call.keywords}
        files: list[str] = []
        keys: list[str] = []
        params = kw.get("parameters")
        assert isinstance(params, ast.List)
        for item in params.elts:
            if isinstance(item, ast.Call):  # _params_file("x.yaml")
                files += [_literal(a) for a in item.args]
            elif isinstance(item, ast.Dict):
                keys += [_literal(k) for k in item.keys]
        pair = (_literal(kw.get("package")), _literal(kw.get("executable")))
        assert pair not in out
        out[pair] = {"name": _literal(kw.get("name")), "files": files, "keys": keys}
    return out


def _literal(node: ast.AST | None) -> str:
    """The string literal ``node`` is (the test reads literals only)."""
    assert isinstance(node, ast.Constant), None if node is None else ast.unparse(node)
    assert isinstance(node.value, str), node.value
    return node.value


def test_launch_file_starts_the_loop_executables() -> None:
    """Executables of the venv's ament layout, which are those of the setup.py files
    (test_setup_installs_the_modules_index_entry_manifest_and_executables)."""
    nodes = _launched_nodes()
    assert set(nodes) == LAUNCHED
    layout = {(p.name, e.name) for p in AMENT_PACKAGES for e in p.executables}
    assert set(nodes) <= layout


def test_launch_file_names_the_code_nodes_and_existing_params_files() -> None:
    for (package, executable), node in _launched_nodes().items():
        code_name, declared = _nodes()[f"{package}/{executable}"]
        assert node["name"] == code_name
        assert node["files"] == [EXAMPLE_FILES[f"{package}/{executable}"]]
        path = BRINGUP / "params" / node["files"][0]
        assert path.is_file()
        assert list(yaml.safe_load(path.read_text())) == [code_name]  # its section
        undeclared = set(node["keys"]) - set(declared) - {"use_sim_time"}
        assert undeclared == set(), (package, undeclared)


def test_launch_arguments_mode_and_use_sim_time() -> None:
    tree = _launch_tree()
    declared = {}
    for call in _calls(tree, "DeclareLaunchArgument"):
        first = call.args[0]
        assert isinstance(first, ast.Constant)
        declared[first.value] = {k.arg: k.value for k in call.keywords}
    used = {a.value for function in ("LaunchConfiguration", "_text")
            for call in _calls(tree, function) for a in call.args
            if isinstance(a, ast.Constant)}
    assert {"mode", "use_sim_time", "design_file", "params_dir"} <= used
    assert used <= set(declared), used - set(declared)  # no typo'd argument
    mode_choices = declared["mode"]["choices"]
    assert isinstance(mode_choices, ast.List)
    assert [ast.literal_eval(c) for c in mode_choices.elts] == ["lockstep", "realtime"]
    default = ast.unparse(declared["use_sim_time"]["default_value"])
    assert "lockstep" in default
    assert "'true'" in default
    topology = declared["topology"]
    assert isinstance(topology["choices"], ast.List)
    assert [ast.literal_eval(c) for c in topology["choices"].elts] == ["three-node", "fused"]
    assert "realtime" in ast.unparse(topology["default_value"])  # fused there, as blade loop
    nodes = _launched_nodes()
    sim_time = {pair for pair, node in nodes.items() if "use_sim_time" in node["keys"]}
    assert sim_time == LAUNCHED - {("blade_sim_node", "blade_sim")}  # the plant is the clock
    assert all("mode" in node["keys"] for node in nodes.values())
    design = {"design_file", "delay_steps", "auth_key_file"}  # one design, one key: the loop's
    assert all(design <= set(node["keys"]) for pair, node in nodes.items()
               if pair[0] != "blade_recorder")
    assert "topology" in nodes["lqr_node", "lqr"]["keys"]  # three-node | fused


def test_launch_file_imports_only_what_blade_bringup_declares() -> None:
    tops = {_top(t) for t in _imports(LAUNCH_FILE, "launch_file")} - {"__future__"}
    tops -= set(sys.stdlib_module_names)
    assert tops <= {*_exec_depends("blade_bringup"), "blade_bringup"}, tops  # and its own code
    assert {"launch", "launch_ros", "blade_bringup"} <= tops  # blade_bringup.launch_checks


# -- (c) the example parameter files ------------------------------------------------------------
def _params_files() -> list[Path]:
    files = sorted((BRINGUP / "params").glob("*.yaml"))
    assert [p.name for p in files] == ["estimator.yaml", "lqr.yaml", "plant.yaml",
                                       "recorder.yaml"]
    return files


def _type_ok(value: Any, default: Any) -> bool:
    """Whether rclpy takes ``value`` for a parameter declared with ``default`` (no int for a
    float, no bool for an int; a list of the default's item type)."""
    if isinstance(default, list):
        return (isinstance(value, list) and bool(value)
                and all(_type_ok(v, default[0]) for v in value))
    return type(value) is type(default)


@pytest.mark.parametrize("path", _params_files(), ids=lambda p: p.name)
def test_every_params_file_key_is_a_declared_parameter_of_its_node(path: Path) -> None:
    data = yaml.safe_load(path.read_text())
    by_name = dict(_nodes().values())
    assert len(data) == 1
    ((node_name, section),) = data.items()
    assert node_name in by_name, f"{path.name}: section {node_name!r} is no node name"
    assert list(section) == ["ros__parameters"]
    declared = by_name[node_name]
    values = section["ros__parameters"]
    assert values
    for key, value in values.items():
        assert key in declared, f"{path.name}: {key} is not a parameter of {node_name}"
        assert _type_ok(value, declared[key].default), (path.name, key, value)


def test_the_distribution_ships_the_launch_and_params_files() -> None:
    """pyproject.toml's package-data of blade_bringup covers them (a wheel install has them
    too)."""
    from fnmatch import fnmatch

    setuptools = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    patterns = setuptools["package-data"]["blade_bringup"]
    files = [LAUNCH_FILE, *_params_files()]
    for path in files:
        rel = path.relative_to(BRINGUP).as_posix()
        assert any(fnmatch(rel, pattern) for pattern in patterns), rel


# -- (d) the nodes take the files ---------------------------------------------------------------
@pytest.fixture
def params_context(request: pytest.FixtureRequest) -> Iterator[Any]:
    """An rclpy context whose ROS arguments are ``--params-file params/<request.param>``."""
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(args=["test", "--ros-args", "--params-file",
                     str(BRINGUP / "params" / request.param)], context=ctx)
    try:
        yield ctx
    finally:
        if ctx.ok():
            rclpy.shutdown(context=ctx)


@pytest.mark.parametrize("params_context", ["recorder.yaml"], indirect=True)
def test_the_recorder_runs_on_its_example_file(params_context: Any, tmp_path: Path) -> None:
    from blade_ros.recorder import PARAMETERS, create_recorder

    out = tmp_path / "r.mcap"
    rec = create_recorder(params_context, {"output": str(out)})
    try:
        example = yaml.safe_load((BRINGUP / "params" / "recorder.yaml").read_text())
        expected = example["blade_recorder"]["ros__parameters"]
        assert rec.params["topics"] == expected["topics"] != PARAMETERS["topics"].default
        for key, value in expected.items():
            if key != "output":  # given here: wins over the file
                assert rec.params[key] == value, key
        subscribed = sorted(s.topic_name.lstrip("/") for s in rec.subscriptions)
        assert subscribed == sorted(t.lstrip("/") for t in expected["topics"])
        rec.finalize()
    finally:
        rec.node.destroy_node()  # type: ignore[no-untyped-call]
    assert out.is_file()


@pytest.mark.parametrize(("params_context", "package"), [
    (EXAMPLE_FILES[package], package)
    for package in ("blade_sim_node/blade_sim", "estimator_node/estimator", "lqr_node/lqr")
], indirect=["params_context"])
def test_a_loop_node_declares_its_example_file_values(params_context: Any,
                                                        package: str) -> None:
    """The declaration `LoopNode` makes (`blade_ros.params.declare` of the design and node
    parameters) on a node of the code's name takes every value of the file."""
    from rclpy.node import Node

    from blade_ros.params import declare

    name, declared = _nodes()[package]
    path = BRINGUP / "params" / EXAMPLE_FILES[package]
    expected = yaml.safe_load(path.read_text())[name]["ros__parameters"]
    node = Node(name, context=params_context)
    try:
        values = declare(node, declared)
    finally:
        node.destroy_node()  # type: ignore[no-untyped-call]
    assert {k: values[k] for k in expected} == expected
    assert any(values[k] != declared[k].default for k in expected), "an example default only"


@pytest.mark.multiprocess
def test_loop_node_processes_accept_their_example_files(tmp_path: Path) -> None:
    """``python -m <pkg>.main --ros-args --params-file params/<file>``: every value of the file
    is declared; the node then stops at the design file this test names (missing, exit 2), the
    first thing it loads after its parameters."""
    missing = tmp_path / "missing.npz"
    procs = {
        module: subprocess.Popen(
            [sys.executable, "-m", module, "--ros-args", "--params-file",
             str(BRINGUP / "params" / file), "-p", f"design_file:={missing}"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for module, file in [("blade_sim_node.main", "plant.yaml"),
                             ("estimator_node.main", "estimator.yaml"),
                             ("lqr_node.main", "lqr.yaml")]
    }
    for module, proc in procs.items():
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 2, (module, err)
        assert f"parameter design_file: {missing}" in err, (module, err)
