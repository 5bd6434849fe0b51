"""The report's parts on small synthetic inputs whose answer is known by construction: the
HTML builders escape every text, the tables list each mode of the loop that ran with the
right identification or reason, the page shows them, the captions cover every figure."""

from __future__ import annotations

import numpy as np
import pytest

from blade_analysis.compute import PAIR_FREQUENCY_TOL, PAIR_MAC_MIN, Analysis
from blade_analysis.identify import OUTPUT_ONLY, Identification, Settings
from blade_analysis.page import Markup, element, join, report_page, text, void
from blade_analysis.predict import LoopModel, LoopPole, pair_modes
from blade_analysis.recording import LoopInfo, RunData
from blade_analysis.report_figures import CAPTIONS
from blade_analysis.stabilization import Diagram, IdentifiedMode, StabilityCriteria
from blade_analysis.tables import json_summary, merge_rows, mode_rows, mode_table

E = np.eye(4, dtype=complex)  # the four poles' shapes at 4 sensors: orthogonal


def test_element_escapes_text_and_attributes() -> None:
    assert text("a < b & 'c' \"d\"") == "a &lt; b &amp; &#x27;c&#x27; &quot;d&quot;"
    p = element("p", "x < 1", class_="note' onload='x")
    assert p == "<p class='note&#x27; onload=&#x27;x'>x &lt; 1</p>"
    assert isinstance(p, Markup)
    # markup from the builders is kept, a plain string with tags is not
    assert element("li", element("b", "1"), "<b>2</b>") == "<li><b>1</b>&lt;b&gt;2&lt;/b&gt;</li>"
    assert text(p) is p
    assert void("img", src="a b.png", alt="<x>") == "<img src='a b.png' alt='&lt;x&gt;'>"
    assert join(["<", element("i", "&")], sep="|") == "&lt;|<i>&amp;</i>"


def test_merge_rows_attaches_the_open_loop_row_of_each_class() -> None:
    closed = [{"class": "bf1", "frequency_hz": 12.0}, {"class": "bc1", "frequency_hz": 12.2}]
    open_ = [{"class": "bc1", "frequency_hz": 12.1, "damping_ratio": 0.01,
              "damping_ratio_std": 0.001, "predicted_damping_ratio": 0.008,
              "predicted_frequency_hz": 12.15},
             {"class": "tors1", "frequency_hz": 55.0, "damping_ratio": 0.02,
              "damping_ratio_std": None, "predicted_damping_ratio": 0.008,
              "predicted_frequency_hz": 55.3}]
    assert merge_rows(closed, open_) == [
        {"class": "bf1", "frequency_hz": 12.0},
        {"class": "bc1", "frequency_hz": 12.2, "open_frequency_hz": 12.1,
         "open_damping_ratio": 0.01, "open_damping_ratio_std": 0.001,
         "open_predicted_damping_ratio": 0.008},
        {"class": "tors1", "open_frequency_hz": 55.0, "open_damping_ratio": 0.02,
         "open_damping_ratio_std": None, "open_predicted_damping_ratio": 0.008,
         "open_predicted_frequency_hz": 55.3}]
    assert closed[1] == {"class": "bc1", "frequency_hz": 12.2}  # the inputs stay as they were


def _analysis() -> Analysis:
    """A closed loop with physical poles bf1 10 Hz, bc1 30 Hz, bf2 100 Hz and tors1 460 Hz
    (above the 450 Hz band at 1 kHz). Identified: 10.05 Hz with bf1's shape (pairs), 30.1 Hz
    with MAC 0.2 with bc1's shape (too low: unpaired), nothing near bf2."""
    poles = tuple(LoopPole("physical", c, f, z, E[:, j], 1.0) for j, (c, f, z) in enumerate(
        (("bf1", 10.0, 0.012), ("bc1", 30.0, 0.05), ("bf2", 100.0, 0.05),
         ("tors1", 460.0, 0.05))))
    loop = LoopModel("linear", 0.008, False, 1e-3, 40, poles, {p.mode: p for p in poles})
    mixed = (2 * E[:, 0] + E[:, 1]) / np.sqrt(5)  # MAC with bc1: 1/5
    modes = [IdentifiedMode(10.05, 0.011, E[:, 0], 20, (10, 12), OUTPUT_ONLY, 0.001, 0.02),
             IdentifiedMode(30.1, 0.04, mixed, 20, (10, 12), OUTPUT_ONLY, 0.002, 0.03)]
    pr = pair_modes([m.frequency_hz for m in modes], [m.damping_ratio for m in modes],
                    [m.shape for m in modes], loop, mac_min=PAIR_MAC_MIN,
                    frequency_tol=PAIR_FREQUENCY_TOL)
    assert pr.pole_of == [0, None]
    modes = [modes[0].replace(label="bf1", label_mac=pr.mac_of[0]),
             modes[1].replace(label_mac=pr.mac_of[1])]
    res = Identification(OUTPUT_ONLY, modes, Diagram([], [], StabilityCriteria()), 1e-3, 2000,
                         2, Settings())
    run = RunData("synthetic <run>", 1e-3, np.zeros((2000, 4)))
    info = LoopInfo("linear", 0.008, None, "1", 2.0)
    return Analysis(run, None, None, None, None, {"closed output-only": res},
                    {"recording": "synthetic <run>"}, {"closed": loop}, {"closed": info},
                    {"closed output-only": pr})


