"""The data of one run: from a recording (MCAP) or from a direct-call loop result.

Topics read (names from :mod:`blade_ros.topics`, matched with or without a namespace):
``sensor_voltages`` → us, ``disturbance`` → w, ``actuator_command`` → ua, ``plant_state``
→ node states. Messages are ordered by the step index k; the sampling period comes from the
``blade_run`` metadata (``rate_hz``), else the attached design file's rate, else the header
stamps. The blade and the design come from the recording's attachments (a blade YAML, a
design ``.npz`` as ``blade loop --record`` attaches it) when present; open or closed loop
from the ``user.loop.open_loop`` entry of ``blade_run``.

Time series: (n_samples, n_channels), sample k at t = k·dt; node states
(n_samples, n_nodes, 12) = [F, M, V, Ω] (B frame) per node.
"""

from __future__ import annotations

import dataclasses
import json
import struct
import tempfile
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any

import numpy as np

from blade_model import __version__
from blade_model.blade import Blade, blade_from_dict, parse_yaml
from blade_model.designfile import DesignFile, DesignFileError, load_design

from .errors import AnalysisError
from .ident import FloatArray

if TYPE_CHECKING:
    from blade_model.loop import LoopResult
    from blade_ros.mcap_read import Recording

__all__ = ["RunData", "read_recording", "write_recording"]

SENSOR, DISTURBANCE, COMMAND, PLANT_STATE = (
    "sensor_voltages", "disturbance", "actuator_command", "plant_state")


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

    @property
    def n_samples(self) -> int:
        return int(self.us.shape[0])

    @property
    def duration_s(self) -> float:
        return self.n_samples * self.dt

    def head(self, seconds: float) -> RunData:
        """The first ``seconds`` of the run."""
        n = max(1, min(self.n_samples, round(seconds / self.dt)))
        return dataclasses.replace(
            self, us=self.us[:n], w=None if self.w is None else self.w[:n],
            ua=None if self.ua is None else self.ua[:n],
            node_states=None if self.node_states is None else self.node_states[:n])

    @classmethod
    def from_loop(cls, result: LoopResult, dt: float, *, source: str = "direct-call loop",
                  open_loop: bool | None = None, nodes: tuple[int, ...] = (6,),
                  blade: Blade | None = None) -> RunData:
        """A :class:`~blade_model.loop.LoopResult` of :func:`~blade_model.loop.run_direct`."""
        return cls(source, float(dt), result.us, result.w, result.ua, result.node_states,
                   nodes, {}, blade, None, open_loop)


_SCALAR = {"uint32": ("<I", 4), "float64": ("<d", 8), "uint64": ("<Q", 8), "int32": ("<i", 4)}
_ARRAY = {"float64[]": ("<f8", 8), "uint32[]": ("<u4", 4)}


def _root_fields(definition: str) -> list[tuple[str, str]]:
    """(type, name) of the root message's fields (constants and comments skipped)."""
    out = []
    for line in definition.split("\n" + "=" * 80, maxsplit=1)[0].splitlines():
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        parts = text.split()
        if len(parts) >= 2 and "=" not in parts[1]:
            out.append((parts[0], parts[1]))
    return out


