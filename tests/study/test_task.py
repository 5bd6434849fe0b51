"""The case task: the nominal design's controller on the case's plant. Checked against the
design's own stability record, the loop layer called directly with the design, and the
sampled loop's covariance prediction."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from blade_loop.direct import run_direct
from blade_model.blade import load_blade
from blade_model.designfile import DesignFile, load_design
from blade_model.noise import NoiseSpec
from blade_model.plant import Plant, build_plant
from blade_model.sampled_loop import loop_stability
from blade_study.spec import Spec, parse_spec
from blade_study.task import LoopController, compute_design, design_request, run_case

NOISE = NoiseSpec(0.01, None, None, (1, 2, 3), 10.0, 1e-3)
NOISE_YAML = "{disturbance_std: 0.01, directions: [1, 2, 3], command_std: 10.0, " \
    "sensor_std: 0.001}"
STEPS = 2000


@pytest.fixture(scope="module")
def nominal(atr_plant: Plant, atr_design_file_zs008: Path) -> tuple[Plant, DesignFile]:
    """The ATR's plant at its own speed and the ζs = 0.008 design as the session's design
    cache holds it (where the case task finds it by digest: the same arrays)."""
    return atr_plant, load_design(atr_design_file_zs008)


def _spec(axes: str, compute: str = "[stability, poles, predicted_rms, run]",
          node: int = 6) -> Spec:
    text = (f"study: t\ncompute: {compute}\naxes: {axes}\nnode: {node}\n"
            f"fixed: {{duration: {STEPS / 1000}, seed: 5, zeta_s: 0.008}}\n"
            f"noise: {NOISE_YAML}\n")
    return parse_spec(yaml.safe_load(text), "test spec")


def _rows(spec: Spec) -> list[dict[str, Any]]:
    cases = spec.cases()
    data = compute_design(design_request(spec, cases[0]))
    return [run_case(spec, c, data) for c in cases]


def test_the_nominal_case_is_the_design_on_its_own_plant(
        nominal: tuple[Plant, DesignFile]) -> None:
    plant, des = nominal
    spec = _spec("{speed_ratio: [1.0]}")
    assert design_request(spec, spec.cases()[0]).digest == des.digest
    (row,) = _rows(spec)
    assert row["status"] == "ok", row["error"]
    assert row["design_digest"] == des.digest
    assert row["growth_rate"] == pytest.approx(des.stability["linear"].growth_rate, rel=1e-9)
    assert row["stable"] is True
    ref = run_direct(plant, des, STEPS, 5, noise=NOISE).rms_node()
    got = [row[f"rms.{q}{i}"] for q in "FM" for i in (1, 2, 3)]
    assert got == list(np.concatenate([ref["F"], ref["M"]]))  # bit for bit


def test_an_off_speed_case_runs_the_nominal_controller_on_the_other_plant(
        nominal: tuple[Plant, DesignFile]) -> None:
    plant, des = nominal
    slow = build_plant(load_blade("atr"), 0.9 * plant.omega)
    assert slow.modes.frequency_hz[0] != pytest.approx(plant.modes.frequency_hz[0], rel=1e-3)
    (row,) = _rows(_spec("{speed_ratio: [0.9]}"))
    assert row["status"] == "ok", row["error"]
    assert row["rotor_speed"] == pytest.approx(0.9 * float(np.linalg.norm(plant.omega)))
    ref_st = loop_stability(des, slow, "linear", 0.008, des.filter)
    assert row["growth_rate"] == pytest.approx(ref_st.growth_rate, rel=1e-9)
    assert row["worst_mode"] == ref_st.mode
    ref = run_direct(slow, des, STEPS, 5, noise=NOISE).rms_node()
    assert [row[f"rms.F{i}"] for i in (1, 2, 3)] == list(ref["F"])
    nominal_row = _rows(_spec("{speed_ratio: [1.0]}", "[run]"))[0]
    assert nominal_row["rms.F3"] != row["rms.F3"]


def test_late_commands_the_design_does_not_know_of(nominal: tuple[Plant, DesignFile]) -> None:
    """One step of delay the ζs = 0.008 design does not know of makes its loop unstable;
    the direct-call run and the sampled loop's covariance agree on that loop until the
    controller's limits cut in."""
    _, des = nominal
    spec = parse_spec(yaml.safe_load(
        "study: t\ncompute: [stability, predicted_rms, run]\naxes: {extra_delay: [0, 1]}\n"
        f"fixed: {{duration: 0.3, seed: 5, zeta_s: 0.008}}\nnoise: {NOISE_YAML}\n"), "late")
    data = compute_design(design_request(spec, spec.cases()[0]))
    tmp = Path(os.environ["BLADE_DESIGN_CACHE"]) / f"{des.digest}.npz"
    assert tmp.read_bytes() == data
    late = LoopController.of(load_design(tmp), 0.008, 2)
    n_act = des.K.shape[0]
    assert late.K.shape == (n_act, des.K.shape[1] + 2 * n_act)
    assert np.array_equal(late.K[:, : des.K.shape[1]], des.K)
    assert not late.K[:, des.K.shape[1]:].any()
    on_time, one_late = (run_case(spec, c, data) for c in spec.cases())
    assert (on_time["loop_delay"], one_late["loop_delay"]) == (0, 1)
    assert on_time["stable"] is True
    assert one_late["stable"] is False
    assert one_late["growth_rate"] > 1.0
    assert one_late["command_limited"] == 0  # still linear after 0.3 s
    for row in (on_time, one_late):
        for q in ("F2", "F3", "M1"):
            assert row[f"rms.{q}"] == pytest.approx(row[f"pred_rms.{q}"], rel=0.15)


@pytest.mark.usefixtures("nominal")  # the design in the session's cache
def test_a_failing_case_is_a_row_with_its_error() -> None:
    (row,) = _rows(_spec("{speed_ratio: [1.0]}", "[run]", node=99))
    assert row["status"] == "error"
    assert row["error"] == "ValueError: observed node 99 outside 1..13"
    assert "rms.F1" not in row


def test_a_faulted_case_is_the_loop_with_that_fault(nominal: tuple[Plant, DesignFile]) -> None:
    """``faults`` act in the run's plant as `run_direct(faults=)` applies them; the RMS from
    the onset on is the run's over those steps; an unfaulted case of the same study has the
    columns, NaN."""
    from blade_loop.faults import parse_fault

    plant, des = nominal
    spec = _spec('{faults: [none, "actuator:dead:4-7@1+gain:0.5@1.5"]}', "[run]")
    clean, faulted = _rows(spec)
    assert clean["status"] == faulted["status"] == "ok", faulted["error"]
    n = plant.layout.n_actuators
    faults = (parse_fault("actuator:dead:4-7@1", n, n), parse_fault("gain:0.5@1.5", n, n))
    res = run_direct(plant, des, STEPS, 5, noise=NOISE, faults=faults)
    ref = res.rms_node()
    assert [faulted[f"rms.{q}"] for q in ("F1", "F2", "F3")] == list(ref["F"])
    loads = res.node_states[1000:, 0, :6]
    assert faulted["fault_onset_s"] == pytest.approx(1.0)
    assert [faulted[f"fault_rms.{q}"] for q in ("F1", "F2", "F3", "M1", "M2", "M3")] == list(
        np.sqrt(np.mean(loads**2, axis=0)))
    assert clean["rms.F3"] != faulted["rms.F3"]
    assert np.isnan(clean["fault_onset_s"])
    assert np.isnan(clean["fault_rms.F1"])
