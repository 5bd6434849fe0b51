"""Running a study: its cases as Dask tasks on a ``distributed`` cluster — a
``LocalCluster`` sized to the machine by default, or any running scheduler by address —
or one after the other in this process (``serial``, the reference).

Each distinct design is one task (:func:`.task.compute_design`, keyed by its digest, so
cases and even studies on the same scheduler share it); each case is one task depending on
its design (:func:`.task.run_case`). Rows are stored as they come (:class:`.store.ResultStore`);
cases whose row is there and ``ok`` are not run again, a failed case is. A worker that dies
mid-case costs that case a rerun elsewhere (the scheduler's own fault tolerance); a case
whose task fails anyway (its worker died too often, a design that cannot be made) gets an
``error`` row and the study goes on.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .errors import StudyError
from .store import ResultStore
from .task import base_row, compute_design, design_request, run_case

if TYPE_CHECKING:
    from .spec import Case, Spec

__all__ = ["Outcome", "Progress", "run_study"]

Log = Callable[[str], None]


def _stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


@dataclasses.dataclass
class Outcome:
    """What a run of a study did.

    Attributes:
        path: the table (``DIR/results.parquet``).
        total: cases of the study; done_before: ``ok`` rows already there.
        computed: cases run now (failed ones included); failed: rows of the table whose
            status is ``error``.
        interrupted: stopped by SIGINT before every case ran.
        where: the cluster (or ``serial``).
        wall_s: how long the run took; startup_s: of which until the cluster was up.
    """

    path: Path
    total: int
    done_before: int
    computed: int
    failed: int
    interrupted: bool
    where: str
    wall_s: float = math.nan
    startup_s: float = 0.0


class Progress:
    """Cases done, rate and ETA on the terminal: a line at most every ``every`` seconds
    (and the last one)."""

    def __init__(self, total: int, log: Log = _stderr, every: float = 2.0) -> None:
        self.total, self.log, self.every = total, log, every
        self.done = self.failed = 0
        self.t0 = time.monotonic()
        self._last = -1.0e9

    def __call__(self, ok: bool) -> None:
        """One more case finished (``ok``: without error)."""
        self.done += 1
        self.failed += not ok
        now = time.monotonic()
        if now - self._last < self.every and self.done < self.total:
            return
        self._last = now
        el = now - self.t0
        rate = self.done / el if el > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else float("nan")
        failed = f", {self.failed} failed" if self.failed else ""
        self.log(f"  {self.done}/{self.total} cases{failed}, {60 * rate:.3g} cases/min, "
                 f"elapsed {_span(el)}, ETA {_span(eta)}")


def _span(s: float) -> str:
    if math.isnan(s):
        return "?"
    if s < 120:
        return f"{s:.0f} s"
    return f"{s / 60:.0f} min" if s < 7200 else f"{s / 3600:.1f} h"


class _Writer:
    """Rows to the store: a part per finished case; the parts merged into the table every
    ``compact_every`` parts (the table of a long study stays one file)."""

    def __init__(self, store: ResultStore, compact_every: int = 200) -> None:
        self.store, self.compact_every, self.parts = store, compact_every, 0

    def add(self, row: dict[str, Any]) -> None:
        self.store.append([row])
        self.parts += 1
        if self.parts >= self.compact_every:
            self.store.consolidate()
            self.parts = 0


def run_study(spec: Spec, out_dir: str | Path, *, scheduler: str | None = None,
              workers: int | None = None, serial: bool = False,
              log: Log = _stderr) -> Outcome:
    """Run the cases of ``spec`` that ``out_dir`` has no ``ok`` row of; write the table.

    Args:
        spec: the study; out_dir: its folder (``results.parquet`` and the parts).
        scheduler: address of a running Dask scheduler (``tcp://host:8786``); None: a
            ``LocalCluster`` of ``workers`` single-threaded worker processes (default: one
            per core).
        serial: run the cases here, one after the other, without Dask.
        log: where progress lines go (default stderr).

    Raises:
        StudyError: the folder holds another study; the scheduler cannot be reached.
    """
    t0 = time.monotonic()
    cases = spec.cases()
    store = ResultStore(out_dir, spec.name, _spec_record(spec))
    known = store.rows()
    todo = [c for c in cases if known.get(c.case_id, {}).get("status") != "ok"]
    done_before = len(cases) - len(todo)
    log(f"study {spec.name}: {len(cases)} cases, {done_before} done, {len(todo)} to compute")
    progress = Progress(len(todo), log)
    writer = _Writer(store)
    where = ["serial"]  # the cluster's description once it is up (also when interrupted)
    interrupted = False
    ready = [time.monotonic()]
    try:
        if todo and serial:
            _serial(spec, todo, writer, progress)
        elif todo:
            _distributed(spec, todo, writer, progress, scheduler, workers, log, ready, where)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        path = store.consolidate()
    rows = store.rows()
    failed = sum(1 for c in cases if rows.get(c.case_id, {}).get("status") == "error")
    return Outcome(path, len(cases), done_before, progress.done, failed, interrupted, where[-1],
                   time.monotonic() - t0, ready[-1] - t0)


def _spec_record(spec: Spec) -> dict[str, Any]:
    return {"study": spec.name, "source": spec.source, "blade": spec.blade,
            "axes": {k: list(v) for k, v in spec.axes.items()}, "fixed": spec.fixed,
            **spec.settings()}


def _serial(spec: Spec, todo: list[Case], writer: _Writer, progress: Progress) -> None:
    designs: dict[str, bytes] = {}
    for case in todo:
        req = design_request(spec, case)
        try:
            if req.digest not in designs:
                designs[req.digest] = compute_design(req)
            row = run_case(spec, case, designs[req.digest])
        except Exception as exc:  # the design failed: every case of it is an error row
            row = _error_row(spec, case, exc)
        writer.add(row)
        progress(row["status"] == "ok")


def _error_row(spec: Spec, case: Case, exc: BaseException) -> dict[str, Any]:
    row = base_row(spec, case, design_request(spec, case).digest)
    row.update(status="error", error=f"{type(exc).__name__}: {exc}".splitlines()[0],
               elapsed_s=float("nan"))
    return row


def _cluster(scheduler: str | None, workers: int | None) -> tuple[Any, Any, str]:
    """(client, cluster or None, description)."""
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError, ValueError) as exc:
            msg = f"cannot reach the Dask scheduler at {scheduler} ({exc})"
            raise StudyError(msg) from None
        n = len(client.scheduler_info(n_workers=-1).get("workers", {}))
        return client, None, f"the scheduler {scheduler} ({n} workers now)"
    import dask

    n = workers or os.cpu_count() or 1
    with dask.config.set(_worker_settings()):  # the nannies keep them for their restarts
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=":0")  # a free port, not a fixed one
    client = Client(cluster)
    link = f", dashboard {client.dashboard_link}" if _has_dashboard() else ""
    return client, cluster, f"a LocalCluster of {n} worker processes{link}"


def _worker_settings() -> dict[str, Any]:
    """Dask's settings for the LocalCluster's workers, less two that slow a case down.

    - ``MALLOC_TRIM_THRESHOLD_`` (Dask sets 64 KiB in every worker it spawns, to return
      freed memory to the OS): setting it at all turns off glibc's adaptive mmap threshold,
      so each of a case's large numpy temporaries is mmap'ed, zero-filled and unmapped
      again. ``bench/bench_study.py`` prints the direct calls' time with and without it.
    - the statistical profiler, which samples every thread's stack each 10 ms under the GIL.
    """
    import dask

    environ = dict(dask.config.get("distributed.nanny.pre-spawn-environ", default={}) or {})
    environ.pop("MALLOC_TRIM_THRESHOLD_", None)
    return {"distributed.nanny.pre-spawn-environ": environ,
            "distributed.worker.profile.enabled": False}


def _has_dashboard() -> bool:
    """The dashboard needs bokeh (not a dependency: ``pip install bokeh`` to have it)."""
    import importlib.util

    return importlib.util.find_spec("bokeh") is not None


def _distributed(spec: Spec, todo: list[Case], writer: _Writer, progress: Progress,
                 scheduler: str | None, workers: int | None, log: Log,
                 ready: list[float], where_out: list[str]) -> None:
    from distributed import as_completed

    client, cluster, where = _cluster(scheduler, workers)  # a LocalCluster's workers are up
    ready.append(time.monotonic())
    where_out.append(where)
    log(f"  on {where}")
    try:
        designs: dict[str, Any] = {}
        futures: dict[str, tuple[Any, Case]] = {}
        for case in todo:
            req = design_request(spec, case)
            if req.digest not in designs:
                designs[req.digest] = client.submit(compute_design, req, pure=False,
                                                    key=f"design-{req.digest}")
            fut = client.submit(run_case, spec, case, designs[req.digest], pure=False,
                                key=f"case-{case.case_id}")
            futures[fut.key] = (fut, case)
        pending = [f for f, _ in futures.values()]
        for fut, result in as_completed(pending, with_results=True, raise_errors=False):
            case = futures.pop(fut.key)[1]
            row = result if isinstance(result, dict) else _error_row(spec, case, result)
            writer.add(row)
            progress(row["status"] == "ok")
            fut.release()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()

