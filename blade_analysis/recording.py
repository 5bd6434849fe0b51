"""The data of one run: from a recording (MCAP) or from a direct-call loop result.

Topics read (names from :mod:`blade_ros.topics`, matched with or without a namespace):
``sensor_voltages`` → us, ``disturbance`` → w, ``actuator_command`` → ua, ``plant_state``
→ node states, ``dither`` → the dither voltage (its ``ua`` field; absent without a
dither). Messages are ordered by the step index k; the sampling period comes from the
``blade_run`` metadata (``rate_hz``), else the attached design file's rate, else the header
stamps. The blade and the design come from the recording's attachments (a blade YAML, a
design ``.npz`` as ``blade loop --record`` attaches it) when present; open or closed loop
from the ``user.loop.open_loop`` entry of ``blade_run``.

Time series: (n_samples, n_channels), sample k at t = k·dt; node states
(n_samples, n_nodes, 12) = [F, M, V, Ω] (B frame) per node.

Files are opened, decoded and written by :mod:`blade_ros` only (:class:`blade_ros.bag_reader.
Recording`, :func:`blade_ros.bag_writer.write_loop_series`); this module turns their messages into a
:class:`RunData` and back.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import tempfile
import zipfile
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from blade_loop.faults import FaultError, fault_onset
from blade_model import provenance
from blade_model.blade import Blade, blade_from_dict, parse_yaml
from blade_model.designfile import DesignFile, DesignFileError, load_design

from .errors import AnalysisError
from .subspace import FloatArray

if TYPE_CHECKING:
    from blade_loop.direct import LoopResult

__all__ = ["LoopInfo", "MeasuredRun", "RunData", "loop_info", "read_recording",
           "write_recording"]

_log = logging.getLogger(__name__)

SENSOR, DISTURBANCE, COMMAND, PLANT_STATE, DITHER = (
    "sensor_voltages", "disturbance", "actuator_command", "plant_state", "dither")


@dataclasses.dataclass(frozen=True)
class RunData:
    """The time series and the provenance of one run.

    Attributes:
        source: the recording's path or a description ("direct-call loop").
        dt: sampling period (s).
        us: (n, n_sensors) sensor voltages (V).
        w: (n, 6 N) applied disturbance (N, N m) or None (not recorded).
        ua: (n, n_actuators) actuator voltages (V) or None.
        node_states: (n, n_nodes, 12) [F, M, V, Ω] at ``nodes`` or None.
        nodes: 1-based FE node numbers of ``node_states``.
        metadata: the recording's metadata records (name → key → value).
        blade: the blade (from an attachment or the caller) or None.
        design: the design file (from an attachment) or None.
        open_loop: True/False when known (metadata ``mode``), else None.
        dither: (n, n_actuators) the dither voltage the controller added (V), or None (no
            dither ran).
        incomplete: for a recording without a usable summary (its writer was killed), its
            `blade_ros.bag_reader.Recording.recover_hint`: what is missing, where reading
            stopped and the ``blade record --recover`` command; for one whose recorder stopped
            on a write error (a full disk), at which step and why; None otherwise.
    """

    source: str
    dt: float
    us: FloatArray
    w: FloatArray | None = None
    ua: FloatArray | None = None
    node_states: FloatArray | None = None
    nodes: tuple[int, ...] = ()
    metadata: dict[str, dict[str, str]] = dataclasses.field(default_factory=dict)
    blade: Blade | None = None
    design: DesignFile | None = None
    open_loop: bool | None = None
    incomplete: str | None = None
    dither: FloatArray | None = None

    @property
    def n_samples(self) -> int:
        """Number of samples of the run."""
        return int(self.us.shape[0])

    @property
    def duration_s(self) -> float:
        """Length of the run (s)."""
        return self.n_samples * self.dt

    def measured(self) -> MeasuredRun:
        """The measured signals only (sensors, commands, the dither the controller added):
        what identification may use."""
        return MeasuredRun(self.source, self.dt, self.us, self.ua, self.dither)

    def head(self, seconds: float) -> RunData:
        """The first ``seconds`` of the run."""
        return self.segment(0.0, seconds)

    def segment(self, start_s: float, stop_s: float) -> RunData:
        """The samples from ``start_s`` to ``stop_s`` (s of the run; at least one)."""
        a = max(0, min(self.n_samples - 1, round(start_s / self.dt)))
        b = max(a + 1, min(self.n_samples, round(stop_s / self.dt)))

        def cut(x: FloatArray | None) -> FloatArray | None:
            return None if x is None else x[a:b]

        return dataclasses.replace(self, us=self.us[a:b], w=cut(self.w), ua=cut(self.ua),
                                   node_states=cut(self.node_states), dither=cut(self.dither))

    @classmethod
    def from_loop(cls, result: LoopResult, dt: float, *, source: str = "direct-call loop",
                  open_loop: bool | None = None, nodes: tuple[int, ...] = (6,),
                  blade: Blade | None = None, loop: dict[str, str] | None = None) -> RunData:
        """A :class:`~blade_loop.direct.LoopResult` of
        :func:`~blade_loop.direct.run_direct`; ``loop``: its ``loop.*`` entries
        (``plant``, ``structural_damping``, ``design_digest``, ``seed``) as a recording's
        metadata holds them."""
        meta = {"blade_run": {f"loop.{k}": str(v) for k, v in (loop or {}).items()}}
        return cls(source, float(dt), result.us, result.w, result.ua, result.node_states,
                   nodes, meta if loop else {}, blade, None, open_loop, dither=result.dither)


@dataclasses.dataclass(frozen=True)
class MeasuredRun:
    """What a test rig measures of a run: the sensor voltages, the actuator commands and the
    dither the controller added to them (a known excitation, recorded on its own topic).

    Every identification path except the labelled simulation check gets this view of a
    :class:`RunData` (`RunData.measured`): it has no disturbance and no plant state, so an
    identification cannot read them.
    """

    source: str
    dt: float
    us: FloatArray
    ua: FloatArray | None = None
    dither: FloatArray | None = None

    @property
    def n_samples(self) -> int:
        """Number of samples of the run."""
        return int(self.us.shape[0])


@dataclasses.dataclass(frozen=True)
class LoopInfo:
    """What ran: the simulated plant, its ζs, the design, the seed (from the recording's
    ``loop.*`` metadata, else from the attached/given design file with a note saying so).

    Attributes:
        plant_kind: ``linear`` | ``reduced`` | ``nonlinear``.
        structural_damping: ζs of the simulated plant (None: unknown, no design either).
        design_digest: the digest of the design the loop ran (None: unknown).
        seed, duration_s: of the run (seed None: not recorded).
        notes: the fallbacks taken (an old recording without these entries).
        faults: the faults injected in the plant (``loop.faults``, `blade_loop.faults`):
            (spec, onset s), by onset.
    """

    plant_kind: str
    structural_damping: float | None
    design_digest: str | None
    seed: str | None
    duration_s: float
    notes: tuple[str, ...] = ()
    faults: tuple[tuple[str, float], ...] = ()

    def describe(self) -> str:
        """One line for figure captions: plant, ζs, seed, duration, design, faults."""
        zs = "?" if self.structural_damping is None else f"{self.structural_damping:g}"
        dig = "?" if not self.design_digest else self.design_digest[:12]
        seed = "?" if self.seed is None else self.seed
        faults = f", faults {'; '.join(f for f, _ in self.faults)}" if self.faults else ""
        return (f"{self.plant_kind} plant, zeta_s = {zs}, seed {seed}, "
                f"{self.duration_s:g} s, design {dig}{faults}")


def loop_info(run: RunData, design_zs: float | None = None, design_digest: str | None = None
              ) -> LoopInfo:
    """:class:`LoopInfo` of ``run`` from its ``blade_run`` metadata (``user.loop.plant``,
    ``user.loop.structural_damping``, ``user.loop.design_digest``, ``user.loop.seed``, or
    the same without ``user.``), falling back to ``design_zs`` / ``design_digest`` (the
    attached or given design file: the sim node's default ζs is the design's)."""
    meta = run.metadata.get("blade_run", {})

    def get(name: str) -> str | None:
        for key in (f"user.loop.{name}", f"loop.{name}"):
            if meta.get(key):
                return meta[key]
        return None

    notes = []
    kind = get("plant")
    if kind is None:
        kind = "linear"
        notes.append("the run does not record its plant kind (loop.plant): assumed the sim "
                     "node's default, linear")
    zs: float | None = None
    raw = get("structural_damping")
    if raw is not None:
        try:
            zs = float(raw)
        except ValueError:
            zs = None
    if zs is None:
        zs = design_zs
        notes.append("the run does not record the plant's zeta_s (loop.structural_damping): "
                     + ("assumed the design file's" if zs is not None else "unknown")
                     + " (the sim node's default)")
    digest = get("design_digest")
    if digest is None:
        digest = design_digest
        notes.append("the run does not record its design digest (loop.design_digest): "
                     + ("assumed the attached/given design file" if digest else "unknown"))
    faults = []
    for spec in filter(None, (f.strip() for f in (get("faults") or "").split(";"))):
        try:
            faults.append((spec, fault_onset(spec)))
        except FaultError as exc:
            notes.append(f"loop.faults: {exc}: not marked")
    return LoopInfo(kind, zs, digest, get("seed"), run.duration_s, tuple(notes),
                    tuple(sorted(faults, key=lambda f: f[1])))


def _match(topic: str, name: str) -> bool:
    return topic == name or topic.endswith("/" + name)


def _ordered(rows: list[tuple[int, Any]], what: str, path: Path) -> list[Any]:
    rows.sort(key=lambda r: r[0])
    ks = np.array([r[0] for r in rows])
    dup = int(np.count_nonzero(np.diff(ks) == 0)) if ks.size else 0
    if dup:
        first = int(ks[1:][np.diff(ks) == 0][0])
        msg = (f"{path}: topic {what} has {dup} duplicate step indices (first k = {first}): "
               "two runs in one recording (another loop on the same ROS domain?)")
        raise AnalysisError(msg)
    return [r[1] for r in rows]


def read_recording(path: str | Path, *, topics_required: Iterable[str] = (SENSOR,),
                   quiet: bool = False) -> RunData:
    """Read the loop topics of a recording (see the module docstring).

    An incomplete recording (its writer was killed) is read up to where it ends, and it and
    a recording recovered from one (``blade record --recover``) are cut to the steps every
    recorded series has; `RunData.incomplete` says so and names the fix, and is logged as a
    warning unless ``quiet`` (the caller reports it).

    Raises:
        AnalysisError: unreadable or damaged file, a required topic missing or empty,
            inconsistent sample counts; the message names the file and the topic, and for an
            incomplete file also says so and names ``blade record --recover``.
    """
    from blade_ros.bag_reader import Recording
    from blade_ros.errors import McapReadError

    p = Path(path)
    try:
        rec = Recording(p, quiet=True)
    except McapReadError as exc:
        raise AnalysisError(str(exc)) from None
    if rec.recover_hint is not None and not quiet:
        _log.warning("%s", rec.recover_hint)

    def failed(msg: str) -> AnalysisError:
        """``msg``, plus for an incomplete file what it lacks and the fix (the likely cause of
        a topic missing or too short)."""
        hint = rec.recover_hint  # where reading stopped is known only once it was read
        return AnalysisError(msg if hint is None else f"{msg}; {hint}")

    try:
        names = list(rec.topics())
    except McapReadError as exc:
        raise failed(str(exc)) from None
    wanted = {}
    for base in (SENSOR, DISTURBANCE, COMMAND, PLANT_STATE, DITHER):
        hit = [t for t in names if _match(t, base)]
        if hit:
            wanted[hit[0]] = base
    for req in topics_required:
        if req not in wanted.values():
            msg = (f"{p}: topic {req!r} not recorded (topics: {', '.join(sorted(names))})"
                   if names else f"{p}: no topics recorded")
            raise failed(msg)
    rows: dict[str, list[tuple[int, Any]]] = {b: [] for b in wanted.values()}
    stamps: list[tuple[int, int]] = []
    try:
        for topic, msg in rec.values(list(wanted)):
            base = wanted[topic]
            k = int(msg.k)
            if base == SENSOR:
                rows[base].append((k, np.asarray(msg.us, dtype=float)))
                st = msg.header.stamp
                stamps.append((k, int(st.sec) * 1_000_000_000 + int(st.nanosec)))
            elif base == DISTURBANCE:
                rows[base].append((k, np.asarray(msg.w, dtype=float)))
            elif base in (COMMAND, DITHER):
                rows[base].append((k, np.asarray(msg.ua, dtype=float)))
            else:
                block = np.concatenate([np.asarray(getattr(msg, f), dtype=float).reshape(-1, 3)
                                        for f in ("f", "m", "v", "omega")], axis=1)
                rows[base].append((k, (tuple(int(x) for x in msg.nodes), block)))
        metadata = rec.metadata()
        attachments = rec.attachments()
    except McapReadError as exc:
        raise failed(str(exc)) from None
    us_rows = _ordered(rows[SENSOR], SENSOR, p)
    if len(us_rows) < 10:
        msg = f"{p}: topic {SENSOR!r} has only {len(us_rows)} messages"
        raise failed(msg)
    n = len(us_rows)
    stopped = metadata.get("blade_recorder", {}).get("stopped") == "true"
    if rec.recover_hint is not None or "blade_recover" in metadata or stopped:
        # a file cut short (or recovered from one, or whose recorder stopped on a write
        # error) ends each topic at its own last message: keep the steps every series has
        n = min([n, *(len(rows[b]) for b in (DISTURBANCE, COMMAND, DITHER) if rows.get(b))])
    incomplete = rec.recover_hint
    if stopped and incomplete is None:
        why = metadata["blade_recorder"]
        incomplete = (f"{p}: the recording stopped at step {why.get('stopped_at_step') or '?'} "
                      f"({why.get('error') or 'a write error'}); analysed its first {n} steps")
    us = np.vstack(us_rows[:n])

    def series(base: str) -> FloatArray | None:
        if base not in rows or not rows[base]:
            return None
        arr = np.vstack(_ordered(rows[base], base, p))
        if arr.shape[0] < n:
            msg = f"{p}: topic {base!r} has {arr.shape[0]} messages, {SENSOR!r} {n}"
            raise failed(msg)
        out: FloatArray = arr[:n]
        return out

    w, ua, dither = series(DISTURBANCE), series(COMMAND), series(DITHER)
    node_states, nodes = None, ()
    if rows.get(PLANT_STATE):
        ps = _ordered(rows[PLANT_STATE], PLANT_STATE, p)[:n]
        if len(ps) == n:
            nodes = ps[0][0]
            node_states = np.stack([b for _, b in ps])
    run_meta = metadata.get("blade_run", {})
    blade, design = _attached(attachments, p)
    if design is not None and not any(k in run_meta for k in ("rate_hz", "rate")):
        run_meta = {**run_meta, "rate_hz": repr(design.params.rate_hz)}
    dt = _sampling_period(run_meta, stamps, p)
    flag = run_meta.get("user.loop.open_loop", "").lower()
    open_loop = True if flag == "true" else (False if flag == "false" else None)
    if blade is None and design is not None:
        blade = design.blade
    return RunData(str(p), dt, us, w, ua, node_states, nodes, metadata, blade, design,
                   open_loop, incomplete, dither)


def _sampling_period(run_meta: dict[str, str], stamps: list[tuple[int, int]],
                     path: Path) -> float:
    for key in ("rate_hz", "rate"):
        if key in run_meta:
            try:
                rate = float(run_meta[key])
            except ValueError:
                msg = f"{path}: blade_run metadata {key}={run_meta[key]!r} is not a number"
                raise AnalysisError(msg) from None
            if rate > 0:
                return 1.0 / rate
    stamps.sort()
    ks = np.array([s[0] for s in stamps], dtype=float)
    ts = np.array([s[1] for s in stamps], dtype=float)
    dk, dtn = np.diff(ks), np.diff(ts)
    ok = dk > 0
    if not np.any(ok) or not np.all(np.isfinite(dtn)):
        msg = f"{path}: cannot tell the sampling period (no rate_hz metadata, no stamps)"
        raise AnalysisError(msg)
    per = float(np.median(dtn[ok] / dk[ok])) * 1e-9
    if not per > 0:
        msg = f"{path}: header stamps of {SENSOR!r} do not advance; add rate_hz metadata"
        raise AnalysisError(msg)
    return per


def _attached(attachments: dict[str, tuple[str, bytes]], path: Path
              ) -> tuple[Blade | None, DesignFile | None]:
    blade = design = None
    for name, (_, data) in attachments.items():
        if name.endswith((".yaml", ".yml")) and blade is None:
            try:
                blade = blade_from_dict(parse_yaml(data.decode()), f"{path}:{name}")
            except (ValueError, UnicodeDecodeError):
                blade = None
        elif name.endswith(".npz") and design is None:
            where = f"{path}:{name}"  # name the recording, not the temporary copy
            with tempfile.TemporaryDirectory() as tmp:
                f = Path(tmp) / name
                f.write_bytes(data)
                try:
                    loaded = load_design(f)
                except DesignFileError:
                    continue
                except (zipfile.BadZipFile, EOFError, KeyError, ValueError) as exc:
                    # numpy reads the members lazily: a damaged archive fails past load_design's
                    # own checks (an attachment written without a CRC, else bag_reader refuses it)
                    msg = (f"{where}: the attached design file is damaged "
                           f"({type(exc).__name__}: {exc})")
                    raise AnalysisError(msg) from None
            design = dataclasses.replace(
                loaded, path=where, blade=blade_from_dict(loaded.meta["blade"], where))
    return blade, design


# --- writing (tests, the bench, and direct-call runs saved for the report) ----------------

def write_recording(path: str | Path, run: RunData, *, metadata: dict[str, str] | None = None,
                    attachments: dict[str, bytes] | None = None) -> Path:
    """Write ``run`` as a rosbag2-layout MCAP of the loop topics (one message per step).

    Header stamps are k·dt (sim time); a ``blade_run`` metadata record holds ``rate_hz``,
    ``mode``, the software version and ``metadata``. Needs the installed msgs_schema
    definitions (tools/setup_ros.sh). The writing is :func:`blade_ros.bag_writer.write_loop_series`.
    """
    from blade_ros.bag_writer import write_loop_series

    run_meta = {"software_version": provenance.version(), "rate_hz": repr(1.0 / run.dt),
                "source": run.source, **(metadata or {})}
    if run.open_loop is not None:
        run_meta["user.loop.open_loop"] = str(run.open_loop).lower()
    return write_loop_series(
        Path(path), run.dt, run.us, w=run.w, ua=run.ua, node_states=run.node_states,
        nodes=run.nodes, dither=run.dither, run_metadata=run_meta, attachments=attachments,
        library="blade_analysis")


def blade_attachment(blade: Blade) -> bytes:
    """The blade's validated content as YAML-compatible JSON text (for an attachment)."""
    return json.dumps(dict(blade.data), default=float, indent=1).encode()
