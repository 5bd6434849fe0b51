"""ament_python build of the ROS 2 package ``estimator_node`` (stock workspace: ``colcon build``).

This folder is the Python package itself (``estimator_node/__init__.py`` is next to this file),
so ``package_dir`` maps ``estimator_node`` to ``.``: a copy install (``colcon build``) puts the
modules in ``site-packages/estimator_node``. ``colcon build --symlink-install`` is not
supported: colcon links every ``package_dir`` entry into the package's build folder, and ``.``
is that folder itself. Name, version, description, maintainer and license are package.xml's.

Executable ``ros2 run estimator_node estimator``, the name `blade_ros.ament_layout` gives it in
the project's venv.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from setuptools import setup  # type: ignore[import-untyped]

PACKAGE = "estimator_node"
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
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    entry_points={
        "console_scripts": [
            "estimator = estimator_node.main:main",
        ],
    },
)
