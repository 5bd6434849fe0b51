"""Shared fixtures. Reference numbers come from the paper's tables or closed forms."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

SHARED_TABLES = Path(__file__).resolve().parents[1].parent / "shared" / "paper" / "tables.json"


@pytest.fixture(scope="session")
def paper() -> dict[str, Any]:
    """The paper's tables (packaged copy; checked against ../shared when present)."""
    from blade_model.validation import paper_tables

    return paper_tables()


def shared_tables() -> dict[str, Any] | None:
    if SHARED_TABLES.is_file():
        data: dict[str, Any] = json.loads(SHARED_TABLES.read_text())
        return data
    return None
