"""ament_python build of the ROS 2 package ``blade_bringup`` (stock workspace: ``colcon build``).

This folder is the Python package itself (``blade_bringup/__init__.py`` is next to this file),
so ``package_dir`` maps ``blade_bringup`` to ``.``: a copy install (``colcon build``) puts the
modules in ``site-packages/blade_bringup``. ``colcon build --symlink-install`` is not supported:
colcon links every ``package_dir`` entry into the package's build folder, and ``.`` is that
folder itself. Name, version, description, maintainer and license are package.xml's.

No executable. The launch file (``ros2 launch blade_bringup loop.launch.py``, from ``launch/``)
and the example parameter files (``params/``) go to ``share/blade_bringup/launch`` and
``share/blade_bringup/params``.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from glob import glob
from pathlib import Path

from setuptools import setup  # type: ignore[import-untyped]

PACKAGE = "blade_bringup"
MANIFEST = ET.parse(Path(__file__).resolve().with_name("package.xml")).getroot()
MAINTAINER = MANIFEST.find("maintainer")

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
        (f"share/{PACKAGE}/launch", sorted(glob("launch/*.launch.py"))),
        (f"share/{PACKAGE}/params", sorted(glob("params/*.yaml"))),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
)
