"""This process's resident memory, for the nodes' counters (``rss_mb``, ``peak_rss_mb``).

Read from ``/proc/self/status`` (Linux): ``VmRSS`` now and ``VmHWM``, its peak. MB = 10**6
bytes (the kernel's kB are KiB). Elsewhere both are None.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["resident_mb"]

_MB = 1e6


def resident_mb(status: Path = Path("/proc/self/status")) -> dict[str, float | None]:
    """``{"rss_mb": VmRSS, "peak_rss_mb": VmHWM}`` of this process in MB (10**6 bytes),
    rounded to 0.1; None for a value the kernel does not give."""
    out: dict[str, float | None] = {"rss_mb": None, "peak_rss_mb": None}
    keys = {"VmRSS": "rss_mb", "VmHWM": "peak_rss_mb"}
    try:
        text = status.read_text()
    except OSError:
        return out
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key in keys:
            parts = value.split()
            if parts and parts[0].isdigit():
                out[keys[key]] = round(int(parts[0]) * 1024 / _MB, 1)
    return out
