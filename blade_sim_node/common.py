"""What the three loop nodes share: the design they load, its digest on the wire, parameter
declaration, input checks with burst logging, diagnostics and the process entry point.

It lives in the plant node's package because the plant node is the root of the node set; the
estimator and LQR nodes import it from here. Nothing here computes physics: designs come from
:mod:`blade_model.designfile` / :func:`blade_model.control.design`, the loop's numerics from
:mod:`blade_model.loop`.

**Design digest on the wire.** Every loop message a node publishes carries the SHA-256 digest
of the design it runs (:func:`blade_model.control.digest`: blade content + design parameters)
as ``header.frame_id``. The plant's ``sensor_voltages`` add the step index of the command it
applied over the previous period: ``"<digest> applied=<j>"`` (``j = -1``: none, zero rate).
A node that receives a loop message of another design refuses it and stops with
:class:`DesignMismatchError` (exit code `EXIT_DESIGN_MISMATCH`), naming both digests — a loop
whose nodes run different designs (a different blade, rate, structural damping, delay ...)
never runs.

**Design source.** Parameter ``design_file`` (written by ``blade design -o``); when empty the
design is computed at start-up from ``blade`` and the design parameters (the plant node needs
only the digest of such a design, not the design itself). With a design file, a design
parameter left at its "unset" default takes the file's value and an explicitly set one must
equal it (else :class:`NodeConfigError`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from rclpy.context import Context
    from rclpy.node import Node

    from blade_model.blade import Blade
    from blade_model.control import DesignParameters

__all__ = [
    "EXIT_CONFIG",
    "EXIT_DESIGN_MISMATCH",
    "EXIT_ERROR",
    "BurstLog",
    "DesignMismatchError",
    "LoopNode",
    "NodeConfigError",
    "NodeDesign",
    "ParamSpec",
    "design_cache_dir",
    "design_for",
    "format_frame",
    "load_node_design",
    "parse_frame",
    "peek_header",
    "percentiles_us",
    "run_main",
]

FloatArray = NDArray[np.float64]

EXIT_ERROR = 1
EXIT_CONFIG = 2
EXIT_DESIGN_MISMATCH = 4

MODES = ("lockstep", "realtime")


class NodeConfigError(ValueError):
    """A node's parameters are invalid or inconsistent (the message names the parameter)."""


class DesignMismatchError(RuntimeError):
    """A peer publishes loop messages of another design (names both digests and the topic)."""


# -- parameters ----------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class ParamSpec:
    """One ROS parameter: default value (fixes its type) and description."""

    default: Any
    description: str


#: Design parameters every node declares (unset sentinels: see the module docstring).
DESIGN_PARAMETERS: dict[str, ParamSpec] = {
    "design_file": ParamSpec("", "design file (.npz) from `blade design -o`; empty: compute "
                             "the design at start-up from `blade` and the parameters below"),
    "blade": ParamSpec("atr", "blade file or packaged blade name (used without design_file)"),
    "modes": ParamSpec(0, "modes kept in the design model (0: design file's, else 13)"),
    "rate_hz": ParamSpec(0.0, "loop rate in Hz (0: design file's, else 1000)"),
    "structural_damping": ParamSpec(-1.0, "structural damping ratio zeta_s of plant and design "
                                    "model (-1: design file's, else 0 as in the paper)"),
    "delay_steps": ParamSpec(-1, "loop delay d in control periods the design compensates "
                             "(-1: design file's, else 0)"),
    "omega": ParamSpec([0.0], "rotor angular velocity WX,WY,WZ in rad/s ([0.0] = unset: the "
                       "design file's, else the blade file's)"),
    "mode": ParamSpec("lockstep", "timing mode: lockstep (sim waits for each command, sim "
                      "time on /clock) | realtime (wall-clock steps, latest command)"),
    "summary_file": ParamSpec("", "write the node's counters as JSON here at shutdown"),
    "diagnostics_period": ParamSpec(1.0, "seconds (wall clock) between diagnostics messages"),
    "burst_quiet": ParamSpec(1.0, "seconds without a rejected message that end a burst "
                             "(rejections are logged once per burst)"),
    "max_step_jump": ParamSpec(1000, "largest accepted forward jump of the step index k "
                               "(a larger one is rejected as malformed)"),
}


