"""The recorder's ROS parameters (`PARAMETERS`, declared by `blade_ros.recorder.Recorder`;
a parameters file sets them in its `NODE_NAME` section) and their checks
(`check_parameters`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from blade_ros import topics as topic_table
from blade_ros.bag_writer import DEFAULT_CHUNK_SIZE
from blade_ros.errors import RecorderError
from blade_ros.params import ParamSpec

__all__ = ["DEFAULT_FLUSH_PERIOD", "NODE_NAME", "PARAMETERS", "RecorderConfig",
           "check_parameters"]

#: The recorder's node name (the section of a parameters file it reads).
NODE_NAME = "blade_recorder"
#: Default ``flush_period`` (s): what a SIGKILL may lose, against the memory every chunk
#: keeps until the file closes (see the module docstring).
DEFAULT_FLUSH_PERIOD = 0.25

#: The recorder's ROS parameters.
PARAMETERS: dict[str, ParamSpec] = {
    "output": ParamSpec("", "output (required): a rosbag2 bag folder NAME (NAME/metadata.yaml "
                        "+ NAME/NAME_0.mcap) or a single file FILE.mcap"),
    "topics": ParamSpec([""], "topics to record, table names (default: every topic of the "
                        "table)"),
    "compression": ParamSpec("zstd", "MCAP chunk compression: zstd | lz4 | none (the rosbag2 "
                             "compression fields stay empty: chunks are the storage's own)"),
    "chunk_size": ParamSpec(DEFAULT_CHUNK_SIZE, "uncompressed bytes that close a chunk"),
    "flush_period": ParamSpec(DEFAULT_FLUSH_PERIOD, "seconds after which the open chunk is "
                              "closed and flushed to the OS: a SIGKILL loses at most the last "
                              "flush_period of messages (plus those not yet delivered to the "
                              "recorder)"),
    "diagnostics_period": ParamSpec(1.0, "seconds between diagnostics messages"),
    "depth": ParamSpec(10000, "history depth of the recorder's subscriptions"),
    "batch_period": ParamSpec(0.005, "seconds the recorder sleeps after a wake-up that took "
                              "messages, so it takes them in batches from its subscriptions' "
                              "history (one wake-up per batch, not per message; 0: wake up "
                              "for every message)"),
    "overwrite": ParamSpec(False, "replace an existing output file"),
    "mode": ParamSpec("lockstep", "the loop's mode: lockstep (reliable loop topics) or "
                      "realtime (best-effort loop topics: blade_ros.topics.loop_qos); the "
                      "recorder's subscriptions follow it"),
    "clock": ParamSpec("auto", "log times: sim (the plant's sim time, blade_ros.recorder."
                       "SimClock) | wall (receive times) | auto (sim in lockstep, wall in "
                       "realtime): one clock per recording"),
    "local_topics": ParamSpec([""], "topics written by the process hosting the recorder "
                              "(Recorder.local_sink) instead of a subscription: the plant "
                              "node's composed recorder"),
    "background_writer": ParamSpec(False, "write the file from a thread instead of in the "
                                   "callbacks (off by default: under the GIL the hand-over "
                                   "costs more than the writes; bench/bench_topology.py "
                                   "prints both)"),
    "metadata": ParamSpec([""], "run metadata entries KEY=VALUE stored in the blade_run "
                          "record"),
    "attachments": ParamSpec([""], "files attached to the recording (blade file, design "
                             "file)"),
    "node_parameters": ParamSpec(True, "store the parameters of the other nodes at the end"),
    "summary_file": ParamSpec("", "write the recorder's summary at the end (JSON: messages, "
                              "counters, rejections, a write error and the step at which it "
                              "stopped the recording)"),
    "auth_key_file": ParamSpec("", "the run's key file (blade keygen; empty: "
                               "$BLADE_LOOP_KEY_FILE, as the nodes): record only loop messages "
                               "with a valid tag from the pinned writer of their topic; no "
                               "key: record every message, unauthenticated"),
    "authenticate": ParamSpec(True, "check the loop messages' tags when there is a key "
                              "(false: record every message, as for nodes run with "
                              "authenticate:=false)"),
    "run_nonce": ParamSpec("", "the run's identity (hex; empty: taken from the first "
                           "authentic message, as a node does)"),
    "rejected_output": ParamSpec("", "keep the rejected messages in this bag folder or .mcap "
                                 "file (empty: they are counted only)"),
}


@dataclass(frozen=True)
class RecorderConfig:
    """The recorder's checked parameters (`check_parameters`)."""

    output: str
    specs: list[topic_table.TopicSpec]
    user_meta: dict[str, str]
    attachments: list[Path]
    mode: str
    sim_time: bool
    local: set[str]
    flush_period: float


def _clean_list(values: Sequence[str]) -> list[str]:
    return [v for v in values if v]


def check_parameters(params: Mapping[str, Any]) -> RecorderConfig:
    """The recorder's configuration from its parameter values.

    Raises:
        RecorderError: no output, an unknown topic, a bad metadata entry, a missing
            attachment, a bad mode, clock or flush period (one line naming it).
    """
    output = str(params["output"])
    if not output:
        msg = "no output file: pass -o FILE.mcap (or --ros-args -p output:=FILE.mcap)"
        raise RecorderError(msg)
    names = _clean_list(params["topics"]) or [s.name for s in topic_table.TOPICS]
    specs = []
    for name in names:
        try:
            specs.append(topic_table.by_name(name))
        except KeyError as exc:
            raise RecorderError(str(exc.args[0])) from None
    user_meta: dict[str, str] = {}
    for entry in _clean_list(params["metadata"]):
        key, sep, value = entry.partition("=")
        if not sep or not key:
            msg = f"metadata entry {entry!r} is not KEY=VALUE"
            raise RecorderError(msg)
        user_meta[key] = value
    attachments = [Path(p) for p in _clean_list(params["attachments"])]
    for path in attachments:
        if not path.is_file():
            msg = f"attachment {path} is not a readable file"
            raise RecorderError(msg)
    mode = str(params["mode"])
    if mode not in ("lockstep", "realtime"):
        msg = f"parameter mode={mode!r}: expected lockstep or realtime"
        raise RecorderError(msg)
    clock = str(params["clock"])
    if clock not in ("auto", "sim", "wall"):
        msg = f"parameter clock={clock!r}: expected auto, sim or wall"
        raise RecorderError(msg)
    local = set(_clean_list(params["local_topics"]))
    unknown = local - {s.name for s in topic_table.TOPICS}
    if unknown:
        msg = (f"parameter local_topics: unknown topics {sorted(unknown)}; the loop's "
               f"topics are: {', '.join(s.name for s in topic_table.TOPICS)}")
        raise RecorderError(msg)
    flush_period = float(params["flush_period"])
    if not flush_period > 0:
        msg = (f"parameter flush_period={flush_period}: expected a positive number of "
               "seconds (what a SIGKILL may lose)")
        raise RecorderError(msg)
    return RecorderConfig(output, specs, user_meta, attachments, mode,
                          clock == "sim" or (clock == "auto" and mode == "lockstep"), local,
                          flush_period)