def test_mode_table_lists_every_mode_of_the_loop_that_ran() -> None:
    an = _analysis()
    rows = {r["class"]: r for r in mode_table(an, "closed output-only")}
    assert list(rows) == ["bf1", "bc1", "bf2", "tors1"]
    bf1 = rows["bf1"]
    assert bf1["identified"] is True
    assert bf1["reason"] is None
    assert (bf1["frequency_hz"], bf1["damping_ratio"]) == (10.05, 0.011)
    assert bf1["damping_ratio_2sigma"] == pytest.approx(0.002)
    assert (bf1["predicted_frequency_hz"], bf1["predicted_damping_ratio"]) == (10.0, 0.012)
    assert bf1["mac"] == pytest.approx(1.0)
    assert not any(rows[c]["identified"] for c in ("bc1", "bf2", "tors1"))
    assert rows["bc1"]["reason"] == ("MAC below the threshold: the identified pole at 30.10 Hz "
                                     "has MAC 0.20 < 0.5 with the predicted shape")
    assert rows["bc1"]["mac"] == pytest.approx(0.2)
    assert rows["bf2"]["reason"] == "no stable pole: none identified within 3 % of 100.00 Hz"
    assert rows["tors1"]["reason"].startswith("outside the band: predicted at 460.0 Hz, above "
                                              "the identification band (450 Hz")
    # per identified mode: the 30.1 Hz mode is paired with nothing
    ident = mode_rows(an, "closed output-only")
    assert [(r["class"], r["paired_pole"]) for r in ident] == [("bf1", "bf1"), (None, None)]
    doc = json_summary(an)
    assert [r["class"] for r in doc["not_identified"]] == ["bc1", "bf2", "tors1"]
    assert [r["frequency_hz"] for r in doc["unlabelled_poles"]] == [30.1]
    assert doc["estimator_poles"] == []


def test_the_page_escapes_captions_and_shows_the_sections() -> None:
    page = report_page(_analysis(), [("damping.png", "ζ < 0.05 & <b>bold</b>")],
                       [("sub/index.html", "a 'sub' report")])
    assert "ζ &lt; 0.05 &amp; &lt;b&gt;bold&lt;/b&gt;" in page
    assert "<b>" not in page
    assert "synthetic &lt;run&gt;" in page
    assert "<run>" not in page
    assert "<img src='damping.png' alt='damping'>" in page
    assert "<a href='sub/index.html'>sub/index.html</a> — a &#x27;sub&#x27; report." in page
    assert "<h2>Closed loop: from the measured sensors (output-only SSI-COV)</h2>" in page
    assert "<li>bf2: no stable pole: none identified within 3 % of 100.00 Hz</li>" in page
    assert "10.0500 ± 0.0400" in page  # f id ± 2σ of bf1
    assert page.startswith("<!doctype html><html><head>")
    assert page.rstrip().endswith("</body></html>")


def test_every_caption_is_filled_and_names_no_internal_label() -> None:
    fields = {"shown": "closed: x", "nyq": 500.0, "loads": "loads", "method": "dither",
              "key": "closed dither", "what": "w", "criteria": "c", "run": "r"}
    for name, template in CAPTIONS.items():
        caption = template.format(**fields)
        assert "{" not in caption, name
        for word in ("issue", "acceptance", "helper"):
            assert word not in caption.lower(), (name, word)