def declare(node: Node, specs: Mapping[str, ParamSpec]) -> dict[str, Any]:
    """Declare ``specs`` on ``node`` (with descriptions) and return their values."""
    from rcl_interfaces.msg import ParameterDescriptor  # type: ignore[import-untyped]

    out: dict[str, Any] = {}
    for name, spec in specs.items():
        node.declare_parameter(name, spec.default,
                               ParameterDescriptor(description=spec.description))
        out[name] = node.get_parameter(name).value
    return out


def pub_options() -> dict[str, Any]:
    """Keyword arguments of ``create_publisher`` for the loop topics: no QoS event handlers.

    rclpy adds two event waitables (incompatible QoS / type) per endpoint by default; every
    waitable costs executor time at each wake-up, and every QoS of the loop comes from the one
    table (:mod:`blade_ros.topics`), so they are left out.
    """
    from rclpy.event_handler import PublisherEventCallbacks

    return {"event_callbacks": PublisherEventCallbacks(use_default_callbacks=False)}


def sub_qos(spec: Any, mode: str, realtime_depth: int) -> Any:
    """QoS of a loop subscription: the table's; in realtime mode with a shallow history, so a
    node that fell behind takes the newest messages instead of working through a backlog
    (the estimator bridges dropped sensor steps by predict-only steps, counted)."""
    from blade_ros import topics

    return topics.qos_profile(spec.qos, depth=realtime_depth if mode == "realtime" else None)


def sub_options() -> dict[str, Any]:
    """Keyword arguments of ``create_subscription`` (see :func:`pub_options`)."""
    from rclpy.event_handler import SubscriptionEventCallbacks

    return {"event_callbacks": SubscriptionEventCallbacks(use_default_callbacks=False)}


# -- designs -------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class NodeDesign:
    """The design a node runs on.

    Attributes:
        params: design parameters; digest: :func:`blade_model.control.digest`.
        blade: the blade (from the design file or the blade file).
        arrays: the design's arrays (``Ad, Bd, C, K, M, P_post`` ...); None when only the
            digest was needed (the plant node without a design file).
        source: where it came from (for messages).
    """

    params: DesignParameters
    digest: str
    blade: Blade
    arrays: dict[str, FloatArray] | None
    source: str

    @property
    def dt(self) -> float:
        return self.params.dt

    def array(self, name: str) -> FloatArray:
        if self.arrays is None:
            msg = f"design {self.source} was loaded without its arrays"
            raise NodeConfigError(msg)
        return self.arrays[name]

    def describe(self) -> str:
        p = self.params
        om = "blade file's" if p.omega is None else ",".join(f"{x:g}" for x in p.omega)
        return (f"design {self.digest[:12]} ({self.source}: blade {self.blade.name!r}, "
                f"{p.modes} modes, {p.rate_hz:g} Hz, zeta_s={p.structural_damping:g}, "
                f"delay_steps={p.delay_steps}, omega={om})")


def design_parameters(values: Mapping[str, Any],
                      base: DesignParameters | None = None) -> DesignParameters:
    """DesignParameters from node parameter values (sentinels → ``base`` or the defaults).

    Raises:
        NodeConfigError: an explicitly set value contradicts ``base`` (the design file's).
    """
    from blade_model.control import DesignParameters

    ref = DesignParameters() if base is None else base
    omega_raw = [float(x) for x in values["omega"]]
    explicit: dict[str, Any] = {}
    if int(values["modes"]) != 0:
        explicit["modes"] = int(values["modes"])
    if float(values["rate_hz"]) != 0.0:
        explicit["rate_hz"] = float(values["rate_hz"])
    if float(values["structural_damping"]) != -1.0:
        explicit["structural_damping"] = float(values["structural_damping"])
    if int(values["delay_steps"]) != -1:
        explicit["delay_steps"] = int(values["delay_steps"])
    if omega_raw != [0.0]:
        if len(omega_raw) != 3 or not all(math.isfinite(x) for x in omega_raw):
            msg = f"parameter omega={omega_raw}: expected three finite numbers WX,WY,WZ"
            raise NodeConfigError(msg)
        explicit["omega"] = (omega_raw[0], omega_raw[1], omega_raw[2])
    if base is not None:
        for name, value in explicit.items():
            if getattr(base, name) != value:
                msg = (f"parameter {name}={value!r} contradicts the design file "
                       f"({name}={getattr(base, name)!r}); leave it unset or use another "
                       "design file")
                raise NodeConfigError(msg)
        return base
    params = dataclasses.replace(ref, **explicit)
    try:
        params.validate()
    except ValueError as exc:
        raise NodeConfigError(str(exc)) from None
    return params


