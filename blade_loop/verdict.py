"""A run's verdict from its nodes' counters: OK, or DEGRADED with every reason — a run that lost
control, fell short, fell behind or was fed by someone else says so. The same for every
runner (`blade loop`, a node started by hand summing up its own part, studies)."""

from __future__ import annotations

from typing import Any

__all__ = ["HOSTILE_REASONS", "ON_TIME_MIN", "REALTIME_FACTOR_MIN", "node_summary",
           "recording_fault", "run_verdict"]

#: Rejection reasons that mean another participant feeds the loop (or a node runs another
#: design, or a peer tries to change a running node): ERROR on the node's diagnostics, and
#: a DEGRADED run.
HOSTILE_REASONS = ("unauthenticated", "banned_writer", "foreign_writer", "foreign_run",
                   "foreign_design", "parameter_set", "stale_request", "oversized")
#: A realtime closed loop with fewer commands on time than this is DEGRADED.
ON_TIME_MIN = 0.99
#: A realtime run whose plant kept less than this fraction of wall-clock speed is DEGRADED.
REALTIME_FACTOR_MIN = 0.9


def run_verdict(sim: dict[str, Any] | None, estimator: dict[str, Any] | None = None,
                lqr: dict[str, Any] | None = None, *, interrupted: bool = False,
                recorder: dict[str, Any] | None = None) -> tuple[str, list[str]]:
    """("OK" | "DEGRADED", reasons) of a run from the counters of the plant, the estimator
    and the LQR node that ran (None: not there, or not known to the caller — a node started
    by hand sums up its own part with its counters alone), and the recorder's summary
    (None: no recording): messages it rejected as another participant's, and a recording
    that stopped early (`recording_fault`)."""
    nodes = {name: c for name, c in (("blade_sim", sim), ("estimator", estimator),
                                     ("lqr", lqr)) if c is not None}
    mode = next(iter(nodes.values()))["mode"]
    reasons = []
    s = sim or {}
    requested = s.get("requested_steps")
    if requested and s["steps"] < requested:
        reasons.append(f"ran {s['steps']} of the {requested} steps requested")
    hostile = {name: {r: n for r, n in c.get("rejected", {}).items()
                      if r in HOSTILE_REASONS and r != "parameter_set"}
               for name, c in nodes.items()}
    hostile = {name: h for name, h in hostile.items() if h}
    if recorder is not None and recorder.get("hostile"):
        hostile["blade_recorder"] = dict(recorder["hostile"])
    if hostile:
        banned = sorted({g for c in [*nodes.values(), recorder or {}]
                         for g in c.get("banned_writers") or []})
        reasons.append(f"rejected messages from another participant or design: {hostile} "
                       "(someone else publishes on the loop topics, or a node runs "
                       "another design)"
                       + (f"; writers banned: {', '.join(banned)}" if banned else ""))
    sets = {name: c["rejected"]["parameter_set"] for name, c in nodes.items()
            if c.get("rejected", {}).get("parameter_set")}
    if sets:
        reasons.append(f"parameter changes refused: {sets} (a peer called set_parameters "
                       "on running nodes; their parameters are read-only)")
    resyncs = {name: c["resyncs"] for name, c in nodes.items() if c.get("resyncs")}
    if resyncs:
        reasons.append(f"inputs lost for more than max_step_jump steps, resynchronised: "
                       f"{resyncs}")
    if s.get("safe_trips"):
        reasons.append(f"the plant applied its own safe state {s['safe_trips']} "
                       f"times ({s.get('safe_steps', 0)} steps without a fresh "
                       "command)")
    if s.get("slew_count"):
        reasons.append(f"actuator slew limit applied {s['slew_count']} times "
                       "(commands beyond the amplifiers' rate)")
    if lqr is not None:
        if lqr.get("monitor_trips"):
            reasons.append(f"stability monitor tripped at step "
                           f"{lqr.get('monitor_trip_step')} (sustained growth; safe "
                           "state commanded)")
        if lqr.get("monitor_rearm_steps"):
            reasons.append(f"the stability monitor was re-armed by an operator at steps "
                           f"{lqr['monitor_rearm_steps']}")
        if lqr.get("watchdog_trips"):
            reasons.append(f"watchdog tripped {lqr['watchdog_trips']} times (estimates "
                           "missing; safe state commanded)")
        without = lqr.get("stale_commands", 0) + lqr.get("fallback_commands", 0)
        if mode == "lockstep" and without:
            steps = lqr.get("without_estimate_steps") or []
            more = ", ..." if without > len(steps) else ""
            reasons.append(f"{without} commands decided without their estimate (the "
                           f"estimator stalled or left; steps {', '.join(map(str, steps))}"
                           f"{more}): the lockstep run is not the deterministic one")
    if mode == "realtime" and sim is not None:
        frac = s.get("on_time_fraction")
        if not s["open_loop"] and frac is not None and frac < ON_TIME_MIN:
            reasons.append(f"only {100 * frac:.1f} % of the commands on time (< "
                           f"{100 * ON_TIME_MIN:g} %): the loop fell behind its deadline")
        factor = s.get("realtime_factor")
        if factor is not None and factor < REALTIME_FACTOR_MIN:
            reasons.append(f"realtime factor {factor:.3f} (< {REALTIME_FACTOR_MIN:g}): "
                           "the plant fell behind the wall clock")
    if s.get("clamp_count"):
        reasons.append(f"actuator voltage clamped {s['clamp_count']} times")
    if lqr is not None and lqr.get("voltage_limited"):
        reasons.append(f"the controller held its commands at the voltage limit "
                       f"{lqr['voltage_limited']} times (saturated actuators)")
    if s.get("faults"):
        reasons.append(f"faults injected: {'; '.join(s['faults'])}")
    recording = recording_fault(recorder)
    if recording:
        reasons.append(recording)
    if interrupted:
        reasons.append("interrupted before the end of the run")
    return ("DEGRADED" if reasons else "OK"), reasons