def fast_decoder(definition: str) -> Callable[[bytes], SimpleNamespace] | None:
    """A vectorized decoder for the loop's flat messages, from the schema in the file.

    Handles a root message of ``std_msgs/Header header``, ``uint64 k`` and then scalars
    (uint32, int32, uint64, float64) and arrays (float64[], uint32[]) in little-endian plain
    CDR; returns None for any other layout (the caller then uses mcap_ros2).
    """
    fields = _root_fields(definition)
    if fields[:2] != [("std_msgs/Header", "header"), ("uint64", "k")] or not all(
            t in _SCALAR or t in _ARRAY for t, _ in fields[2:]):
        return None
    rest = fields[2:]

    def decode(data: bytes) -> SimpleNamespace:
        if data[:2] != b"\x00\x01":
            msg = "not little-endian plain CDR"
            raise ValueError(msg)
        sec, nanosec, slen = struct.unpack_from("<iII", data, 4)
        pos = 16 + slen

        def align(p: int, n: int) -> int:
            return 4 + ((p - 4 + n - 1) & ~(n - 1))

        pos = align(pos, 8)
        (k,) = struct.unpack_from("<Q", data, pos)
        pos += 8
        vals: dict[str, Any] = {}
        for typ, name in rest:
            if typ in _SCALAR:
                fmt, size = _SCALAR[typ]
                pos = align(pos, size)
                (vals[name],) = struct.unpack_from(fmt, data, pos)
                pos += size
            else:
                dtype, size = _ARRAY[typ]
                pos = align(pos, 4)
                (count,) = struct.unpack_from("<I", data, pos)
                pos += 4
                if count:
                    pos = align(pos, size)
                vals[name] = np.frombuffer(data, dtype=dtype, count=count, offset=pos)
                pos += size * count
        stamp = SimpleNamespace(sec=sec, nanosec=nanosec)
        return SimpleNamespace(header=SimpleNamespace(stamp=stamp), k=k, **vals)

    return decode


def _decoded(rec: Recording, topics: list[str]) -> Iterator[tuple[str, Any]]:
    """(topic, message) with the fast decoder where the schema allows, else mcap_ros2."""
    info = rec.topics()
    fast = {t: fast_decoder(info[t].definition) for t in topics}
    slow = [t for t in topics if fast[t] is None]
    for m in rec.messages(topics):
        dec = fast[m.topic]
        if dec is not None:
            try:
                yield m.topic, dec(m.data)
                continue
            except (ValueError, struct.error):
                slow.append(m.topic)
                fast[m.topic] = None
        from mcap_ros2._dynamic import generate_dynamic

        t = info[m.topic]
        yield m.topic, generate_dynamic(t.type_name, t.definition)[t.type_name](m.data)


class _Indexed:
    """One pass over a complete (summarized) recording through mcap's indexed reader: the
    topics and definitions from the summary, metadata and attachments by their indexes.
    (:class:`blade_ros.mcap_read.Recording` scans the whole file for each of these.)"""

    def __init__(self, path: Path, summary: Any) -> None:
        self.path = path
        self.summary = summary
        self.topics: dict[str, tuple[str, str]] = {}
        for ch in summary.channels.values():
            sc = summary.schemas.get(ch.schema_id)
            if sc is not None:
                self.topics.setdefault(ch.topic, (sc.name, sc.data.decode()))

    def decoded(self, topics: list[str]) -> Iterator[tuple[str, Any]]:
        from mcap.reader import SeekingReader
        from mcap_ros2._dynamic import generate_dynamic

        fast = {t: fast_decoder(self.topics[t][1]) for t in topics}
        slow: dict[str, Any] = {}
        with self.path.open("rb") as f:
            reader = SeekingReader(f)
            for _, ch, m in reader.iter_messages(topics=topics, log_time_order=False):
                dec = fast.get(ch.topic)
                if dec is not None:
                    try:
                        yield ch.topic, dec(m.data)
                        continue
                    except (ValueError, struct.error):
                        fast[ch.topic] = None
                if ch.topic not in slow:
                    name, text = self.topics[ch.topic]
                    slow[ch.topic] = generate_dynamic(name, text)[name]
                yield ch.topic, slow[ch.topic](m.data)

    def metadata(self) -> dict[str, dict[str, str]]:
        from mcap.reader import SeekingReader

        with self.path.open("rb") as f:
            return {r.name: dict(r.metadata) for r in SeekingReader(f).iter_metadata()}

    def attachments(self) -> dict[str, tuple[str, bytes]]:
        from mcap.reader import SeekingReader

        with self.path.open("rb") as f:
            return {r.name: (r.media_type, r.data)
                    for r in SeekingReader(f).iter_attachments()}


def _indexed(path: Path) -> _Indexed | None:
    from mcap.exceptions import McapError
    from mcap.reader import SeekingReader

    try:
        with path.open("rb") as f:
            summary = SeekingReader(f).get_summary()
    except (McapError, EOFError, ValueError):
        return None
    return None if summary is None else _Indexed(path, summary)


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