def design_cache_dir() -> Path:
    """Where computed designs are cached: ``$BLADE_DESIGN_CACHE`` or the user cache."""
    env = os.environ.get("BLADE_DESIGN_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "active-blade-loop" / "designs"


def design_for(blade_name: str, params: DesignParameters, cache: Path | None = None,
               log: Callable[[str], None] | None = None) -> Path:
    """The design file of ``blade_name`` + ``params``, computed once and cached by digest.

    Raises:
        BladeError / ValueError: bad blade or parameters (from the core).
    """
    from blade_model.blade import load_blade
    from blade_model.control import design, digest
    from blade_model.designfile import DesignFileError, load_design, save_design
    from blade_model.plant import build_plant

    blade = load_blade(blade_name)
    dig = digest(blade.digest(), params)
    folder = design_cache_dir() if cache is None else cache
    path = folder / f"{dig}.npz"
    if path.is_file():
        try:
            if load_design(path).digest == dig:
                return path
        except DesignFileError:
            pass  # a damaged cache entry is recomputed below
    if log is not None:
        log(f"computing the design {dig[:12]} of {blade.name} (cached in {folder}) ...")
    plant = build_plant(blade, None if params.omega is None else np.array(params.omega))
    des = design(plant, params)
    folder.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp")
    save_design(des, blade, tmp)
    tmp.replace(path)
    return path


def load_node_design(values: Mapping[str, Any], need_arrays: bool) -> NodeDesign:
    """The design named by a node's parameters (see the module docstring).

    Raises:
        NodeConfigError: unreadable design file, unknown blade, inconsistent parameters.
    """
    from blade_model.blade import load_blade
    from blade_model.control import design, digest
    from blade_model.designfile import DesignFileError, load_design
    from blade_model.errors import BladeError
    from blade_model.plant import build_plant

    path = str(values["design_file"])
    if path:
        try:
            df = load_design(path)
        except DesignFileError as exc:
            raise NodeConfigError(f"parameter design_file: {exc}") from None
        params = design_parameters(values, df.params)
        return NodeDesign(params, df.digest, df.blade, dict(df.arrays), path)
    params = design_parameters(values)
    try:
        blade = load_blade(str(values["blade"]))
    except (BladeError, OSError) as exc:
        raise NodeConfigError(f"parameter blade: {exc}") from None
    if not need_arrays:
        return NodeDesign(params, digest(blade.digest(), params), blade, None,
                          f"blade {values['blade']}")
    try:
        plant = build_plant(blade, None if params.omega is None else np.array(params.omega))
        des = design(plant, params)
    except (BladeError, ValueError) as exc:
        raise NodeConfigError(f"design from blade {values['blade']!r}: {exc}") from None
    arrays = {"Ad": des.Ad, "Bd": des.Bd, "C": des.C, "K": des.K, "M": des.M,
              "P_post": des.P_post}
    return NodeDesign(params, des.digest, blade, arrays, f"blade {values['blade']}")


# -- the wire: digest in header.frame_id, raw header peek ------------------------------------
def format_frame(digest: str, applied: int | None = None) -> str:
    """``header.frame_id`` of a loop message (see the module docstring)."""
    return digest if applied is None else f"{digest} applied={applied}"


def parse_frame(frame_id: str) -> tuple[str, int | None]:
    """(digest, applied step or None) from ``header.frame_id``.

    Raises:
        ValueError: an ``applied=`` field that is not an integer.
    """
    digest, _, rest = frame_id.partition(" ")
    if not rest:
        return digest, None
    key, _, value = rest.partition("=")
    if key != "applied":
        msg = f"unknown frame_id field {key!r}"
        raise ValueError(msg)
    return digest, int(value)


def peek_header(data: bytes) -> tuple[int, str, int]:
    """(stamp ns, frame_id, k) of a serialized msgs_schema message (plain CDR, see
    :mod:`blade_ros.cdr`) without deserializing it.

    Raises:
        ValueError: not a CDR message starting with a Header and a step index.
    """
    from blade_ros.cdr import stamp_and_step

    stamp, k = stamp_and_step(data)
    little = data[1] == 1
    n = int.from_bytes(data[12:16], "little" if little else "big")
    frame = data[16:16 + max(n - 1, 0)].decode("utf-8", errors="replace")
    return stamp, frame, k


# -- input checks --------------------------------------------------------------------------
class BurstLog:
    """Counts rejected messages per reason and logs each burst once.

    A burst ends after ``quiet`` seconds without a rejection of that reason; the first
    rejection of a burst is logged (with the number suppressed in the previous one).
    """

    def __init__(self, warn: Callable[[str], None], quiet: float) -> None:
        self.warn = warn
        self.quiet = float(quiet)
        self.counts: dict[str, int] = {}
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def reject(self, reason: str, detail: str) -> None:
        """Count one rejected message; log it if it starts a burst."""
        self.counts[reason] = self.counts.get(reason, 0) + 1
        now = time.monotonic()
        last = self._last.get(reason)
        self._last[reason] = now
        if last is not None and now - last < self.quiet:
            self._suppressed[reason] = self._suppressed.get(reason, 0) + 1
            return
        before = self._suppressed.pop(reason, 0)
        more = f" ({before} more in the previous burst)" if before else ""
        self.warn(f"rejected: {detail}{more}; further '{reason}' rejections are counted, "
                  f"not logged, until {self.quiet:g} s pass without one")

    @property
    def total(self) -> int:
        return sum(self.counts.values())


def check_vector(values: Any, length: int, what: str) -> tuple[FloatArray | None, str, str]:
    """(array, "", "") for a finite vector of ``length``; else (None, reason, detail)."""
    arr = np.asarray(values, dtype=float)
    if arr.shape != (length,):
        return None, "wrong_length", f"{what} has {arr.size} entries, expected {length}"
    if not np.all(np.isfinite(arr)):
        bad = int(np.count_nonzero(~np.isfinite(arr)))
        return None, "non_finite", f"{what} has {bad} NaN/Inf entries"
    return arr, "", ""


def percentiles_us(samples_ns: Sequence[int] | FloatArray) -> dict[str, float]:
    """p50 / p99 / max of latencies given in ns, in µs (NaN when there are none)."""
    if len(samples_ns) == 0:
        return {"p50": float("nan"), "p99": float("nan"), "max": float("nan")}
    a = np.asarray(samples_ns, dtype=float) / 1e3
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)),
            "max": float(a.max())}


