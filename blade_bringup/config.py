"""`LoopConfig`: one run of the loop, and the ROS parameters it gives each node."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

from blade_model.dither import DitherSpec
from blade_model.names import TOPOLOGIES

__all__ = ["RECORDER_PLACES", "TOPOLOGIES", "LoopConfig"]
#: Where the recorder runs: composed into the plant's process (its own topics and the
#: commands it receives go to it without a DDS delivery), or as a process of its own.
RECORDER_PLACES = ("plant", "process")


@dataclasses.dataclass
class LoopConfig:
    """One run of the loop.

    Attributes:
        design_file: the design all nodes load.
        mode: ``lockstep`` | ``realtime``.
        duration: simulated seconds.
        open_loop: zero voltage rate; only the plant node (and the recorder) run.
        seed: noise seed.
        record: MCAP output file (None: no recording).
        overwrite: replace an existing recording.
        sim, estimator, lqr, recorder: extra ROS parameters of each node.
        timeout: wall-clock limit in seconds (None: 120 + 60 x duration).
        parameter_services: give the nodes their ROS parameter services (in-process runs
            leave them out by default: each service is one more entity per executor wake-up).
        metadata: KEY=VALUE entries stored in the recording.
        log_level: ROS log level of in-process nodes (the processes log to files).
        executor: ``loop`` (`blade_ros.executor.LoopExecutor`) or ``rclpy``
            (SingleThreadedExecutor), in every process of the run.
        profile_dir: profile the spin loop of every process (cProfile), writing
            ``<name>.prof`` there (multi-process runs; `blade_ros.executor.profiled`).
        rt_priority: SCHED_FIFO priority of the loop nodes (`blade_ros.rtsched`; 0: the
            default scheduler), realtime mode only (ValueError otherwise): every thread of
            the three node processes (the recorder, off the loop's critical path, keeps the
            default scheduler), or of this process while an in-process run lasts.
        topology: `TOPOLOGIES`.
        recorder_place: `RECORDER_PLACES` (multi-process runs; in-process runs always
            compose it into the plant node).
        key_file: the run's loop key (`blade_node_base.auth`; None: `run_processes` /
            `run_in_process` create one for the run, readable by its owner only).
        launch_prefix: per node name (``blade_sim``, ``estimator``, ``lqr``, ``recorder``), a
            command prefix for its process (e.g. ``["ip", "netns", "exec", "hostA"]``: the
            multi-host test runs the nodes in two network namespaces).
        node_env: per node name, environment variables of its process (e.g. its
            ``ROS_STATIC_PEERS``).
        record_estimates: also record ``modal_estimate``. Off by default: the estimates are
            a deterministic function of what is recorded (the sensor messages carry the
            command the plant applied; the design file is attached), and receiving them
            costs the plant's process a DDS delivery per step (the largest part of the
            recording's CPU there).
        progress: called about twice a second while the loop runs with (steps done, steps
            requested) (None: no progress).
        dither: the dither the LQR node adds to its commands (`blade_model.dither`; default
            off), recorded on ``dither``; a closed loop only (ValueError with ``open_loop``).
            The plant node gets the same ``dither_*`` parameters: its predicted RMS includes
            the dither's part.
    """

    design_file: str
    mode: str = "lockstep"
    duration: float = 1.0
    open_loop: bool = False
    seed: int = 0
    record: str | None = None
    overwrite: bool = False
    sim: dict[str, Any] = dataclasses.field(default_factory=dict)
    estimator: dict[str, Any] = dataclasses.field(default_factory=dict)
    lqr: dict[str, Any] = dataclasses.field(default_factory=dict)
    recorder: dict[str, Any] = dataclasses.field(default_factory=dict)
    timeout: float | None = None
    parameter_services: bool = True
    metadata: dict[str, str] = dataclasses.field(default_factory=dict)
    log_level: str = "info"
    executor: str = "loop"
    profile_dir: str | None = None
    rt_priority: int = 0
    topology: str = "three-node"
    recorder_place: str = "plant"
    record_estimates: bool = False
    key_file: str | None = None
    #: the run's identity in every tag (`blade_node_base.auth`; None: the runners draw a
    #: fresh one for each run, as they make the key)
    run_nonce: str | None = None
    #: sign and check every loop message (false: anyone on the domain can feed the loop; what
    #: rclpy's own executor needs, which gives no publisher GID for the tags to be bound to)
    authenticate: bool = True
    launch_prefix: dict[str, list[str]] = dataclasses.field(default_factory=dict)
    node_env: dict[str, dict[str, str]] = dataclasses.field(default_factory=dict)
    progress: Callable[[int, int], None] | None = None
    dither: DitherSpec = dataclasses.field(default_factory=DitherSpec)

    def __post_init__(self) -> None:
        if self.executor == "rclpy" and self.authenticate:
            msg = ("executor 'rclpy' gives the nodes no publisher GID, which every message tag "
                   "is bound to: run it with authenticate=False (or the loop executor)")
            raise ValueError(msg)
        if self.topology not in TOPOLOGIES:
            msg = f"topology {self.topology!r}: expected one of {', '.join(TOPOLOGIES)}"
            raise ValueError(msg)
        if self.recorder_place not in RECORDER_PLACES:
            msg = (f"recorder_place {self.recorder_place!r}: expected one of "
                   f"{', '.join(RECORDER_PLACES)}")
            raise ValueError(msg)
        if self.rt_priority and self.mode != "realtime":
            msg = (f"rt_priority {self.rt_priority} applies to the realtime mode only: a "
                   f"{self.mode} loop runs flat out and under SCHED_FIFO would starve every "
                   f"other process of the machine")
            raise ValueError(msg)
        if self.dither.on and self.open_loop:
            msg = ("a dither needs the closed loop: the LQR node adds it, and no controller "
                   "runs in the open loop")
            raise ValueError(msg)

    def dither_parameters(self) -> dict[str, Any]:
        """The LQR node's dither parameters (`dither`; zero amplitude: off), also the plant
        node's when on (for its prediction)."""
        d = self.dither
        return {"dither_amplitude": float(d.amplitude), "dither_f_lo": float(d.f_lo),
                "dither_f_hi": float(d.f_hi), "dither_tilt": float(d.tilt),
                "dither_seed": int(d.seed)}

    def wall_limit(self) -> float:
        """Wall-clock limit of the run (s): ``timeout``, else 120 + 60 x duration."""
        return self.timeout if self.timeout is not None else 120.0 + 60.0 * self.duration

    def recorder_process(self) -> bool:
        """Whether the recorder runs as a process of its own (multi-process runs)."""
        return bool(self.record) and self.recorder_place == "process"

    def node_parameters(self, *, in_process: bool = False) -> dict[str, dict[str, Any]]:
        """ROS parameters of each node, by node name (``in_process``: every node in one
        process: `run_in_process` composes the recorder into the plant node itself)."""
        common = {"design_file": self.design_file, "mode": self.mode,
                  **({"run_nonce": self.run_nonce} if self.run_nonce else {}),
                  **({} if self.authenticate else {"authenticate": False}),
                  **({"auth_key_file": self.key_file} if self.key_file else {})}
        # One clock per run: in lockstep the estimator and the LQR follow the plant's /clock
        # (their diagnostics are stamped in sim time, the LQR's watchdog decides only steps
        # the plant reached); the plant is the clock, the recorder reads it from the plant's
        # stamps (blade_ros.record_clock.SimClock).
        # (the estimator and the LQR stay until this runner stops them)
        clocked = {"use_sim_time": self.mode == "lockstep", "persist": True}
        separate = self.recorder_process() and not in_process
        composed = bool(self.record) and not separate and not in_process
        fused = self.topology == "fused"
        # Subscribers each publisher waits for before step 0: a recorder process subscribes
        # to every topic; the composed recorder takes the plant's own topics directly and
        # subscribes to the estimates only.
        rec = 1 if separate else 0
        sim = {**common, "duration": self.duration, "seed": self.seed,
               "open_loop": self.open_loop,
               "expected_subscribers": (0 if self.open_loop else 1) + rec,
               "expected_recorders": rec,
               "linger": True,  # run_processes stops it (in-process runs ignore it)
               # after its peers matched: a recorder process needs a moment more for the
               # other nodes' topics; otherwise every node holds its output until its own
               # subscribers matched, so a short settle suffices
               "start_delay": 1.0 if separate else 0.1,
               **({"record_output": str(self.record)} if composed else {}),
               # the LQR's dither, for the plant's prediction of the node RMS
               **(self.dither_parameters() if self.dither.on else {})}
        out = {"blade_sim": {**sim, **self.sim}}
        if self.open_loop:
            return out
        estimates = 1 if self.record and self.record_estimates else 0  # one more subscriber
        # the dither: every recorder (composed or a process) subscribes to it
        dither = {**self.dither_parameters(),
                  "expected_dither_subscribers": 1 if self.record and self.dither.on else 0}
        if fused:
            out["lqr"] = {**common, **clocked, "topology": "fused",
                          "expected_subscribers": 1 + rec, **dither, **self.lqr}
        else:
            out["estimator"] = {**common, **clocked, "expected_subscribers": 1 + estimates,
                                **self.estimator}
            out["lqr"] = {**common, **clocked, "expected_subscribers": 1 + rec, **dither,
                          **self.lqr}
        return out

    def recorder_parameters(self) -> dict[str, Any]:
        """ROS parameters of the recorder: output, node parameters, metadata, design attached."""
        # what the analysis needs to know what ran: the plant's kind and ζs (the sim node's
        # plant_structural_damping, -1: the design's, resolved here) and the design digest
        from blade_model.designfile import DesignFileError, design_meta

        digest, design_zs = "", None
        try:
            dmeta = design_meta(self.design_file)
            digest = str(dmeta.get("digest", ""))
            design_zs = float(dmeta["params"]["structural_damping"])
        except (DesignFileError, KeyError, TypeError, ValueError):
            pass  # the nodes report an unreadable design file themselves
        zs = float(self.sim.get("plant_structural_damping", -1.0))
        zs_text = (f"{zs:g}" if zs >= 0 else
                   (f"{design_zs:g}" if design_zs is not None else "design"))
        meta = {"loop.mode": self.mode, "loop.duration": f"{self.duration:g}",
                "loop.seed": str(self.seed), "loop.open_loop": str(self.open_loop).lower(),
                "loop.plant": str(self.sim.get("plant", "linear")),
                "loop.structural_damping": zs_text, "loop.design_digest": digest,
                "loop.topology": self.topology, "loop.dither": self.dither.describe(),
                "loop.faults": str(self.sim.get("faults", "")),
                **{f"loop.{k}": f"{v:g}" if isinstance(v, float) else str(v)
                   for k, v in self.dither_parameters().items()},
                **self.metadata}
        from blade_ros import topics

        names = [s.name for s in topics.TOPICS
                 if (self.record_estimates or s is not topics.MODAL_ESTIMATE)
                 and (self.dither.on or s is not topics.DITHER)]
        # the run's key and identity: the recorder records only the run's authentic writers
        auth: dict[str, Any] = ({"auth_key_file": self.key_file} if self.key_file else {})
        if not self.authenticate:
            auth = {"authenticate": False}
        elif self.run_nonce:
            auth["run_nonce"] = self.run_nonce
        return {"output": str(self.record), "overwrite": self.overwrite, "mode": self.mode,
                "topics": names, **auth,
                "node_parameters": self.parameter_services,
                "metadata": [f"{k}={v}" for k, v in meta.items()],
                "attachments": [self.design_file], **self.recorder}
