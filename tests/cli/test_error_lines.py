"""Every error of `blade analyze`, `blade record --recover`, `blade replay` and `blade loop
--record` on a bad file or path: one line on stderr naming the file, no traceback.

The damaged files are copies of one real recording (`blade loop --in-process --record`, 0.3 s):
overwritten in the middle, random after the magic, cut short, six bytes.
"""

from __future__ import annotations

import os
import random
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.commands import BLADE


def _env() -> dict[str, str]:
    """This environment with the run kept on this host, in a domain of its own."""
    env = dict(os.environ)
    env.setdefault("ROS_DOMAIN_ID", str(150 + os.getpid() % 50))
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    prefixes = [p for p in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if sys.prefix not in prefixes:
        env["AMENT_PREFIX_PATH"] = os.pathsep.join([sys.prefix, *prefixes])
    return env


def _blade(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([BLADE, *args], capture_output=True, text=True, timeout=timeout,
                          env=_env(), check=False)


def _error_line(res: subprocess.CompletedProcess[str], *names: str, code: int = 2,
                alone: bool = True) -> str:
    """The error line of a failed command: no traceback anywhere, the last non-empty stderr
    line is the error (``alone``: the only one), it names every one of ``names``."""
    assert "Traceback" not in res.stderr, res.stderr
    lines = [line for line in res.stderr.splitlines() if line.strip()]
    assert lines, f"no error on stderr (exit {res.returncode})"
    if alone:
        assert len(lines) == 1, res.stderr
    assert res.returncode == code, res.stderr
    for name in names:
        assert name in lines[-1], lines[-1]
    return lines[-1]


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory, atr_design_file_default: Path) -> Path:
    """A valid small recording of the loop, made by the CLI (0.3 s, in one process). The
    command computes its default design itself; ``atr_design_file_default`` puts that design
    in the session's design cache first (the command finds it there: `design_cache`), so a
    session with an empty cache computes it once, not once here and once for the core."""
    del atr_design_file_default  # wanted for its cache entry only
    out = tmp_path_factory.mktemp("rec") / "ok.mcap"
    res = _blade("loop", "--in-process", "--duration", "0.3", "--record", str(out),
                 timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    return out


def _sensor_chunks(path: Path) -> list[tuple[int, int]]:
    """(start, length) of each chunk record with /sensor_voltages messages, from the file's
    summary (the analysis reads only the chunks of the loop topics)."""
    from mcap.reader import SeekingReader

    with path.open("rb") as f:
        summary = SeekingReader(f).get_summary()
    assert summary is not None
    ids = {cid for cid, ch in summary.channels.items() if ch.topic == "/sensor_voltages"}
    found = [(c.chunk_start_offset, c.chunk_length) for c in summary.chunk_indexes
             if ids & set(c.message_index_offsets)]
    assert len(found) >= 2, "a 0.3 s recording flushes a chunk at 0.25 s"
    return found


def _overwrite(src: Path, dst: Path, at: int, n: int = 4096, seed: int = 1) -> Path:
    data = bytearray(src.read_bytes())
    rnd = random.Random(seed)
    for i in range(at, min(len(data), at + n)):
        data[i] = rnd.randrange(256)
    dst.write_bytes(bytes(data))
    return dst


def _chunk_damaged(recording: Path, dst: Path) -> Path:
    """A copy with random bytes in the middle of its last chunk of sensor messages."""
    start, length = _sensor_chunks(recording)[-1]
    return _overwrite(recording, dst, start + length // 2, 64)


# --- case 1: a damaged file -----------------------------------------------------------------

@pytest.mark.multiprocess
@pytest.mark.parametrize("damage", ["middle", "chunk", "after-magic"])
def test_analyze_a_damaged_recording(recording: Path, tmp_path: Path, damage: str) -> None:
    bad = tmp_path / f"{damage}.mcap"
    if damage == "middle":  # what an overwritten sector does: here in the design attachment
        _overwrite(recording, bad, recording.stat().st_size // 2)
    elif damage == "chunk":
        _chunk_damaged(recording, bad)
    else:
        rnd = random.Random(2)
        bad.write_bytes(recording.read_bytes()[:8] + bytes(rnd.randrange(256)
                                                           for _ in range(5000)))
    line = _error_line(_blade("analyze", "--quiet", str(bad)),
                       f"{bad}: not a readable MCAP recording (")
    if damage != "after-magic":
        # random bytes in a zstd chunk either still decompress (to records failing the
        # chunk's CRC) or do not: where the flushes cut the chunks decides which
        assert "fails its CRC" in line or "compressed data is damaged" in line, line
        assert f"blade record --recover {bad}" in line  # it keeps the rest


@pytest.mark.multiprocess
def test_analyze_progress_lines_end_with_the_error_line(recording: Path, tmp_path: Path
                                                        ) -> None:
    bad = _chunk_damaged(recording, tmp_path / "bad.mcap")
    _error_line(_blade("analyze", str(bad)), f"{bad}: not a readable MCAP recording",
                alone=False)


# --- case 2: a file too short to be MCAP ----------------------------------------------------

@pytest.mark.multiprocess
@pytest.mark.parametrize(("content", "says"), [
    (b"abcdef", "it is not an MCAP file"),
    (b"\x89MCAP0", "it ends inside its MCAP header"),
    (b"", "the file is empty"),
])
def test_analyze_a_six_byte_file(tmp_path: Path, content: bytes, says: str) -> None:
    bad = tmp_path / "x.mcap"
    bad.write_bytes(content)
    line = _error_line(_blade("analyze", "--quiet", str(bad)), str(bad))
    assert f"{bad}: not a readable MCAP recording ({says}" in line


# --- case 3: recover a damaged file ---------------------------------------------------------

@pytest.mark.multiprocess
def test_recover_keeps_what_precedes_the_damage(recording: Path, tmp_path: Path) -> None:
    from blade_ros.bag_reader import Recording

    bad = _chunk_damaged(recording, tmp_path / "bad.mcap")
    out = tmp_path / "out.mcap"
    res = _blade("record", "--recover", str(bad), "-o", str(out))
    assert res.returncode == 0, res.stderr
    assert "Traceback" not in res.stderr
    assert f"{bad}: reading stopped at a corrupt Chunk record at byte" in res.stderr
    fixed = Recording(out)
    assert fixed.complete
    kept = sum(1 for m in fixed.messages(["/sensor_voltages"]))
    total = sum(1 for m in Recording(recording).messages(["/sensor_voltages"]))
    assert 0 < kept < total
    assert "corrupt Chunk" in fixed.metadata()["blade_recover"]["truncation"]


@pytest.mark.multiprocess
def test_recover_an_unreadable_file_is_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + bytes(random.Random(3).randrange(256) for _ in range(99)))
    _error_line(_blade("record", "--recover", str(bad), "-o", str(tmp_path / "out.mcap")),
                f"{bad}: not a readable MCAP recording")


# --- case 4: an unwritable --record path ----------------------------------------------------

@pytest.mark.multiprocess
@pytest.mark.parametrize("where", ["--in-process", "processes"])
def test_loop_refuses_an_unwritable_record_path_before_any_node_starts(
        tmp_path: Path, where: str) -> None:
    out = tmp_path / "nonexistent" / "x.mcap"
    t0 = time.monotonic()
    res = _blade("loop", *(["--in-process"] if where == "--in-process" else []),
                 "--record", str(out), "--duration", "0.1")
    elapsed = time.monotonic() - t0
    line = _error_line(res, str(out))  # a usage error (LoopConfigError): exit 2
    assert "does not exist" in line
    assert "blade_sim" not in res.stderr  # no node started
    assert elapsed < 10, f"{elapsed:.1f} s"  # the design is cached: ~0.5 s here
    assert not out.parent.exists()


# --- case 5: a truncated file ---------------------------------------------------------------

@pytest.mark.multiprocess
@pytest.mark.parametrize("cut", ["60 %", "last chunk"])
def test_analyze_a_truncated_recording_names_the_recover_command(
        recording: Path, tmp_path: Path, cut: str) -> None:
    data = recording.read_bytes()
    if cut == "60 %":
        end = int(0.6 * len(data))
    else:
        start, length = _sensor_chunks(recording)[-1]
        end = start + length // 2
    part = tmp_path / "part.mcap"
    part.write_bytes(data[:end])
    line = _error_line(_blade("analyze", "--quiet", str(part)), str(part))
    assert f"{part} is incomplete (" in line
    assert f"run `blade record --recover {part}`" in line


# --- case 6: replay, and analyze on what is not a recording ---------------------------------

@pytest.mark.multiprocess
def test_replay_a_damaged_recording(recording: Path, tmp_path: Path) -> None:
    bad = _chunk_damaged(recording, tmp_path / "bad.mcap")
    _error_line(_blade("replay", "--fast", "--delay", "0", str(bad)),
                f"blade replay: {bad}: not a readable MCAP recording")


@pytest.mark.multiprocess
def test_replay_a_six_byte_file(tmp_path: Path) -> None:
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"abcdef")
    _error_line(_blade("replay", "--fast", "--delay", "0", str(bad)),
                f"{bad}: not a readable MCAP recording (it is not an MCAP file")


@pytest.mark.multiprocess
@pytest.mark.parametrize("what", ["directory", "nonexistent"])
def test_analyze_what_is_not_a_recording(tmp_path: Path, what: str) -> None:
    path = tmp_path if what == "directory" else tmp_path / "nope" / "x.mcap"
    line = _error_line(_blade("analyze", "--quiet", str(path)), str(path))
    assert line.endswith("not a bag folder (no metadata.yaml, no .mcap file)"
                         if what == "directory" else "recording does not exist")