# -- node base -----------------------------------------------------------------------------
class LoopNode:
    """Mixin of the loop nodes (each node class is ``class X(LoopNode, rclpy.node.Node)``).

    Subclasses call :meth:`setup_common` in ``__init__`` and implement :meth:`counters` and
    :meth:`status`; the base publishes diagnostics, writes the summary file and checks the
    design digest of incoming messages.
    """

    design: NodeDesign
    values: dict[str, Any]
    burst: BurstLog
    finished: bool = False
    fatal: BaseException | None = None

    def setup_common(self, extra: Mapping[str, ParamSpec], need_arrays: bool) -> None:
        node: Any = self
        self.values = declare(node, {**DESIGN_PARAMETERS, **extra})
        mode = str(self.values["mode"])
        if mode not in MODES:
            msg = f"parameter mode={mode!r}: expected one of {', '.join(MODES)}"
            raise NodeConfigError(msg)
        self.mode = mode
        self.design = load_node_design(self.values, need_arrays)
        self.log: Any = node.get_logger()
        self.burst = BurstLog(self.log.warning, float(self.values["burst_quiet"]))
        self.max_jump = int(self.values["max_step_jump"])
        from diagnostic_msgs.msg import DiagnosticArray  # type: ignore[import-untyped]

        from blade_ros import topics

        self._diag_pub = node.create_publisher(
            DiagnosticArray, topics.DIAGNOSTICS.name, topics.qos_profile(topics.DIAGNOSTICS.qos),
            **pub_options())
        from rclpy.clock import Clock
        from rclpy.clock_type import ClockType

        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        period = float(self.values["diagnostics_period"])
        if period > 0:
            node.create_timer(period, self.publish_diagnostics, clock=self.steady)
        self.log.info(f"{self.mode} mode, {self.design.describe()}")

    # to implement
    def counters(self) -> dict[str, Any]:
        raise NotImplementedError

    def status(self) -> tuple[int, str]:
        """(level 0 OK / 1 WARN / 2 ERROR, message)."""
        raise NotImplementedError

    def runtime_counters(self) -> dict[str, Any]:
        """Whether the node follows /clock, its clock's time now (ns), and the SCHED_FIFO
        priority of the thread spinning it (0: the default scheduler)."""
        from blade_ros.rtsched import current_priority

        node: Any = self
        return {"use_sim_time": bool(node.get_parameter("use_sim_time").value),
                "node_time_ns": int(node.get_clock().now().nanoseconds),
                "rt_priority": current_priority()}

    def step_in_order(self, topic: str, k: int, last: int | None) -> bool:
        """Whether step ``k`` on ``topic`` may follow ``last``: a step not after ``last`` is
        rejected as ``stale_step``, a jump beyond ``max_step_jump`` as ``step_jump`` (both
        counted and logged once per burst)."""
        if last is None:
            return True
        if k <= last:
            self.burst.reject("stale_step", f"{topic} k={k}: not after step {last}")
            return False
        if k - last > self.max_jump:
            self.burst.reject("step_jump", f"{topic} k={k}: jumps {k - last} steps after {last}")
            return False
        return True

    def check_digest(self, frame_digest: str, topic: str) -> None:
        """Refuse a message of another design: raises :class:`DesignMismatchError`."""
        if frame_digest == self.design.digest:
            return
        node: Any = self
        msg = (f"{node.get_fully_qualified_name()}: refusing {topic} messages of design "
               f"{frame_digest[:12] or '(none)'}: this node runs {self.design.describe()}; "
               "all loop nodes must load the same design (same blade, rate, structural "
               "damping, delay, modes and weights)")
        err = DesignMismatchError(msg)
        self.fatal = err
        raise err

    def publish_diagnostics(self) -> None:
        """Publish this node's status and counters on ``diagnostics``."""
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        node: Any = self
        level, message = self.status()
        st = DiagnosticStatus()
        st.level = bytes([level])
        st.name = f"{node.get_name()}: {node.get_fully_qualified_name()}"
        st.message = message
        st.hardware_id = self.design.digest
        st.values = [KeyValue(key=k, value=json.dumps(v) if not isinstance(v, str) else v)
                     for k, v in self.counters().items()]
        arr = DiagnosticArray()
        arr.header.stamp = node.get_clock().now().to_msg()
        arr.status = [st]
        self._diag_pub.publish(arr)

    def write_summary(self) -> None:
        """Write :meth:`counters` to ``summary_file`` (atomically) if one is set."""
        path = str(self.values.get("summary_file", ""))
        if not path:
            return
        out = Path(path)
        tmp = out.with_name(out.name + ".tmp")
        tmp.write_text(json.dumps(self.counters(), indent=1, default=_json_default))
        tmp.replace(out)


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    msg = f"not JSON serializable: {type(obj).__name__}"
    raise TypeError(msg)


