"""The open-loop plant's memory stays flat: a plant node in its own process, open loop (no
command ever arrives), its resident memory sampled against its step while it runs.

Before the loop layer, the plant's table of publish times was pruned only when a command
arrived: open loop, its RSS grew +15 MB per 100k steps (issue 27, finding 8).
``bench/bench_memory.py -- --open-loop`` measures a 10-minute realtime run.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

_MB = 1e6


def _plant_rss() -> int | None:
    """VmRSS (bytes) of this process's plant-node child, None when there is none."""
    me = os.getpid()
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            stat = Path(entry.path, "stat").read_text()
            argv = Path(entry.path, "cmdline").read_bytes().split(b"\0")
            if int(stat.rsplit(")", 1)[1].split()[1]) != me or b"blade_sim_node.main" not in argv:
                continue
            for line in Path(entry.path, "status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) * 1024
        except (OSError, ValueError, IndexError):
            continue
    return None


@pytest.mark.slow
@pytest.mark.multiprocess
def test_an_open_loop_plant_keeps_its_memory_flat(atr_design_file_default: Path) -> None:
    """100k lockstep open-loop steps, the plant's RSS sampled from step 10k to the last:
    of three windows of 30k steps, at most one grows by 1 MB or more (the C heap may grow
    once, by a few MB, then stays: ``bench/bench_memory.py -- --open-loop`` sees +0.05 MB
    from the first minute to the end of 600k steps), and the whole growth is below 10 MB.
    The old leak grew every window by +4.5 MB. The samples stop at the loop's last step: the
    end-of-run RMS prediction after it allocates for a moment."""
    from blade_bringup import LoopConfig, run_processes

    steps, settled, window = 100_000, 10_000, 30_000
    samples: list[tuple[int, int]] = []

    def progress(k: int, _n: int) -> None:
        rss = _plant_rss()
        if rss is not None and (not samples or k > samples[-1][0]):
            samples.append((k, rss))

    s = run_processes(LoopConfig(str(atr_design_file_default), duration=steps / 1000,
                                 open_loop=True, log_level="warn", progress=progress))
    assert s.sim["steps"] == steps
    assert s.sim["open_loop"]
    during = [(k, r) for k, r in samples if settled <= k < steps]
    growth = []
    for w in range(3):
        lo, hi = settled + w * window, settled + (w + 1) * window
        inside = [r for k, r in during if lo <= k < hi]
        assert len(inside) >= 2, (lo, hi, samples)
        growth.append((max(inside) - inside[0]) / _MB)
    total = (max(r for _, r in during) - during[0][1]) / _MB
    print(f"\nplant RSS from step {during[0][0]} to {during[-1][0]}: "
          f"{during[0][1] / _MB:.1f} -> {during[-1][1] / _MB:.1f} MB (max +{total:.2f}); "
          f"growth per window of {window} steps (MB): {[round(g, 2) for g in growth]}; "
          f"reported at its end {s.sim['rss_mb']} MB; {len(samples)} samples")
    assert sorted(growth)[1] < 1.0, growth
    assert total < 10.0, during