def read_recording(path: str | Path, *, topics_required: Iterable[str] = (SENSOR,)
                   ) -> RunData:
    """Read the loop topics of a recording (see the module docstring).

    Raises:
        AnalysisError: unreadable file, a required topic missing or empty, inconsistent
            sample counts; the message names the file and the topic.
    """
    from blade_ros.errors import McapReadError
    from blade_ros.mcap_read import Recording

    p = Path(path)
    try:
        rec = Recording(p)
    except McapReadError as exc:
        raise AnalysisError(str(exc)) from None
    fast = _indexed(p) if rec.complete else None
    try:
        names = list(fast.topics) if fast is not None else list(rec.topics())
    except McapReadError as exc:
        raise AnalysisError(str(exc)) from None
    wanted = {}
    for base in (SENSOR, DISTURBANCE, COMMAND, PLANT_STATE):
        hit = [t for t in names if _match(t, base)]
        if hit:
            wanted[hit[0]] = base
    for req in topics_required:
        if req not in wanted.values():
            msg = (f"{p}: topic {req!r} not recorded (topics: {', '.join(sorted(names))})"
                   if names else f"{p}: no topics recorded")
            raise AnalysisError(msg)
    rows: dict[str, list[tuple[int, Any]]] = {b: [] for b in wanted.values()}
    stamps: list[tuple[int, int]] = []
    try:
        stream = fast.decoded(list(wanted)) if fast is not None else _decoded(rec, list(wanted))
        for topic, msg in stream:
            base = wanted[topic]
            k = int(msg.k)
            if base == SENSOR:
                rows[base].append((k, np.asarray(msg.us, dtype=float)))
                st = msg.header.stamp
                stamps.append((k, int(st.sec) * 1_000_000_000 + int(st.nanosec)))
            elif base == DISTURBANCE:
                rows[base].append((k, np.asarray(msg.w, dtype=float)))
            elif base == COMMAND:
                rows[base].append((k, np.asarray(msg.ua, dtype=float)))
            else:
                block = np.concatenate([np.asarray(getattr(msg, f), dtype=float).reshape(-1, 3)
                                        for f in ("f", "m", "v", "omega")], axis=1)
                rows[base].append((k, (tuple(int(x) for x in msg.nodes), block)))
        metadata = fast.metadata() if fast is not None else rec.metadata()
        attachments = fast.attachments() if fast is not None else rec.attachments()
    except McapReadError as exc:
        raise AnalysisError(str(exc)) from None
    us_rows = _ordered(rows[SENSOR], SENSOR, p)
    if len(us_rows) < 10:
        msg = f"{p}: topic {SENSOR!r} has only {len(us_rows)} messages"
        raise AnalysisError(msg)
    us = np.vstack(us_rows)
    n = us.shape[0]

    def series(base: str) -> FloatArray | None:
        if base not in rows or not rows[base]:
            return None
        arr = np.vstack(_ordered(rows[base], base, p))
        if arr.shape[0] < n:
            msg = f"{p}: topic {base!r} has {arr.shape[0]} messages, {SENSOR!r} {n}"
            raise AnalysisError(msg)
        out: FloatArray = arr[:n]
        return out

    w, ua = series(DISTURBANCE), series(COMMAND)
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
                   open_loop)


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
            with tempfile.TemporaryDirectory() as tmp:
                f = Path(tmp) / name
                f.write_bytes(data)
                try:
                    loaded = load_design(f)
                except DesignFileError:
                    continue
            where = f"{path}:{name}"  # name the recording, not the temporary copy
            design = dataclasses.replace(
                loaded, path=where, blade=blade_from_dict(loaded.meta["blade"], where))
    return blade, design


# --- writing (tests, the bench, and direct-call runs saved for the report) ----------------

def _definitions() -> dict[str, str]:
    from blade_ros.msgdefs import full_definition

    types = ("SensorVoltages", "Disturbance", "ActuatorCommand", "PlantState")
    return {t: full_definition(f"msgs_schema/msg/{t}") for t in types}


