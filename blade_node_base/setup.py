"""ament_python build of the ROS 2 package ``blade_node_base`` (stock workspace: ``colcon build``).

This folder is the Python package itself (``blade_node_base/__init__.py`` is next to this file), so
``package_dir`` maps ``blade_node_base`` to ``.``: a copy install (``colcon build``) puts the
modules in ``site-packages/blade_node_base``. ``colcon build --symlink-install`` cannot link it
(colcon links every ``package_dir`` entry into the package's build folder, and ``.`` is that folder
itself): it installs a copy then and says so in one line (``Develop``, ``symlink_install_note``).
Name, version, description, maintainer and license are package.xml's.

No executable: the base library of the three loop node packages.
"""

from __future__ import annotations

import os
import sys
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import ClassVar

from setuptools import setup  # type: ignore[import-untyped]
from setuptools.command.develop import develop  # type: ignore[import-untyped]

PACKAGE = "blade_node_base"
MANIFEST = ET.parse(Path(__file__).resolve().with_name("package.xml")).getroot()
MAINTAINER = MANIFEST.find("maintainer")

# `colcon build --symlink-install` would link package_dir's "." into the package's build folder,
# which is that folder itself (colcon stops with an OSError traceback). colcon first asks
# `setup.py --help develop` whether `develop --editable` exists and installs a copy if not; so
# `develop` here has no --editable, and the copy install says so in one line. (colcon shows the
# install's output, not the question's: a marker in colcon's build folder carries it over.)
SYMLINK_NOTE = (f"{PACKAGE}: colcon build --symlink-install cannot link this package (its "
                "folder is the Python package itself): installed as a copy; rebuild it after "
                "an edit")


class Develop(develop):  # type: ignore[misc]
    """``setup.py develop`` without ``--editable``: a symlink install falls back to a copy."""

    user_options: ClassVar[list[tuple[str, str | None, str]]] = [
        o for o in develop.user_options if o[0] != "editable"]
    boolean_options: ClassVar[list[str]] = [o for o in develop.boolean_options
                                            if o != "editable"]


def symlink_install_note(argv: list[str]) -> None:
    """Under colcon (its build folder's ``prefix_override`` on ``PYTHONPATH``): leave the
    marker when colcon asks for ``develop``'s options (a symlink install only), print the note
    in the install that follows."""
    build = next((Path(p).parent for p in os.environ.get("PYTHONPATH", "").split(os.pathsep)
                  if Path(p).name == "prefix_override"), None)
    if build is None or not build.is_dir():
        return
    marker = build / "symlink-install-refused"
    if argv[1:2] == ["--help-commands"]:  # every colcon build asks this first
        marker.unlink(missing_ok=True)
    elif argv[1:3] == ["--help", "develop"]:
        marker.write_text(SYMLINK_NOTE + "\n")
    elif "install" in argv and marker.is_file():
        print(SYMLINK_NOTE, file=sys.stderr)
        marker.unlink()


symlink_install_note(sys.argv)

setup(
    name=PACKAGE,
    version=MANIFEST.findtext("version"),
    description=" ".join(MANIFEST.findtext("description", "").split()),
    maintainer=None if MAINTAINER is None else MAINTAINER.text,
    maintainer_email=None if MAINTAINER is None else MAINTAINER.get("email"),
    license=MANIFEST.findtext("license"),
    packages=[PACKAGE],
    package_dir={PACKAGE: "."},
    package_data={PACKAGE: ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    cmdclass={"develop": Develop},
)
