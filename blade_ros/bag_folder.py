"""The rosbag2 bag folder: its layout (``BAG/metadata.yaml`` + ``BAG/BAG_0.mcap``), the
``metadata.yaml`` rosbag2 writes (BagMetadata version 9) and the offered-QoS YAML of its
topics — what `blade_ros.bag_writer` writes and `blade_ros.bag_reader` resolves."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from blade_ros.errors import McapReadError

__all__ = ["BAG_METADATA", "INFINITE_DURATION", "ChannelStats", "bag_layout",
           "qos_yaml", "read_bag_metadata", "resolve_bag", "rosbag2_metadata_yaml"]


#: The metadata file of a rosbag2 bag folder.
BAG_METADATA = "metadata.yaml"



#: RMW_DURATION_INFINITE as rosbag2 writes it.
INFINITE_DURATION = {"sec": 9223372036, "nsec": 854775807}



def qos_yaml(profiles: list[dict[str, Any]]) -> str:
    """The ``offered_qos_profiles`` channel metadata: a YAML list of rosbag2 v9 profiles.

    Args:
        profiles: Each with at least history, depth, reliability, durability; missing
            deadline/lifespan/liveliness keys get rosbag2's defaults (infinite, automatic).
    """
    out = []
    for p in profiles:
        out.append(
            {
                "history": p["history"],
                "depth": int(p["depth"]),
                "reliability": p["reliability"],
                "durability": p["durability"],
                "deadline": dict(p.get("deadline", INFINITE_DURATION)),
                "lifespan": dict(p.get("lifespan", INFINITE_DURATION)),
                "liveliness": p.get("liveliness", "automatic"),
                "liveliness_lease_duration": dict(
                    p.get("liveliness_lease_duration", INFINITE_DURATION)
                ),
                "avoid_ros_namespace_conventions": bool(
                    p.get("avoid_ros_namespace_conventions", False)
                ),
            }
        )
    return yaml.safe_dump(out, sort_keys=False)



def rosbag2_metadata_yaml(
    channels: list[ChannelStats], file_name: str, compression: str, custom: dict[str, str]
) -> str:
    """The ``serialized_metadata`` YAML of the ``rosbag2`` metadata record (BagMetadata v9)."""
    starts = [c.first_log_time for c in channels if c.count]
    ends = [c.last_log_time for c in channels if c.count]
    start = min(starts) if starts else 0
    duration = (max(ends) - start) if ends else 0
    total = sum(c.count for c in channels)
    del compression  # MCAP chunk compression is the storage's own, not rosbag2's: see below
    data: dict[str, Any] = {
        "version": 9,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": total,
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": c.topic,
                    "type": c.type_name,
                    "serialization_format": "cdr",
                    "offered_qos_profiles": yaml.safe_load(qos_yaml(c.qos_profiles)),
                    "type_description_hash": c.type_hash,
                },
                "message_count": c.count,
            }
            for c in channels
        ],
        # rosbag2's compression (FILE / MESSAGE mode) wraps whole files or messages; the
        # MCAP storage's chunk compression is invisible to it, so both fields stay empty
        # (a reader that trusted "zstd"/"FILE" would try to decompress a plain .mcap).
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [file_name],
        "files": [
            {
                "path": file_name,
                "starting_time": {"nanoseconds_since_epoch": start},
                "duration": {"nanoseconds": duration},
                "message_count": total,
            }
        ],
        "custom_data": dict(custom),
        "ros_distro": "jazzy",
    }
    return yaml.safe_dump(data, sort_keys=False)



def bag_layout(output: Path) -> tuple[Path | None, Path]:
    """Where a recording goes: ``(bag folder, MCAP file)``.

    ``NAME`` (no ``.mcap`` suffix) is a rosbag2 bag folder, as ``ros2 bag record -o NAME -s
    mcap`` writes it: ``NAME/metadata.yaml`` and ``NAME/NAME_0.mcap``. ``FILE.mcap`` (or an
    existing non-directory path such as a device) is a single MCAP file (folder None); it
    carries the same metadata in its ``rosbag2`` record.
    """
    output = Path(output)
    if output.suffix == ".mcap" or (output.exists() and not output.is_dir()):
        return None, output
    return output, output / f"{output.name}_0.mcap"



def read_bag_metadata(folder: Path) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` mapping of a bag folder's ``metadata.yaml``.

    Raises:
        McapReadError: No ``metadata.yaml``, or not rosbag2 bag metadata.
    """
    path = Path(folder) / BAG_METADATA
    try:
        text = path.read_text()
    except FileNotFoundError:
        msg = f"{folder}: no {BAG_METADATA} (not a finished rosbag2 bag folder)"
        raise McapReadError(msg) from None
    except OSError as exc:
        msg = f"{path}: cannot read it: {exc.strerror or exc}"
        raise McapReadError(msg) from None
    try:
        info = yaml.safe_load(text)["rosbag2_bagfile_information"]
    except (yaml.YAMLError, TypeError, KeyError) as exc:
        msg = (f"{path}: not rosbag2 bag metadata (expected a rosbag2_bagfile_information "
               f"mapping: {exc})")
        raise McapReadError(msg) from None
    if not isinstance(info, dict):
        msg = f"{path}: rosbag2_bagfile_information is not a mapping"
        raise McapReadError(msg)
    return info



def resolve_bag(path: str | Path) -> Path:
    """The MCAP file of a recording given as a bag folder or as the file itself.

    A folder's file is the one its ``metadata.yaml`` names (one file: the recorder does not
    split); a folder without it (a recorder killed before it finished) holds one ``*.mcap``.

    Raises:
        McapReadError: No such path, or a folder that is not a bag of one MCAP file.
    """
    path = Path(path)
    if not path.exists():
        msg = f"{path}: no such recording (expected a bag folder or a .mcap file)"
        raise McapReadError(msg)
    if not path.is_dir():
        return path
    if (path / BAG_METADATA).is_file():
        info = read_bag_metadata(path)
        files = info.get("relative_file_paths") or []
        if info.get("storage_identifier") != "mcap" or len(files) != 1:
            msg = (f"{path / BAG_METADATA}: expected one MCAP file (storage_identifier mcap, "
                   f"one relative_file_paths entry), found {info.get('storage_identifier')!r} "
                   f"with {len(files)} files")
            raise McapReadError(msg)
        return path / str(files[0])
    found = sorted(path.glob("*.mcap"))
    if len(found) != 1:
        msg = (f"{path}: not a bag folder (no {BAG_METADATA}"
               + (f" and {len(found)} .mcap files)" if found else ", no .mcap file)"))
        raise McapReadError(msg)
    return found[0]


@dataclass
class ChannelStats:
    """What was written on one channel.

    Attributes:
        topic: Resolved topic name.
        type_name: ROS type ``pkg/msg/Type``.
        type_hash: RIHS01 hash of the type.
        qos_profiles: Offered QoS profiles (rosbag2 v9 dicts).
        channel_id: MCAP channel id.
        count: Messages written.
        first_log_time: Earliest log time (ns), 0 before the first message.
        last_log_time: Latest log time (ns).
    """

    topic: str
    type_name: str
    type_hash: str
    qos_profiles: list[dict[str, Any]]
    channel_id: int
    count: int = 0
    first_log_time: int = 0
    last_log_time: int = 0