# -- process entry point -------------------------------------------------------------------
def run_main(name: str, factory: Callable[[Context], Any],
             argv: Sequence[str] | None = None) -> int:
    """Run one node in its own process until SIGINT/SIGTERM or until it finishes, on the
    executor `blade_ros.executor.make_executor` gives (the lean `LoopExecutor` by default).

    ``$BLADE_RT_PRIORITY`` (`blade_ros.rtsched`) > 0 runs every thread of the process under
    SCHED_FIFO at that priority, set before rclpy starts its DDS threads (they inherit it).

    Exit codes: 0 (clean), `EXIT_CONFIG` (bad parameters, a refused real-time priority),
    `EXIT_DESIGN_MISMATCH`, `EXIT_ERROR` (anything else the node reported).
    """
    from blade_ros.rtsched import SchedulingError, realtime_priority

    try:
        with realtime_priority():
            return _run_node(name, factory, list(sys.argv if argv is None else argv))
    except SchedulingError as exc:
        print(f"{name}: {exc}", file=sys.stderr, flush=True)
        return EXIT_CONFIG


def _run_node(name: str, factory: Callable[[Context], Any], args: list[str]) -> int:
    from blade_ros.executor import make_executor, profiled
    from blade_ros.session import ros_session

    code = 0
    node: Any = None
    with ros_session(args) as (context, stop):
        try:
            node = factory(context)
        except NodeConfigError as exc:
            print(f"{name}: {exc}", file=sys.stderr, flush=True)
            return EXIT_CONFIG
        executor = make_executor(context)
        executor.add_node(node)
        try:
            with profiled(name):
                while not stop["signal"] and not (node.finished and not getattr(node, "linger",
                                                                                   False)):
                    executor.spin_once(timeout_sec=0.1)
        except DesignMismatchError as exc:
            print(f"{name}: {exc}", file=sys.stderr, flush=True)
            code = EXIT_DESIGN_MISMATCH
        except NodeConfigError as exc:
            print(f"{name}: {exc}", file=sys.stderr, flush=True)
            code = EXIT_CONFIG
        node.close()
        if node.fatal is not None and code == 0:
            print(f"{name}: {node.fatal}", file=sys.stderr, flush=True)
            code = EXIT_ERROR
        executor.shutdown()
        node.destroy_node()
    return code
