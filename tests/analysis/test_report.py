"""Report, figures, recordings and the CLI on short runs: a recorded run is analysed into a
report directory (HTML page, analysis.json, every figure) from the recording alone."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from blade_analysis.identify import Settings
from blade_analysis.recording import RunData, read_recording, write_recording
from blade_analysis.report import build_report, json_summary
from blade_cli.main import main
from blade_model.closed_loop import LoopResult
from blade_model.control import Design
from blade_model.designfile import save_design
from blade_model.plant import Plant

FIGURES = ("time_histories.png", "pole_map.png", "damping.png", "stabilization_closed_io.png",
           "stabilization_closed_output_only.png", "stabilization_open_io.png",
           "stabilization_open_output_only.png", "controllability.png", "steady_state.png",
           "mode_shapes.png", "campbell.png")
FAST = Settings(max_order=80, segments=2)  # figures are what this file checks
JSON_KEYS = {"class", "frequency_hz", "damping_ratio", "damping_ratio_std",
             "predicted_frequency_hz", "predicted_damping_ratio", "method"}


def _check_report(out: Path) -> dict[str, object]:
    for name in FIGURES:
        f = out / name
        assert f.is_file(), f"{name} missing"
        assert f.stat().st_size > 10_000, f"{name} is (nearly) empty"
        assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    page = (out / "index.html").read_text()
    for name in FIGURES:
        assert f"src='{name}'" in page
    for word in ("recording", "blade", "design", "software", "atr"):
        assert word in page
    doc: dict[str, object] = json.loads((out / "analysis.json").read_text())
    return doc


def test_report_from_loop_results(tmp_path: Path, short_runs: tuple[LoopResult, LoopResult],
                                  atr_plant: Plant, atr_design: Design) -> None:
    closed, opened = short_runs
    page, an = build_report(closed, opened, out_dir=tmp_path / "rep", plant=atr_plant,
                            design=atr_design, campbell_speeds=3, settings=FAST)
    assert page == tmp_path / "rep" / "index.html"
    doc = _check_report(tmp_path / "rep")
    modes = doc["modes"]
    assert isinstance(modes, list)
    assert modes
    assert all(set(m) == JSON_KEYS and m["method"] == "io" for m in modes)
    labels = [m["class"] for m in modes]
    assert "bc1" in labels
    assert "tors1" in labels
    assert len(labels) == len(set(labels))  # one entry per physical mode
    assert "baseline" in doc
    assert "cross_check" in doc
    assert an.provenance["design"].startswith("sha256 " + atr_design.digest[:16])


def test_recording_round_trip_and_cli(tmp_path: Path, short_runs: tuple[LoopResult, LoopResult],
                                      atr_plant: Plant, atr_design: Design,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    try:
        from blade_ros.bag import loop_definitions as _definitions

        _definitions()
    except FileNotFoundError as exc:
        pytest.skip(f"msgs_schema definitions not installed: {exc}")
    closed, opened = short_runs
    dfile = save_design(atr_design, atr_plant.blade, tmp_path / "design.npz")
    att = {"design.npz": dfile.read_bytes()}
    runs = {}
    for name, res, ol in (("closed", closed, False), ("open", opened, True)):
        rd = RunData.from_loop(res.__class__(res.us[:1500], res.ua[:1500], res.ua_dot[:1500],
                                             res.w[:1500], res.node_states[:1500], 0),
                               1e-3, open_loop=ol)
        runs[name] = write_recording(tmp_path / f"{name}.mcap", rd, attachments=att)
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
        assert back.design.digest == atr_design.digest
    code = main(["analyze", str(runs["closed"]), "--baseline", str(runs["open"]), "--json",
                 "--quiet", "--segments", "2"])
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["recording"] == str(runs["closed"])
    assert doc["modes"]
    assert all(set(m) == JSON_KEYS for m in doc["modes"])
    assert doc["baseline"]["recording"] == str(runs["open"])


def test_cli_names_a_missing_recording(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                       ) -> None:
    missing = tmp_path / "nope.mcap"
    assert main(["analyze", str(missing), "--quiet"]) == 2
    assert str(missing) in capsys.readouterr().err


def test_json_without_a_design(short_runs: tuple[LoopResult, LoopResult]) -> None:
    """No plant, no design: identification still runs, modes are unlabelled."""
    from blade_analysis.report import analyze

    closed, _ = short_runs
    an = analyze(RunData.from_loop(closed, 1e-3, open_loop=False), settings=FAST)
    doc = json_summary(an)
    assert doc["modes"] == []  # nothing to label against
    assert doc["unlabelled_poles"]


def test_fast_decoder_matches_mcap_ros2() -> None:
    """The schema-driven CDR fast path decodes exactly what mcap_ros2 decodes."""
    from blade_ros.bag import loop_definitions as _definitions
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
    from blade_ros.bag import BagWriter
    from blade_ros.bag import loop_definitions as _definitions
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


def test_predicted_aliases_of_modes_above_nyquist(atr_plant: Plant, atr_design: Design
                                                  ) -> None:
    """A mode above 500 Hz sampled at 1 kHz folds into the band with a raised ζ; the
    full-plant closed loop (discrete) holds the same pole."""
    from blade_analysis.predict import predictions

    pred = predictions(atr_plant, atr_design)
    cls, f_true, f_a, z_a = next(a for a in pred.aliases if a[0] == "tors7")
    assert f_true > 500.0
    assert f_a == pytest.approx(abs(1000.0 - f_true), rel=0.05)
    assert z_a == pytest.approx(0.008 * f_true / f_a, rel=0.05)  # same real part
    assert pred.alias_near(f_a, z_a) == (cls, f_true)
    near = pred.full_closed_near(f_a)
    assert near is not None
    assert near[1] == pytest.approx(z_a, rel=0.01)


@pytest.mark.slow
def test_a_blade_loop_recording_is_analysed(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    """End to end on the node set's own recording (`blade loop --record`, 3 s, in-process,
    isolated ROS domain): the attached design labels the modes."""
    import os
    import subprocess
    import sys

    blade = Path(sys.prefix) / "bin" / "blade"
    out = tmp_path / "loop.mcap"
    env = {**os.environ, "ROS_DOMAIN_ID": str(101 + os.getpid() % 100),
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    res = subprocess.run([str(blade), "loop", "--in-process", "--duration", "3",
                          "--structural-damping", "0.008", "--record", str(out)],
                         capture_output=True, text=True, timeout=900, env=env, check=False)
    if res.returncode != 0 and "rclpy" in res.stderr:
        pytest.skip(f"ROS 2 not usable here: {res.stderr[-300:]}")
    assert res.returncode == 0, res.stderr[-2000:]
    assert main(["analyze", str(out), "--json", "--quiet", "--segments", "2"]) == 0
    doc = json.loads(capsys.readouterr().out)
    labels = {m["class"] for m in doc["modes"]}
    assert {"bc1", "tors1", "bc2"} <= labels
    for m in doc["modes"]:
        if m["class"] in ("bc1", "tors1", "bc2"):
            assert m["frequency_hz"] == pytest.approx(m["predicted_frequency_hz"], rel=0.01)