def write_recording(path: str | Path, run: RunData, *, metadata: dict[str, str] | None = None,
                    attachments: dict[str, bytes] | None = None) -> Path:
    """Write ``run`` as a rosbag2-layout MCAP of the loop topics (one message per step).

    Header stamps are k·dt (sim time); a ``blade_run`` metadata record holds ``rate_hz``,
    ``mode``, the software version and ``metadata``. Needs the installed msgs_schema
    definitions (tools/setup_ros.sh).
    """
    from mcap_ros2._dynamic import serialize_dynamic

    from blade_ros import topics
    from blade_ros.bag import BagWriter

    defs = _definitions()
    enc = {t: serialize_dynamic(f"msgs_schema/msg/{t}", d)[f"msgs_schema/msg/{t}"]
           for t, d in defs.items()}
    out = BagWriter(Path(path), overwrite=True, library="blade_analysis")
    qos = [topics.qos_settings(topics.QosKind.LOOP)]
    try:
        chans = {
            "SensorVoltages": out.add_topic("/sensor_voltages", "msgs_schema/msg/SensorVoltages",
                                            qos, definition=defs["SensorVoltages"],
                                            topic_type_hash=""),
        }
        if run.w is not None:
            chans["Disturbance"] = out.add_topic(
                "/disturbance", "msgs_schema/msg/Disturbance", qos,
                definition=defs["Disturbance"], topic_type_hash="")
        if run.ua is not None:
            chans["ActuatorCommand"] = out.add_topic(
                "/actuator_command", "msgs_schema/msg/ActuatorCommand", qos,
                definition=defs["ActuatorCommand"], topic_type_hash="")
        if run.node_states is not None:
            chans["PlantState"] = out.add_topic(
                "/plant_state", "msgs_schema/msg/PlantState", qos,
                definition=defs["PlantState"], topic_type_hash="")
        run_meta = {"software_version": __version__, "rate_hz": repr(1.0 / run.dt),
                    "source": run.source, **(metadata or {})}
        if run.open_loop is not None:
            run_meta["user.loop.open_loop"] = str(run.open_loop).lower()
        out.add_metadata("blade_run", run_meta)
        for name, data in (attachments or {}).items():
            out.add_attachment(name, data, "application/octet-stream", 0)
        n_el = 0 if run.w is None else run.w.shape[1] // 6
        for k in range(run.n_samples):
            t_ns = round(k * run.dt * 1e9)
            header = {"stamp": {"sec": t_ns // 1_000_000_000, "nanosec": t_ns % 1_000_000_000},
                      "frame_id": ""}
            out.write(chans["SensorVoltages"],
                      enc["SensorVoltages"]({"header": header, "k": k,
                                             "us": run.us[k].tolist()}), t_ns, t_ns)
            if run.w is not None:
                out.write(chans["Disturbance"], enc["Disturbance"](
                    {"header": header, "k": k, "n_elements": n_el, "w": run.w[k].tolist()}),
                    t_ns, t_ns)
            if run.ua is not None:
                out.write(chans["ActuatorCommand"], enc["ActuatorCommand"](
                    {"header": header, "k": k, "ua_dot": [0.0] * run.ua.shape[1],
                     "ua": run.ua[k].tolist()}), t_ns, t_ns)
            if run.node_states is not None:
                x = run.node_states[k]
                out.write(chans["PlantState"], enc["PlantState"](
                    {"header": header, "k": k, "nodes": list(run.nodes),
                     "f": x[:, 0:3].ravel().tolist(), "m": x[:, 3:6].ravel().tolist(),
                     "v": x[:, 6:9].ravel().tolist(), "omega": x[:, 9:12].ravel().tolist()}),
                    t_ns, t_ns)
    finally:
        out.close()
    return Path(path)


def blade_attachment(blade: Blade) -> bytes:
    """The blade's validated content as YAML-compatible JSON text (for an attachment)."""
    return json.dumps(dict(blade.data), default=float, indent=1).encode()
