"""Recording size of the main job's two runs (open and closed loop), uncompressed against the
default zstd chunks, side by side in one run.

    python bench/bench_recording_size.py [--duration 30] [--design OUT/design.npz]

Each run is `blade loop --in-process --seed 1 --record BAG` as `blade main-job` runs it (the
design of ``--design``, else one built like the main job's, ``blade design --structural-damping
0.008``). Prints per run the bag's bytes, bytes per simulated second, the compression ratio of
the message chunks, and the zstd bag against the uncompressed one.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

BLADE = [sys.executable, "-m", "blade_cli.main"]


def _bag_bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.iterdir())


def _chunk_ratio(folder: Path) -> float:
    from mcap.reader import make_reader

    with next(folder.glob("*.mcap")).open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    comp = sum(c.compressed_size for c in summary.chunk_indexes)
    return comp / sum(c.uncompressed_size for c in summary.chunk_indexes)


def _per_topic(folder: Path) -> dict[str, tuple[int, int]]:
    """Per topic: payload bytes and the same payloads zstd-compressed on their own (level 3,
    in chunk-sized pieces): what each topic costs (cross-topic matches left out)."""
    import zstandard
    from mcap.reader import make_reader

    streams: dict[str, bytearray] = {}
    with next(folder.glob("*.mcap")).open("rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            streams.setdefault(channel.topic, bytearray()).extend(message.data)
    out = {}
    for topic, data in streams.items():
        piece = 786_432
        comp = sum(len(zstandard.compress(bytes(data[i:i + piece]), 3))
                   for i in range(0, len(data), piece))
        out[topic] = (len(data), comp)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0, help="simulated s (main job: 30)")
    ap.add_argument("--design", type=Path, default=None)
    args = ap.parse_args()
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    with tempfile.TemporaryDirectory(prefix="bench-recsize-") as tmp:
        work = Path(tmp)
        design = args.design
        if design is None:
            design = work / "design.npz"
            subprocess.run([*BLADE, "design", "--structural-damping", "0.008", "-o",
                            str(design)], check=True, env=env, capture_output=True)
        rows: list[tuple[Any, ...]] = []
        for kind in ("open", "closed"):
            sizes = {}
            for comp in ("none", "zstd"):
                bag = work / f"{kind}-{comp}"
                t0 = time.perf_counter()
                subprocess.run([*BLADE, "loop", "--in-process", "--design", str(design),
                                "--duration", str(args.duration), "--seed", "1", "--record",
                                str(bag), "--compression", comp,
                                *(["--open-loop"] if kind == "open" else [])],
                               check=True, env=env, capture_output=True)
                wall = time.perf_counter() - t0
                sizes[comp] = _bag_bytes(bag)
                rows.append((kind, comp, sizes[comp], sizes[comp] / args.duration,
                             _chunk_ratio(bag), wall))
                if kind == "closed" and comp == "none":
                    topics = _per_topic(bag)
            rows.append((kind, "zstd/none", sizes["zstd"] / sizes["none"]))
    print(f"main job recordings, {args.duration:g} simulated s each, seed 1, in-process "
          f"lockstep")
    print(f"{'run':8s} {'chunks':10s} {'bag bytes':>12s} {'MB/sim s':>9s} "
          f"{'chunk ratio':>11s} {'run wall s':>10s}")
    for row in rows:
        if len(row) == 3:
            print(f"{row[0]:8s} {row[1]:10s} {'':>12s} {'':>9s} {100 * row[2]:10.1f} %")
            continue
        kind, comp, size, per_s, ratio, wall = row
        print(f"{kind:8s} {comp:10s} {size:12d} {per_s / 1e6:9.3f} {ratio:11.3f} {wall:10.1f}")
    print("closed loop, per topic (payload bytes per simulated s; zstd of the topic alone):")
    for topic, (raw, packed) in sorted(topics.items(), key=lambda t: -t[1][1]):
        print(f"  {topic:20s} {raw / args.duration / 1e6:8.3f} MB/s raw "
              f"{packed / args.duration / 1e6:8.3f} MB/s zstd")


if __name__ == "__main__":
    main()
