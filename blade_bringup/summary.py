"""`LoopSummary`: what a run reports (every node's counters) and its human-readable text."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from blade_loop.verdict import run_verdict

__all__ = ["LoopSummary", "rejections_text"]


def rejections_text(counters: dict[str, dict[str, Any] | None]) -> str:
    """``"estimator rejected {...}; lqr rejected {...}"`` for the nodes that rejected
    messages (empty when none did): what a failed run's error adds."""
    parts = [f"{name} rejected {c['rejected']}" for name, c in counters.items()
             if c and c.get("rejected")]
    return "; ".join(parts)


@dataclasses.dataclass
class LoopSummary:
    """What a run reports: each node's counters (their summary files) and the wall times:
    ``wall_time_s`` of the bringup (node start-up, run, shutdown), ``command_time_s`` of the
    whole command when the caller measured it (`blade loop`: design, start-up, everything)."""

    sim: dict[str, Any]
    estimator: dict[str, Any] | None
    lqr: dict[str, Any] | None
    wall_time_s: float
    record: str | None = None
    interrupted: bool = False
    cpu_ms_per_step: dict[str, float] = dataclasses.field(default_factory=dict)
    command_time_s: float | None = None
    #: the recorder's summary (`blade_ros.recorder.Recorder.summary`; None: no recording)
    recorder: dict[str, Any] | None = None

    def predicted(self) -> dict[str, list[float]] | None:
        """The linear prediction of this run's node RMS (closed loop, or open loop for an
        open-loop run), as the plant node computed it — with a dither the total, noise and
        dither in quadrature; None if it has none."""
        pred = self.sim.get("predicted_rms") or {}
        out: dict[str, list[float]] | None = pred.get(
            "open" if self.sim["open_loop"] else "closed")
        return out

    def predicted_dither(self) -> dict[str, list[float]] | None:
        """The dither's part of :meth:`predicted` (over the run from rest,
        `blade_model.sampled_loop.dither_rms`); None without a dither, or when the plant node
        was not given it."""
        pred = self.sim.get("predicted_rms_dither") or {}
        out: dict[str, list[float]] | None = pred.get(
            "open" if self.sim["open_loop"] else "closed")
        return out

    def nodes(self) -> dict[str, dict[str, Any]]:
        """Every node's counters, by node name."""
        return {name: c for name, c in (("blade_sim", self.sim), ("estimator", self.estimator),
                                        ("lqr", self.lqr)) if c is not None}

    def verdict(self) -> tuple[str, list[str]]:
        """("OK" | "DEGRADED", reasons): `blade_loop.verdict.run_verdict` of the nodes'
        counters and the recorder's summary."""
        return run_verdict(self.sim, self.estimator, self.lqr, interrupted=self.interrupted,
                           recorder=self.recorder)

    def as_json(self) -> dict[str, Any]:
        """The ``blade loop --json`` object: ``steps`` (and ``requested_steps``),
        ``deadline_misses``, ``on_time_fraction`` (realtime), ``latency_us`` {p50, p99,
        p99.9, max}, ``rms_node6`` {F, M, V, Omega} (measured), ``predicted_rms_node6`` (the
        same, predicted by the linear analysis: noise, and a dither, in quadrature),
        ``predicted_rms_node6_dither`` (the dither's part of it; null without), ``counters``
        (clamps, slew limits, safe-state and watchdog and monitor trips, resynchronisations,
        rejections by node and reason), ``verdict`` and its ``reasons``, ``dither`` (the LQR
        node's: description, amplitude, f_lo, f_hi, tilt, seed, messages published; null when
        off)."""
        verdict, reasons = self.verdict()
        s, lqr = self.sim, self.lqr or {}
        counters = {
            "clamp_count": s["clamp_count"], "slew_count": s.get("slew_count", 0),
            "safe_trips": s.get("safe_trips", 0), "watchdog_trips": lqr.get("watchdog_trips", 0),
            "monitor_trips": lqr.get("monitor_trips", 0),
            "lqr_rate_limited": lqr.get("rate_limited", 0),
            "lqr_voltage_limited": lqr.get("voltage_limited", 0),
            "resyncs": {n: c.get("resyncs", 0) for n, c in self.nodes().items()},
            "rejected": {n: c.get("rejected", {}) for n, c in self.nodes().items()},
        }
        return {"steps": s["steps"], "requested_steps": s.get("requested_steps"),
                "deadline_misses": s["deadline_misses"],
                "on_time_fraction": s.get("on_time_fraction"),
                "realtime_factor": s.get("realtime_factor"),
                "loop_wall_s": s.get("wall_time_s"), "bringup_wall_s": self.wall_time_s,
                "command_wall_s": self.command_time_s,
                "latency_us": s["latency_us"], "rms_node6": s["rms"],
                "predicted_rms_node6": self.predicted(),
                "predicted_rms_node6_dither": self.predicted_dither(), "counters": counters,
                "verdict": verdict, "reasons": reasons, "dither": self.dither(),
                "recorder": self.recorder}

    def dither(self) -> dict[str, Any] | None:
        """The LQR node's dither (None when off or when no LQR node ran)."""
        lqr = self.lqr or {}
        if not lqr.get("dither_on"):
            return None
        return {"description": lqr.get("dither"), "amplitude": lqr.get("dither_amplitude"),
                "f_lo": lqr.get("dither_f_lo"), "f_hi": lqr.get("dither_f_hi"),
                "tilt": lqr.get("dither_tilt"), "seed": lqr.get("dither_seed"),
                "messages": lqr.get("dither_messages")}

    def text(self) -> str:
        """The human-readable summary."""
        s = self.sim
        loop = "open loop" if s["open_loop"] else "closed loop"
        rate = s.get("steps_per_s") or 0.0
        lines = [f"blade loop: {s['mode']}, {loop}, {s['steps']} steps, seed {s['seed']}, "
                 f"design {s['design'][:12]} (delay_steps {s['delay_steps']}"
                 + (f", SCHED_FIFO {s['rt_priority']}" if s.get("rt_priority") else "")
                 + "); loop "
                 f"{s.get('wall_time_s') or 0.0:.2f} s wall ({rate:.0f} steps/s); nodes up "
                 f"to down {self.wall_time_s:.1f} s"
                 + (f"; command total {self.command_time_s:.1f} s wall"
                    if self.command_time_s is not None else "")]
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
        lat = s["latency_us"]  # nothing measured (open loop): NaN, null in a summary file
        lines.append("latency sensor publish -> command received (us): " + "  ".join(
            f"{q} {_us(lat[q])}" for q in ("p50", "p99", "max")))
        clamps = (f"clamps: plant ua clamp {s['clamp_count']}, slew limit "
                  f"{s.get('slew_count', 0)}, safe state {s.get('safe_trips', 0)} trips")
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
        pred = self.predicted()
        part = self.predicted_dither()
        if pred is not None:
            what = "predicted (noise + dither)" if part is not None else "predicted"
            lines.append(f"RMS node {s['rms_node']} {what} vs measured: " + "  ".join(
                f"|{k}| {_norm(pred[k]):.4g} / {_norm(s['rms'][k]):.4g} {units[k]}"
                for k in units))
        st = s.get("stability")
        if st is not None:
            lines.append(f"design on this plant: {'stable' if st['stable'] else 'UNSTABLE'}, "
                         f"worst pole {st['growth_rate']:+.3g} 1/s at {st['frequency_hz']:.1f} "
                         f"Hz ({st['mode']})")
        dither = self.dither()
        if dither is not None:
            lines.append(f"dither: {dither['description']} added to the commands, "
                         f"{dither['messages']} messages on dither"
                         + ("" if part is not None else " (the predicted RMS leaves it out: "
                            "the plant node was not given the dither_* parameters)"))
        if pred is not None and part is not None:
            assumed = s.get("predicted_dither")
            other = ("" if dither is not None and assumed == dither["description"] else
                     f"; the plant node assumed {assumed}, but the lqr added "
                     + ("none" if dither is None else dither["description"]))
            lines.append(f"dither's predicted share of the node {s['rms_node']} RMS (noise "
                         "alone -> with the dither): " + ", ".join(
                             f"{k} {_norm_without(pred[k], part[k]):.4g} -> "
                             f"{_norm(pred[k]):.4g} {units[k]}" for k in ("F", "M")) + other)
        if self.lqr is not None:
            lines.append(f"stability monitor: {self.lqr.get('monitor_trips', 0)} trips, largest "
                         f"innovation-energy ratio {self.lqr.get('monitor_max_ratio', 0.0):.2f}")
        verdict, reasons = self.verdict()
        if self.record:
            r = self.recorder or {}
            lines.append(f"recorded to {self.record}" + (
                f" ({r['messages_written']} messages, {r.get('authentication')}"
                + (f", rejected {r['rejected']}" if r.get("rejected") else "") + ")"
                if "messages_written" in r else ""))
        lines.append(f"verdict: {verdict}" + (f" — {'; '.join(reasons)}" if reasons else ""))
        return "\n".join(lines)


def _us(x: float | None) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.0f}"


def _norm(v: list[float]) -> float:
    return float(sum(x * x for x in v) ** 0.5)


def _norm_without(total: list[float], part: list[float]) -> float:
    """The norm of what is left of ``total`` without its independent ``part`` (the two add
    in quadrature)."""
    return math.sqrt(max(_norm(total) ** 2 - _norm(part) ** 2, 0.0))
