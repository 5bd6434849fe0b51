"""Report, figures, recordings and the CLI on short runs: a recorded run is analysed into a
report directory (HTML page, analysis.json, every figure) from the recording alone."""

from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure

from blade_analysis.identify import DITHER, Settings
from blade_analysis.recording import RunData, read_recording, write_recording
from blade_analysis.report import build_report
from blade_analysis.tables import json_summary
from blade_cli.main import main
from blade_loop.direct import LoopResult, run_direct
from blade_model.control import Design
from blade_model.designfile import save_design
from blade_model.dither import DitherSpec
from blade_model.plant import Plant

from ..commands import BLADE
from .conftest import NOISE

FIGURES = ("time_histories.png", "time_histories_paper_setup.png", "psd_overlay.png",
           "rms_reduction.png", "pole_map.png", "damping.png", "mac_matrix.png",
           "stabilization_closed_io.png", "stabilization_closed_output_only.png",
           "stabilization_open_io.png", "stabilization_open_output_only.png",
           "controllability.png", "steady_state.png", "mode_shapes.png", "campbell.png")
#: Figures with a frequency axis: it must reach the Nyquist frequency.
SPECTRAL = ("psd_overlay.png", "pole_map.png", "damping.png", "stabilization_closed_io.png",
            "stabilization_closed_output_only.png", "stabilization_open_io.png",
            "stabilization_open_output_only.png")
FAST = Settings(max_order=80, segments=2)  # figures are what this file checks
JSON_KEYS = {"class", "design_mode", "predicted_frequency_hz", "predicted_damping_ratio",
             "identified", "frequency_hz", "damping_ratio", "damping_ratio_std",
             "damping_ratio_2sigma", "frequency_std_hz", "mac", "method", "reason",
             "design_frequency_hz", "design_damping_ratio", "paper_table4"}


def _check_report(out: Path) -> dict[str, object]:
    for name in FIGURES:
        f = out / name
        assert f.is_file(), f"{name} missing"
        assert f.stat().st_size > 10_000, f"{name} is (nearly) empty"
        assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    page = (out / "index.html").read_text()
    for name in FIGURES:
        assert f"src='{name}'" in page
    for word in ("recording", "blade", "design", "software", "atr", "loop that ran"):
        assert word in page
    assert "± 0.0000<" not in page  # σ shown with its own digits
    doc: dict[str, object] = json.loads((out / "analysis.json").read_text())
    return doc


def _frequency_axes_reach(fig: Figure, nyquist: float) -> bool:
    """Every axis of ``fig`` labelled frequency [Hz] ends at (or beyond) ``nyquist``."""
    axes = [ax for ax in fig.axes if ax.get_xlabel().startswith("frequency [Hz]")]
    return bool(axes) and all(ax.get_xlim()[1] >= 0.999 * nyquist for ax in axes)


