"""ament_python build of the ROS 2 package ``blade_recorder`` (stock workspace: ``colcon build``).

Its code is the ``blade_ros`` library two folders up (``blade_ros/recorder.py``,
``blade_ros/cli.py`` and what they use; ``record`` checks the messages it records with
``blade_node_base.recording``, the loop nodes' checks). That library comes with the
``active-blade-loop`` distribution (``pip install`` this repository; see package.xml), as
``blade_model`` does, so
this package installs no module of its own: its ament index entry, package.xml and the
executables ``ros2 run blade_recorder record`` and ``ros2 run blade_recorder replay`` (the names
`blade_ros.ament_layout` gives them in the project's venv). Name, version, description,
maintainer and license are package.xml's.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from setuptools import setup  # type: ignore[import-untyped]

PACKAGE = "blade_recorder"
MANIFEST = ET.parse(Path(__file__).resolve().with_name("package.xml")).getroot()
MAINTAINER = MANIFEST.find("maintainer")

setup(
    name=PACKAGE,
    version=MANIFEST.findtext("version"),
    description=" ".join(MANIFEST.findtext("description", "").split()),
    maintainer=None if MAINTAINER is None else MAINTAINER.text,
    maintainer_email=None if MAINTAINER is None else MAINTAINER.get("email"),
    license=MANIFEST.findtext("license"),
    packages=[],
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    entry_points={
        "console_scripts": [
            "record = blade_node_base.recording:record_main",
            "replay = blade_ros.cli:replay_main",
        ],
    },
)
