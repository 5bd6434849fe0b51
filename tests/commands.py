"""The commands of this venv that tests run as child processes."""

from __future__ import annotations

import sys
from pathlib import Path

#: The venv's `blade` command (``pip install -e .`` puts it there).
BLADE = str(Path(sys.prefix) / "bin" / "blade")
