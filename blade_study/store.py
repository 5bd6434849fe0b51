"""A study's table: one Parquet file, one row per case, written incrementally so that an
interrupted or failed study resumes where it stopped.

Layout of a study folder ``DIR``:

- ``DIR/results.parquet`` — the table (rows in case order), rewritten from everything known
  when a run ends, is interrupted or fails;
- ``DIR/parts/part-NNNNNN.parquet`` — the rows finished since, a file per batch, written
  atomically (a temporary name, then renamed) while the study runs; merged into the table
  and removed at the end of a run;
- ``DIR/study.json`` — the study's name and spec (a folder holds one study).

A row of a case id found later (a part after the table, a later part) replaces an earlier
one: a failed case that is run again keeps only its new row.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from .errors import StudyError

__all__ = ["ResultStore", "read_rows", "rows_table"]

RESULTS = "results.parquet"
PARTS = "parts"
META_KEY = b"blade_study"


def rows_table(rows: Iterable[dict[str, Any]], meta: dict[str, Any] | None = None) -> Any:
    """A ``pyarrow.Table`` of ``rows`` (dicts): every column any row has, in the order they
    first appear; a row without a column has a null there."""
    import pyarrow as pa

    rows = list(rows)
    names: dict[str, None] = {}
    for r in rows:
        names.update(dict.fromkeys(r))
    table = pa.table({n: pa.array([r.get(n) for r in rows]) for n in names})
    if meta is not None:
        table = table.replace_schema_metadata({META_KEY: json.dumps(meta).encode()})
    return table


def read_rows(path: Path) -> list[dict[str, Any]]:
    """The rows of a Parquet file as dicts (nulls as None).

    Raises:
        StudyError: not a readable Parquet file.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        rows: list[dict[str, Any]] = pq.read_table(path).to_pylist()
    except (OSError, pa.ArrowException) as exc:
        msg = f"{path}: not a readable study table ({exc})"
        raise StudyError(msg) from None
    return rows


def _write(table: Any, path: Path) -> None:
    import pyarrow.parquet as pq

    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    pq.write_table(table, tmp)
    tmp.replace(path)


class ResultStore:
    """The table of the study in ``folder`` (module docstring).

    Args:
        folder: the study folder (created).
        study: the study's name; spec: its spec (recorded in ``study.json`` and the table).

    Raises:
        StudyError: the folder holds another study, or is not writable.
    """

    def __init__(self, folder: str | Path, study: str, spec: dict[str, Any]) -> None:
        self.folder = Path(folder)
        self.meta = {"study": study, "spec": spec}
        meta_path = self.folder / "study.json"
        try:
            (self.folder / PARTS).mkdir(parents=True, exist_ok=True)
            if meta_path.is_file():
                held = json.loads(meta_path.read_text()).get("study")
                if held != study:
                    msg = (f"{self.folder}: holds the study {held!r}, not {study!r} (choose "
                           "another -o DIR)")
                    raise StudyError(msg)
            meta_path.write_text(json.dumps(self.meta, indent=1) + "\n")
        except (OSError, ValueError, AttributeError) as exc:
            if isinstance(exc, StudyError):
                raise
            msg = f"{self.folder}: cannot hold a study ({exc})"
            raise StudyError(msg) from None
        self._seq = max((int(p.stem.split("-")[1]) for p in self._parts()), default=0)

    @property
    def path(self) -> Path:
        """``DIR/results.parquet``."""
        return self.folder / RESULTS

    def _parts(self) -> list[Path]:
        return sorted((self.folder / PARTS).glob("part-*.parquet"))

    def rows(self) -> dict[str, dict[str, Any]]:
        """Every row known, by case id (later rows replace earlier ones)."""
        out: dict[str, dict[str, Any]] = {}
        sources = ([self.path] if self.path.is_file() else []) + self._parts()
        for src in sources:
            for row in read_rows(src):
                out[str(row["case_id"])] = row
        return out

    def append(self, rows: list[dict[str, Any]]) -> None:
        """Write ``rows`` as the next part (atomically)."""
        if not rows:
            return
        self._seq += 1
        _write(rows_table(rows), self.folder / PARTS / f"part-{self._seq:06d}.parquet")

    def consolidate(self) -> Path:
        """Merge the table and the parts into ``results.parquet`` (rows in case order) and
        remove the parts."""
        parts = self._parts()
        rows = sorted(self.rows().values(), key=lambda r: int(r["case"]))
        _write(rows_table(rows, self.meta), self.path)
        for p in parts:
            p.unlink(missing_ok=True)
        return self.path