def recording_fault(recorder: dict[str, Any] | None) -> str:
    """What went wrong with a run's recording, from the recorder's summary (empty: nothing,
    or no recording): it stopped early (a full disk: the step, the error; the loop ran on),
    or its file could not be finalized."""
    r = recorder or {}
    if not r.get("stopped") and not r.get("final_error"):
        return ""
    if not r.get("stopped"):
        return f"the recording could not be finalized: {r['final_error']}"
    step = r.get("stopped_at_step")
    text = (f"recording stopped at step {step if step is not None else '?'}: "
            f"{r.get('error')}; the loop ran on")
    if r.get("final_error"):
        return f"{text}; {r['final_error']}"
    if "messages_written" in r:
        text += f" (the recording keeps the {r['messages_written']} messages before it)"
    return text


def _norm(v: list[float]) -> float:
    return float(sum(x * x for x in v) ** 0.5)


def node_summary(counters: dict[str, Any]) -> str:
    """One paragraph of what a node did, from its own counters (the plant, the estimator or
    the LQR node: ``counters["node"]``), ending with its part of the run's verdict — what a
    node started by hand logs when it finishes."""
    c, name = counters, counters["node"]
    rejected = f", rejected {c['rejected']}" if c.get("rejected") else ""
    if name == "blade_sim":
        rms = c["rms"]
        pred = (c.get("predicted_rms") or {}).get("open" if c["open_loop"] else "closed")
        units = {"F": "N", "M": "N m"}
        loads = ", ".join(f"|{k}| {_norm(rms[k]):.4g} {u}"
                          + (f" (predicted {_norm(pred[k]):.4g})" if pred else "")
                          for k, u in units.items())
        facts = (f"{c['steps']} of {c['requested_steps'] or 'unlimited'} steps ({c['mode']}, "
                 f"{'open' if c['open_loop'] else 'closed'} loop, seed {c['seed']}), RMS node "
                 f"{c['rms_node']} {loads}, deadline misses {c['deadline_misses']}{rejected}")
        verdict = run_verdict(c)
    elif name == "estimator":
        facts = (f"{c['estimates']} sensor steps filtered (predict-only {c['predict_only']}, "
                 f"restarts {c['restarts']}){rejected}")
        verdict = run_verdict(None, estimator=c)
    else:
        facts = (f"{c['commands']} commands (without their estimate {c['stale_commands']} + "
                 f"{c['fallback_commands']}), watchdog trips {c['watchdog_trips']}, monitor "
                 f"trips {c['monitor_trips']}, rate-limited {c['rate_limited']}, "
                 f"voltage-limited {c['voltage_limited']}{rejected}")
        verdict = run_verdict(None, lqr=c)
    word, reasons = verdict
    return (f"finished: {facts}; this node's part of the verdict: {word}"
            + (f" — {'; '.join(reasons)}" if reasons else ""))
