"""The analysis's computations: identification, the loop that ran, pairing, figure data.

:func:`analyze` identifies the modes of each run from what a test rig measures (the sensor
voltages: output-only SSI-COV; IO from the recorded dither when one ran), pairs them by
frequency and mode shape (MAC at the sensors) with the poles of the loop that ran
(:func:`.predict.loop_model`: the sampled closed loop of the plant kind and ζs the recording
names, with its sensor filter, estimator and controller, each pole a physical mode or an
estimator pole) and puts them next to the design's own 13-mode figure and the paper's Table 4.
The input–output identification from the recorded disturbance w is the *simulation check*
(w is not measurable on a rotor), labelled as such in the report and the JSON; it is the only
identification that reads w, and no identification reads the plant state (the node loads are
used for the load figures only).

:func:`figure_data` computes what the model figures of the report show beyond the analysis:
the paper's setup of Fig. 10 (the paper's design and two direct-call loops), the
controllability at the nominal speed and at rest, and the Campbell sweep over rotor speed.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
from typing import Any

import numpy as np

from blade_model import provenance
from blade_model.blade import Blade
from blade_model.control import Controllability, Design, controllability
from blade_model.control import design as make_design
from blade_model.designfile import DesignFile
from blade_model.plant import Plant, build_plant
from blade_model.sampled_loop import recorded_dither_rms

from .errors import AnalysisError
from .identify import (
    DITHER,
    IO,
    OUTPUT_ONLY,
    Identification,
    Settings,
    identify_dither,
    identify_io,
    identify_output_only,
)
from .predict import Campbell, LoopModel, Pairing, Predictions, campbell, loop_model, pair_modes
from .predict import predictions as make_predictions
from .progress import Progress, quiet
from .recording import LoopInfo, MeasuredRun, RunData, loop_info

__all__ = ["FAULT_MIN_SEGMENT_S", "FAULT_SETTLE_S", "PAIR_FREQUENCY_TOL", "PAIR_MAC_MIN",
           "SIMULATION_CHECK", "Analysis", "FaultSegments", "FigureData", "PaperSetup",
           "analyze", "figure_data", "paper_setup"]

#: The identification method that reads the recorded disturbance w (simulation check only).
SIMULATION_CHECK = IO
#: Pairing of identified with predicted poles: relative frequency tolerance, MAC threshold.
PAIR_FREQUENCY_TOL = 0.03
PAIR_MAC_MIN = 0.5
#: After the last fault's onset, the record is identified from this much later on (s): the
#: response takes a few time constants of the slowest design mode (1/(ζω) ≈ 2 s for the
#: ATR's bf1 at ζs = 0.008) to become the new loop's.
FAULT_SETTLE_S = 2.0
#: A segment before or after the faults shorter than this is not identified (s).
FAULT_MIN_SEGMENT_S = 10.0


@dataclasses.dataclass(frozen=True)
class FaultSegments:
    """A run with faults identified before the first and after the last onset, apart.

    Attributes:
        faults: (spec, onset s) of each fault (`LoopInfo.faults`).
        before, after: (start s, stop s) of the two segments (after: from the last onset
            plus `FAULT_SETTLE_S`).
        identified: "before" / "after" → identification key (as `Analysis.identified`'s)
            → result, its modes labelled by pairing with the loop that ran (after a
            ``controller:off``: the open loop).
        notes: a segment not identified, and why.
    """

    faults: tuple[tuple[str, float], ...]
    before: tuple[float, float]
    after: tuple[float, float]
    identified: dict[str, dict[str, Identification]]
    notes: tuple[str, ...] = ()


@dataclasses.dataclass(frozen=True)
class Analysis:
    """Everything the report shows.

    Attributes:
        closed: the analysed run (normally closed loop); baseline: the open-loop run or None.
        plant: the plant the predictions and labels come from (None: no blade known).
        design: the design (None when unknown).
        predictions: open-loop and design predictions (None without a plant).
        identified: identification results keyed "closed dither", "closed output-only",
            "closed io", "open …" (those available; "dither": IO from the recorded dither,
            when one ran; "io" is the simulation check from the recorded disturbance w).
        provenance: what produced the report (recording, blade, design, software).
        loops: per run ("closed", "open"), the loop that ran (absent without plant/design).
        info: per run, what ran (plant kind, ζs, design digest, seed).
        pairings: per identification key, its pairing with the loop that ran.
        dither_loads: per run with a dither, the dither's effect on the node loads
            (:func:`_dither_loads`).
        faults: the closed run identified before and after the faults it ran with (None:
            no fault).
    """

    closed: RunData
    baseline: RunData | None
    plant: Plant | None
    design: Design | DesignFile | None
    predictions: Predictions | None
    identified: dict[str, Identification]
    provenance: dict[str, str]
    loops: dict[str, LoopModel] = dataclasses.field(default_factory=dict)
    info: dict[str, LoopInfo] = dataclasses.field(default_factory=dict)
    pairings: dict[str, Pairing] = dataclasses.field(default_factory=dict)
    dither_loads: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)
    faults: FaultSegments | None = None

    def primary(self, which: str = "closed") -> Identification | None:
        """The result of ``which`` ("closed"/"open") from the measured signals (the dither
        method when a dither ran, else output-only), else the simulation check."""
        for method in (DITHER, OUTPUT_ONLY, IO):
            res = self.identified.get(f"{which} {method}")
            if res is not None:
                return res
        return None

    def which(self, key: str) -> str:
        """"closed" or "open": the run an identification key is about."""
        return "closed" if key.startswith("closed") or self.baseline is None else "open"

    def run_of(self, key: str) -> RunData:
        """The run an identification key is about."""
        return self.closed if self.which(key) == "closed" or self.baseline is None \
            else self.baseline


def _software_version() -> str:
    git = provenance.git_commit(short=True)
    return provenance.version() if git is None else f"{provenance.version()} (git {git[0]})"


def _plant_for(run: RunData, design: Design | DesignFile | None, blade: Blade | None
               ) -> Plant | None:
    b = blade or (design.blade if isinstance(design, DesignFile) else None) or run.blade
    if b is None:
        return None
    omega = None
    if design is not None and design.params.omega is not None:
        omega = np.asarray(design.params.omega, dtype=float)
    return build_plant(b, omega)


def _identify_measured(run: MeasuredRun, which: str, settings: Settings, progress: Progress
                       ) -> dict[str, Identification]:
    """Identification from the measured signals only (a :class:`MeasuredRun` carries no
    disturbance and no plant state): output-only, and IO from the recorded dither when one
    ran."""
    out = {}
    if run.dither is not None and np.any(np.std(run.dither, axis=0) > 0):
        out[f"{which} {DITHER}"] = identify_dither(run.us, run.dither, run.dt, settings,
                                                  progress)
    out[f"{which} {OUTPUT_ONLY}"] = identify_output_only(run.us, run.dt, settings, progress)
    return out


def _simulation_check(run: RunData, which: str, settings: Settings, progress: Progress
                      ) -> dict[str, Identification]:
    """The simulation check: input–output from the recorded disturbance w (not measurable
    on a rotor); the only identification that reads w."""
    if run.w is not None and np.any(np.std(run.w, axis=0) > 0):
        return {f"{which} {SIMULATION_CHECK}": identify_io(run.us, run.w, run.dt, settings,
                                                           progress)}
    return {}


def _identify(run: RunData, which: str, settings: Settings, progress: Progress
              ) -> dict[str, Identification]:
    out = _identify_measured(run.measured(), which, settings, progress)
    out.update(_simulation_check(run, which, settings, progress))
    return out


def _fault_segments(run: RunData, inf: LoopInfo, settings: Settings,
                    loops: dict[str, LoopModel], open_loop: LoopModel | None,
                    progress: Progress) -> FaultSegments:
    """`FaultSegments` of a run with faults (the measured signals only, as `_identify`);
    the modes after the faults labelled by ``open_loop`` when given (a controller:off)."""
    first, last = inf.faults[0][1], inf.faults[-1][1]
    spans = {"before": (0.0, min(first, run.duration_s)),
             "after": (min(last + FAULT_SETTLE_S, run.duration_s), run.duration_s)}
    identified: dict[str, dict[str, Identification]] = {}
    notes = []
    for name, (a, b) in spans.items():
        if b - a < FAULT_MIN_SEGMENT_S:
            notes.append(f"{name} the faults: {b - a:.3g} s of the run, shorter than "
                         f"{FAULT_MIN_SEGMENT_S:g} s: not identified")
            continue
        res = _identify_measured(run.segment(a, b).measured(), "closed", settings, progress)
        lp = open_loop if name == "after" and open_loop is not None else loops.get("closed")
        identified[name] = res if lp is None else {k: _label(r, lp)[0] for k, r in res.items()}
    return FaultSegments(inf.faults, spans["before"], spans["after"], identified, tuple(notes))


def _dither_loads(run: RunData, des: Design | DesignFile, plant: Plant, inf: LoopInfo
                  ) -> dict[str, Any]:
    """The dither's effect on the loads at the recorded node (node 6 by default): its
    predicted part of the RMS of F, M, V, Ω over the run from rest, exact for the recorded
    dither on the loop that ran (:func:`blade_model.sampled_loop.recorded_dither_rms`), and
    the measured RMS when the plant state was recorded.

    The RMS without the dither is not estimated from the dithered run: where the dither
    dominates, ``sqrt(measured² − dither²)`` is all cross-term; the loop's summary predicts
    it, and ``bench/bench_identification_mc.py`` measures ambient against dithered runs.
    """
    assert run.dither is not None
    node = run.nodes[0] if run.nodes else 6
    kind = "linear" if inf.plant_kind == "nonlinear" else inf.plant_kind
    zs = inf.structural_damping if inf.structural_damping is not None else 0.0
    ctrl = None if run.open_loop is True else des
    part = recorded_dither_rms(ctrl, plant, kind, zs, des.filter, run.dither, run.dt,
                               des.params.modes, node)
    meta = run.metadata.get("blade_run", {})
    spec = meta.get("user.loop.dither") or meta.get("loop.dither") or "recorded on dither"
    out: dict[str, Any] = {"dither": spec, "node": node,
                           "predicted_dither_rms": {k: [float(x) for x in v]
                                                    for k, v in part.items()}}
    if run.node_states is not None:
        rms = np.sqrt(np.mean(run.node_states[:, 0, :] ** 2, axis=0))
        meas = {"F": rms[0:3], "M": rms[3:6], "V": rms[6:9], "Omega": rms[9:12]}
        out["measured_rms"] = {k: [float(x) for x in v] for k, v in meas.items()}
    return out


def _label(res: Identification, loop: LoopModel) -> tuple[Identification, Pairing]:
    """Pair the identified modes with the loop's poles; a mode paired with a physical pole
    takes its class, the others stay unlabelled (estimator pole, alias or nothing)."""
    pr = pair_modes([m.frequency_hz for m in res.modes], [m.damping_ratio for m in res.modes],
                    [m.shape for m in res.modes], loop, mac_min=PAIR_MAC_MIN,
                    frequency_tol=PAIR_FREQUENCY_TOL)
    modes = []
    for m, pi, mc in zip(res.modes, pr.pole_of, pr.mac_of, strict=True):
        pole = loop.poles[pi] if pi is not None else None
        lab = pole.mode if pole is not None and pole.kind == "physical" else None
        modes.append(m.replace(label=lab, label_mac=mc))
    return dataclasses.replace(res, modes=modes), pr


def _run_info(runs: dict[str, RunData], des: Design | DesignFile | None
              ) -> dict[str, LoopInfo]:
    """Per run, what ran (from its ``loop.*`` metadata, else the design file; a note when
    the run's design digest is not the design file's)."""
    d_zs = des.params.structural_damping if des is not None else None
    d_dig = des.digest if des is not None else None
    info = {k: loop_info(r, d_zs, d_dig) for k, r in runs.items()}
    if des is not None:
        for k, inf in info.items():
            if inf.design_digest and inf.design_digest != des.digest:
                info[k] = dataclasses.replace(inf, notes=(
                    *inf.notes, f"the {k}-loop run's design digest {inf.design_digest[:12]} "
                    f"is not the design file's {des.digest[:12]}: the predictions are of the "
                    "design file"))
    return info


def _loops_that_ran(plant: Plant, des: Design | DesignFile, runs: dict[str, RunData],
                    info: dict[str, LoopInfo]) -> dict[str, LoopModel]:
    """Per run, the model of the loop that ran (open loop: no controller)."""
    loops: dict[str, LoopModel] = {}
    for k, r in runs.items():
        inf = info[k]
        zs = inf.structural_damping if inf.structural_damping is not None else 0.0
        ctrl = None if (k == "open" or r.open_loop is True) else des
        loops[k] = loop_model(plant, ctrl, inf.plant_kind, zs, r.dt, des.params.modes,
                              des.filter)
    return loops


def _identification_text(st: Settings, dithered: bool) -> str:
    """How the modes were identified and paired, in words (the provenance's entry)."""
    return (("with the recorded dither as input (the run had one): IO "
             f"{st.weighting.upper()} per band, horizons "
             f"{', '.join(str(h) for h in st.dither_horizons)}, criteria: "
             f"{st.dither_criteria.describe()}; "
             if dithered else "")
            + "from the measured sensor voltages only: output-only SSI-COV "
            "per frequency band ("
            + ("spatially whitened channels, " if st.ssi_whiten else "")
            + (f"{st.ssi_refs} references" if st.ssi_refs else
               "every channel a reference")
            + "), orders up to "
            f"{st.ssi_max_order}, criteria: "
            f"{getattr(st, 'ssi_criteria', st.criteria).describe()}; standard "
            f"errors by a delete-one jackknife over {st.ssi_segments} segments; "
            "simulation check (reads the recorded disturbance w, not "
            f"measurable on a rotor): IO {st.weighting.upper()} subspace, "
            f"horizon {st.horizon}, orders {st.min_order}–{st.max_order} step "
            f"{st.order_step}; ζ standard error from {st.segments} segments "
            "(std / √segments); pairing with the loop's poles: frequency "
            f"within {100 * PAIR_FREQUENCY_TOL:g} % and MAC ≥ {PAIR_MAC_MIN:g} "
            "on the sensor channels")


def _provenance(run: RunData, baseline: RunData | None, plant: Plant | None,
                des: Design | DesignFile | None, info: dict[str, LoopInfo],
                lc: LoopModel | None, st: Settings) -> dict[str, str]:
    """What produced the report: recordings, the loop that ran, blade, design, software,
    time, criteria and methods, and the runs' notes."""
    prov = {
        "recording": run.source,
        "baseline": baseline.source if baseline is not None else "none",
        "loop that ran": (f"{lc.describe()}; {info['closed'].describe()}" if lc is not None
                          else f"{info['closed'].describe()} (no plant or design: no "
                          "prediction)"),
        "blade": (f"{plant.blade.name} ({plant.blade.source}), sha256 "
                  f"{plant.blade.digest()[:16]}…") if plant is not None else "unknown",
        "design": (f"sha256 {des.digest[:16]}…, {des.params.modes} modes, "
                   f"{des.params.rate_hz:g} Hz, delay {des.params.delay_steps} steps, "
                   f"ζs = {des.params.structural_damping:g}")
        if des is not None else "unknown (no design file)",
        "software": f"active-blade-loop {_software_version()}",
        "generated": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M:%S UTC"),
        "criteria": f"(IO) {st.criteria.describe()}",
        "identification": _identification_text(st, run.dither is not None),
    }
    notes = [n for inf in info.values() for n in inf.notes]
    if notes:
        prov["notes"] = "; ".join(dict.fromkeys(notes))
    return prov


def analyze(run: RunData, baseline: RunData | None = None, *, plant: Plant | None = None,
            design: Design | DesignFile | None = None, blade: Blade | None = None,
            settings: Settings | None = None, progress: Progress = quiet) -> Analysis:
    """Identify the modes of ``run`` (and ``baseline``), pair them with the loop that ran.

    What ran (plant kind, ζs, design digest, seed) comes from the recordings' ``loop.*``
    metadata; a recording without them falls back to the design file (the provenance says
    so).

    Args:
        run: the closed-loop run (any run; the labels say what it is).
        baseline: an open-loop run of the same blade, or None.
        plant: the plant (else rebuilt from the design's or the recording's blade).
        design: the design (else the recording's attached design file).
        blade: the blade when neither the design nor the recording carries one.
        settings: identification settings.
        progress: progress callback (stderr bars from the CLI).

    Returns:
        The analysis: identified modes per run and method, paired with the loop that ran.

    Raises:
        AnalysisError: the run's sensor channels do not match the blade's sensors.
    """
    st = Settings() if settings is None else settings
    des = design if design is not None else run.design
    if plant is None:
        progress("model: steady state and modes", 0.0)
        plant = _plant_for(run, des, blade)
        progress("model: steady state and modes", 1.0)
    runs = {"closed": run} if baseline is None else {"closed": run, "open": baseline}
    info = _run_info(runs, des)
    pred = None
    loops: dict[str, LoopModel] = {}
    if plant is not None:
        if run.us.shape[1] != plant.linear.SM.shape[0]:
            msg = (f"{run.source}: {run.us.shape[1]} sensor channels but the blade "
                   f"{plant.blade.name!r} has {plant.linear.SM.shape[0]}")
            raise AnalysisError(msg)
        progress("predictions", 0.0)
        pred = make_predictions(plant, des, structural_damping=info["closed"].structural_damping,
                                full_closed_loop=False)
        if des is not None:
            loops = _loops_that_ran(plant, des, runs, info)
        progress("predictions", 1.0)
    identified = _identify(run, "closed" if run.open_loop is not True else "open", st,
                           progress)
    if baseline is not None:
        identified.update(_identify(baseline, "open", st, progress))
    pairings: dict[str, Pairing] = {}
    for k in list(identified):
        lp = loops.get("closed" if k.startswith("closed") or baseline is None else "open")
        if lp is not None:
            identified[k], pairings[k] = _label(identified[k], lp)
    faults = None
    ic = info["closed"]
    if ic.faults:
        open_model = None  # after a controller:off the loop that ran is the open one
        if (plant is not None and des is not None
                and any(f.startswith("controller:off") for f, _ in ic.faults)):
            open_model = loops.get("open") or loop_model(
                plant, None, ic.plant_kind, ic.structural_damping or 0.0, run.dt,
                des.params.modes, des.filter)
        faults = _fault_segments(run, ic, st, loops, open_model, progress)
    prov = _provenance(run, baseline, plant, des, info, loops.get("closed"), st)
    loads = {k: _dither_loads(r, des, plant, info[k]) for k, r in runs.items()
             if r.dither is not None and des is not None and plant is not None}
    return Analysis(run, baseline, plant, des, pred, identified, prov, loops, info, pairings,
                    loads, faults)


# --- the data of the model figures ------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class PaperSetup:
    """Fig. 10 in the paper's setup: 1 s of the reduced plant (the design's 13 modes),
    ζs = 0, the paper's 13-mode controller without a sensor filter, the sim loop's default
    noise, seed 0 (direct-call loops).

    Attributes:
        open, closed: the open- and the closed-loop run.
        design_digest: the paper's design's digest.
    """

    open: RunData
    closed: RunData
    design_digest: str


def paper_setup(plant: Plant) -> PaperSetup:
    """The paper's design for ``plant`` and its open- and closed-loop direct-call runs."""
    from blade_loop.direct import run_direct
    from blade_model.control import DesignParameters
    from blade_model.noise import NoiseSpec

    des = make_design(plant, DesignParameters.paper())
    noise = NoiseSpec(0.01, None, None, (1, 2, 3), 10.0, plant.sensors.noise_std)
    runs = [RunData.from_loop(run_direct(plant, des, 1000, 0, noise=noise, plant_kind="reduced",
                                         open_loop=o), des.params.dt, open_loop=o)
            for o in (True, False)]
    return PaperSetup(runs[0], runs[1], des.digest)


@dataclasses.dataclass(frozen=True)
class FigureData:
    """What the model figures show beyond the analysis (None: not computed; no plant).

    Attributes:
        paper_setup: Fig. 10 in the paper's setup.
        controllability: PBH controllability at the nominal speed and at rest (None: the
            blade has no actuators).
        campbell: the modes over rotor speed 0 … nominal (None: fewer than 2 speeds or a
            blade at rest).
    """

    paper_setup: PaperSetup | None = None
    controllability: tuple[Controllability, Controllability] | None = None
    campbell: Campbell | None = None


def figure_data(an: Analysis, campbell_speeds: int = 13, progress: Progress = quiet
                ) -> FigureData:
    """The paper's setup of Fig. 10, the controllability and the Campbell sweep of
    ``an``'s plant (nothing without a plant)."""
    if an.plant is None:
        return FigureData()
    plant = an.plant
    progress("figure data: the paper's setup", 0.0)
    setup = paper_setup(plant)
    progress("figure data: the paper's setup", 1.0)
    ctrl = None
    if plant.blade.actuators is not None:
        ctrl = (controllability(plant, 12),
                controllability(build_plant(plant.blade, np.zeros(3)), 12))
    sweep = None
    nominal = float(np.linalg.norm(plant.omega))
    if campbell_speeds >= 2 and nominal > 0:
        speeds = np.linspace(0.0, nominal, campbell_speeds)
        sweep = campbell(plant.blade, speeds, 10, progress=progress)
    return FigureData(setup, ctrl, sweep)