def test_report_from_loop_results(tmp_path: Path, short_runs: tuple[LoopResult, LoopResult],
                                  atr_plant: Plant, atr_design_zs008: Design,
                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """Acceptance 4: every figure exists, is non-empty and (spectral ones) reaches Nyquist;
    per mode the page and the JSON show identified ± 2σ, the loop that ran, the design and
    the paper's Table 4, and list the modes not identified with the reason."""
    from blade_analysis import report

    rendered: dict[str, Figure] = {}
    real_render = report._render

    def keep(fig: Figure, path: Path) -> Path:
        rendered[path.name] = fig
        return real_render(fig, path)

    monkeypatch.setattr(report, "_render", keep)
    closed, opened = short_runs
    meta = {"plant": "linear", "structural_damping": "0.008",
            "design_digest": atr_design_zs008.digest, "seed": "3"}
    runs = [RunData.from_loop(r, 1e-3, open_loop=o, loop=meta, source=f"direct {o}")
            for r, o in ((closed, False), (opened, True))]
    # reports in subfolders (the main job's identification report) are linked
    sub = tmp_path / "rep" / "identification"
    sub.mkdir(parents=True)
    (sub / "index.html").write_text("<html></html>")
    (sub / "analysis.json").write_text(json.dumps({
        "recording": "out/identification", "duration_s": 30.0, "method": "dither",
        "input": "the recorded dither (input) and the measured sensor voltages"}))
    (tmp_path / "rep" / "broken").mkdir()
    (tmp_path / "rep" / "broken" / "index.html").write_text("<html></html>")
    page, an = build_report(runs[0], runs[1], out_dir=tmp_path / "rep", plant=atr_plant,
                            design=atr_design_zs008, campbell_speeds=3, settings=FAST)
    assert page == tmp_path / "rep" / "index.html"
    text = page.read_text()
    assert ("<a href='identification/index.html'>identification/index.html</a> — "
            "out/identification: 30 s, identified dither (the recorded dither (input) and the "
            "measured sensor voltages).") in text
    assert "<a href='broken/index.html'>" in text
    assert "its analysis.json is unreadable" in text
    doc = _check_report(tmp_path / "rep")
    for name in SPECTRAL:
        assert _frequency_axes_reach(rendered[name], 500.0), f"{name} stops short of Nyquist"
    loop = doc["loop"]
    assert isinstance(loop, dict)
    assert loop["plant_kind"] == "linear"
    assert loop["structural_damping"] == 0.008
    assert loop["design_digest"] == atr_design_zs008.digest
    assert loop["notes"] == []  # everything from the run's metadata
    modes = doc["modes"]
    assert isinstance(modes, list)
    assert all(set(m) == JSON_KEYS and m["method"] == "output-only" for m in modes)
    labels = [m["class"] for m in modes]
    assert len(labels) == len(set(labels))  # one entry per mode
    assert set(atr_design_zs008.kept.classes) <= set(labels)  # every design mode has a row
    assert an.loops["closed"].physical.keys() <= set(labels)  # every predicted mode too
    assert {"bf5", "bc4", "tors4"} <= set(labels)
    html_page = page.read_text()
    for m in modes:
        assert m["predicted_frequency_hz"] is not None  # the loop that ran
        if m["design_mode"]:
            assert m["design_damping_ratio"] is not None  # the design's own figure
        if m["identified"]:
            assert m["reason"] is None
            assert m["damping_ratio"] is not None
        else:
            assert m["reason"], m
            assert html.escape(m["reason"]) in html_page
    nid = doc["not_identified"]
    assert isinstance(nid, list)
    assert {r["class"] for r in nid} == {m["class"] for m in modes if not m["identified"]}
    for col in ("ζ id ± 2σ", "ζ pred (loop that ran)", "ζ design (13-mode)", "paper Table 4"):
        assert html.escape(col) in html_page
    sim = doc["simulation_check"]
    assert isinstance(sim, dict)
    assert "disturbance" in sim["input"]
    ident = {m["class"]: m for m in sim["modes"] if m["identified"]}
    assert {"bc1", "tors1", "bc2"} <= set(ident)
    for cls in ("bc1", "tors1", "bc2"):  # the loop that ran predicts what the run shows
        assert ident[cls]["frequency_hz"] == pytest.approx(
            ident[cls]["predicted_frequency_hz"], rel=0.01)
    assert "Simulation check" in html_page
    assert "baseline" in doc
    assert an.provenance["design"].startswith("sha256 " + atr_design_zs008.digest[:16])


def test_recording_round_trip_and_cli(tmp_path: Path, short_runs: tuple[LoopResult, LoopResult],
                                      atr_plant: Plant, atr_design_zs008: Design,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    try:
        from blade_ros.bag_writer import loop_definitions as _definitions

        _definitions()
    except FileNotFoundError as exc:
        pytest.skip(f"msgs_schema definitions not installed: {exc}")
    closed, opened = short_runs
    dfile = save_design(atr_design_zs008, atr_plant.blade, tmp_path / "design.npz")
    att = {"design.npz": dfile.read_bytes()}
    runs = {}
    for name, res, ol in (("closed", closed, False), ("open", opened, True)):
        rd = RunData.from_loop(res.__class__(res.us[:1500], res.ua[:1500], res.ua_dot[:1500],
                                             res.w[:1500], res.node_states[:1500], 0),
                               1e-3, open_loop=ol)
        meta = {} if ol else {"user.loop.plant": "linear", "user.loop.structural_damping":
                              "0.008", "user.loop.design_digest": atr_design_zs008.digest}
        runs[name] = write_recording(tmp_path / f"{name}.mcap", rd, attachments=att,
                                     metadata=meta)
        back = read_recording(runs[name])
        np.testing.assert_array_equal(back.us, rd.us)
        assert back.w is not None
        assert rd.w is not None
        np.testing.assert_array_equal(back.w, rd.w)
        assert back.node_states is not None
        np.testing.assert_array_equal(back.node_states, rd.node_states)
        assert back.dt == pytest.approx(1e-3)
        assert back.open_loop is ol
        assert back.nodes == (6,)
        assert back.design is not None
        assert back.design.digest == atr_design_zs008.digest
    code = main(["analyze", str(runs["closed"]), "--baseline", str(runs["open"]), "--json",
                 "--quiet", "--segments", "2"])
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["recording"] == str(runs["closed"])
    assert doc["modes"]
    assert all(set(m) == JSON_KEYS for m in doc["modes"])
    assert doc["baseline"]["recording"] == str(runs["open"])
    # what ran comes from the recording: the closed one names it, the open one (an old
    # recording without loop.* entries) falls back to the attached design file and says so
    assert doc["loop"]["plant_kind"] == "linear"
    assert doc["loop"]["structural_damping"] == 0.008
    assert doc["loop"]["design_digest"] == atr_design_zs008.digest
    assert doc["loop"]["notes"] == []
    base_notes = " ".join(doc["baseline"]["loop"]["notes"])
    assert "loop.plant" in base_notes
    assert "loop.structural_damping" in base_notes
    assert doc["baseline"]["loop"]["structural_damping"] == 0.008


def test_cli_names_a_missing_recording(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                       ) -> None:
    missing = tmp_path / "nope.mcap"
    assert main(["analyze", str(missing), "--quiet"]) == 2
    assert str(missing) in capsys.readouterr().err


def test_json_without_a_design(short_runs: tuple[LoopResult, LoopResult]) -> None:
    """No plant, no design: identification still runs, modes are unlabelled."""
    from blade_analysis.compute import analyze

    closed, _ = short_runs
    an = analyze(RunData.from_loop(closed, 1e-3, open_loop=False), settings=FAST)
    doc = json_summary(an)
    assert doc["modes"] == []  # nothing to label against
    assert doc["unlabelled_poles"]


def test_fast_decoder_matches_mcap_ros2() -> None:
    """The schema-driven CDR fast path decodes exactly what mcap_ros2 decodes."""
    from blade_ros.bag_writer import loop_definitions as _definitions
    from blade_ros.cdr import flat_decoder as fast_decoder
    from blade_ros.cdr import flat_encoder
    from tests.ros.helpers import mcap_ros2_decoder as generate_dynamic

    try:
        defs = _definitions()
    except FileNotFoundError as exc:
        pytest.skip(f"msgs_schema definitions not installed: {exc}")
    msg = {"header": {"stamp": {"sec": 3, "nanosec": 7}, "frame_id": "abc"}, "k": 41,
           "nodes": [6, 9], "f": [1.0, 2.0, 3.0, 4.0, 5.0, 6.0], "m": [], "v": [0.5] * 6,
           "omega": [-1.0] * 6, "design": "cafe"}
    name = "msgs_schema/msg/PlantState"
    enc = flat_encoder(defs["PlantState"])
    assert enc is not None
    data = enc(msg)
    ref = generate_dynamic(name, defs["PlantState"])(data)
    dec = fast_decoder(defs["PlantState"])
    assert dec is not None
    got = dec(data)
    assert (got.k, got.header.stamp.sec, got.header.stamp.nanosec) == (41, 3, 7)
    for field in ("nodes", "f", "m", "v", "omega"):
        assert list(getattr(got, field)) == list(getattr(ref, field))
    assert got.design == ref.design == "cafe"
    assert got.header.frame_id == ref.header.frame_id == "abc"
    assert fast_decoder("string name\nfloat64[] x") is None  # other layouts: mcap_ros2


def test_two_runs_in_one_recording_are_refused(tmp_path: Path,
                                               short_runs: tuple[LoopResult, LoopResult]
                                               ) -> None:
    from blade_analysis.errors import AnalysisError
    from blade_ros import topics
    from blade_ros.bag_writer import BagWriter
    from blade_ros.bag_writer import loop_definitions as _definitions
    from blade_ros.cdr import flat_encoder

    try:
        defs = _definitions()
    except FileNotFoundError as exc:
        pytest.skip(f"msgs_schema definitions not installed: {exc}")
    name = "msgs_schema/msg/SensorVoltages"
    enc = flat_encoder(defs["SensorVoltages"])
    assert enc is not None
    out = BagWriter(tmp_path / "two.mcap", library="test")
    ch = out.add_topic("/sensor_voltages", name, [topics.qos_settings(topics.QosKind.LOOP)],
                       definition=defs["SensorVoltages"], topic_type_hash="")
    us = short_runs[0].us
    for k in [*range(50), *range(20)]:
        t = k * 1_000_000
        out.write(ch, enc({"header": {"stamp": {"sec": 0, "nanosec": t}, "frame_id": ""},
                           "k": k, "us": us[k].tolist(), "applied_k": k - 1,
                           "applied_ua_dot": [0.0] * 24, "design": "", "auth": ""}), t, t)
    out.close()
    with pytest.raises(AnalysisError, match="20 duplicate step indices"):
        read_recording(tmp_path / "two.mcap")


def test_predicted_aliases_of_modes_above_nyquist(atr_plant: Plant, atr_design_zs008: Design
                                                  ) -> None:
    """A mode above 500 Hz sampled at 1 kHz folds into the band with a raised ζ; the
    full-plant closed loop (discrete) holds the same pole."""
    from blade_analysis.predict import predictions

    pred = predictions(atr_plant, atr_design_zs008)
    cls, f_true, f_a, z_a = next(a for a in pred.aliases if a[0] == "tors7")
    assert f_true > 500.0
    assert f_a == pytest.approx(abs(1000.0 - f_true), rel=0.05)
    assert z_a == pytest.approx(0.008 * f_true / f_a, rel=0.05)  # same real part
    assert pred.alias_near(f_a, z_a) == (cls, f_true)
    near = pred.full_closed_near(f_a)
    assert near is not None
    assert near[1] == pytest.approx(z_a, rel=0.01)


@pytest.mark.multiprocess
@pytest.mark.slow
def test_a_blade_loop_recording_is_analysed(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    """End to end on the node set's own recording (`blade loop --record`, 3 s, in-process,
    isolated ROS domain): the attached design labels the modes."""
    import os
    import subprocess

    out = tmp_path / "loop.mcap"
    env = {**os.environ, "ROS_DOMAIN_ID": str(101 + os.getpid() % 100),
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    res = subprocess.run([BLADE, "loop", "--in-process", "--duration", "3",
                          "--structural-damping", "0.008", "--record", str(out)],
                         capture_output=True, text=True, timeout=900, env=env, check=False)
    if res.returncode != 0 and "rclpy" in res.stderr:
        pytest.skip(f"ROS 2 not usable here: {res.stderr[-300:]}")
    assert res.returncode == 0, res.stderr[-2000:]
    assert main(["analyze", str(out), "--json", "--quiet", "--segments", "2"]) == 0
    doc = json.loads(capsys.readouterr().out)
    # the recording says what ran (blade_bringup.config.LoopConfig.recorder_parameters)
    assert doc["loop"]["plant_kind"] == "linear"
    assert doc["loop"]["structural_damping"] == 0.008
    assert doc["loop"]["design_digest"]
    assert doc["loop"]["notes"] == []
    sim = {m["class"]: m for m in doc["simulation_check"]["modes"] if m["identified"]}
    assert {"bc1", "tors1", "bc2"} <= set(sim)
    for cls in ("bc1", "tors1", "bc2"):
        m = sim[cls]
        assert m["frequency_hz"] == pytest.approx(m["predicted_frequency_hz"], rel=0.01)
    assert all(m["identified"] or m["reason"] for m in doc["modes"])


# slow since the default run's 6 min budget; covered there by the dither method:
# tests/analysis/test_report_truth.py, tests/analysis/test_identification.py
@pytest.mark.slow
def test_a_dithered_run_is_identified_from_its_dither(tmp_path: Path, atr_plant: Plant,
                                                     atr_design_zs008: Design,
                                                     capsys: pytest.CaptureFixture[str]
                                                     ) -> None:
    """A dithered closed-loop run, written as a recording with its ``dither`` topic and read
    back: the primary identification is the dither method (output-only beside it), and the
    dither's effect on the loads is reported — its predicted part equals the RMS of
    (dithered − ambient) node states of the same seed (the loop is linear: superposition) —
    next to the measured RMS."""
    try:
        from blade_ros.bag_writer import loop_definitions as _definitions

        _definitions()
    except FileNotFoundError as exc:
        pytest.skip(f"msgs_schema definitions not installed: {exc}")
    spec = DitherSpec(200.0, 8.0, 320.0, seed=9, tilt=0.4)
    n = 8000
    dith = run_direct(atr_plant, atr_design_zs008, n, 9, noise=NOISE, dither=spec)
    amb = run_direct(atr_plant, atr_design_zs008, n, 9, noise=NOISE)
    assert dith.dither is not None
    assert dith.command_limited == 0
    rd = RunData.from_loop(dith, 1e-3, open_loop=False)
    dfile = save_design(atr_design_zs008, atr_plant.blade, tmp_path / "design.npz")
    meta = {"user.loop.plant": "linear", "user.loop.structural_damping": "0.008",
            "user.loop.design_digest": atr_design_zs008.digest, "user.loop.dither": spec.describe()}
    path = write_recording(tmp_path / "dithered.mcap", rd, metadata=meta,
                           attachments={"design.npz": dfile.read_bytes()})
    back = read_recording(path)
    assert back.dither is not None
    np.testing.assert_array_equal(back.dither, dith.dither)
    code = main(["analyze", str(path), "--json", "--quiet"])
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["method"] == DITHER
    assert "recorded dither" in doc["input"]
    assert doc["output_only"]["method"] == "output-only"
    loads = doc["dither_loads"]["closed"]
    assert loads["dither"] == spec.describe()
    diff = dith.node_states[:, 0, :] - amb.node_states[:, 0, :]
    want = np.sqrt(np.mean(diff**2, axis=0))
    got = np.concatenate([loads["predicted_dither_rms"][k] for k in ("F", "M", "V", "Omega")])
    np.testing.assert_allclose(got, want, rtol=1e-6)
    measured = np.sqrt(np.mean(dith.node_states[:, 0, :] ** 2, axis=0))
    np.testing.assert_allclose(loads["measured_rms"]["F"], measured[0:3], rtol=1e-12)
