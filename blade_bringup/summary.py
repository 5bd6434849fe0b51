"""`LoopSummary`: what a run reports (every node's counters) and its human-readable text."""

from __future__ import annotations

import dataclasses
from typing import Any

__all__ = ["LoopSummary"]


@dataclasses.dataclass
class LoopSummary:
    """What a run reports: each node's counters (their summary files) and the wall time."""

    sim: dict[str, Any]
    estimator: dict[str, Any] | None
    lqr: dict[str, Any] | None
    wall_time_s: float
    record: str | None = None
    interrupted: bool = False
    cpu_ms_per_step: dict[str, float] = dataclasses.field(default_factory=dict)

    def as_json(self) -> dict[str, Any]:
        """The ``blade loop --json`` object: exactly ``steps``, ``deadline_misses``,
        ``latency_us`` {p50, p99, max}, ``rms_node6`` {F, M, V, Omega}."""
        return {"steps": self.sim["steps"], "deadline_misses": self.sim["deadline_misses"],
                "latency_us": self.sim["latency_us"], "rms_node6": self.sim["rms"]}

    def text(self) -> str:
        """The human-readable summary."""
        s = self.sim
        loop = "open loop" if s["open_loop"] else "closed loop"
        rate = s.get("steps_per_s") or 0.0
        lines = [f"blade loop: {s['mode']}, {loop}, {s['steps']} steps, seed {s['seed']}, "
                 f"design {s['design'][:12]} (delay_steps {s['delay_steps']}"
                 + (f", SCHED_FIFO {s['rt_priority']}" if s.get("rt_priority") else "")
                 + "); loop "
                 f"{s.get('wall_time_s') or 0.0:.2f} s wall ({rate:.0f} steps/s), total "
                 f"{self.wall_time_s:.1f} s"]
        if s["mode"] == "realtime":
            frac = s.get("on_time_fraction")
            lines.append(f"deadline misses: {s['deadline_misses']} of {s['due_steps']} due "
                         f"commands" + (f" (on time {100 * frac:.3f} %)" if frac is not None
                                        else "") + f", late commands {s['late_commands']}; "
                         f"plant steps run late to catch up {s['tick_overruns']}, skipped "
                         f"periods {s.get('skipped_periods', 0)}, "
                         f"realtime factor {s.get('realtime_factor') or 0.0:.3f}")
        else:
            lines.append("deadline misses: 0 (lockstep waits for every command)")
        lat = s["latency_us"]
        lines.append(f"latency sensor publish -> command received (us): p50 {lat['p50']:.0f}"
                     f"  p99 {lat['p99']:.0f}  max {lat['max']:.0f}")
        clamps = f"clamps: plant ua clamp {s['clamp_count']}"
        if self.lqr is not None:
            clamps += (f", lqr rate-limited {self.lqr['rate_limited']}, voltage-limited "
                       f"{self.lqr['voltage_limited']}; watchdog trips "
                       f"{self.lqr['watchdog_trips']}")
        lines.append(clamps)
        rejected = {"blade_sim": s["rejected"]}
        if self.estimator is not None:
            rejected["estimator"] = self.estimator["rejected"]
        if self.lqr is not None:
            rejected["lqr"] = self.lqr["rejected"]
        if any(rejected.values()):
            lines.append(f"rejected messages: {rejected}")
        units = {"F": "N", "M": "N m", "V": "m/s", "Omega": "rad/s"}
        rms = "  ".join(f"{k} [{', '.join(f'{x:.4g}' for x in v)}] {units[k]}"
                        for k, v in s["rms"].items())
        lines.append(f"RMS node {s['rms_node']}: {rms}")
        if self.record:
            lines.append(f"recorded to {self.record}")
        if self.interrupted:
            lines.append("interrupted before the end of the run")
        return "\n".join(lines)
