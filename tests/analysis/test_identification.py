"""Identification on known linear systems (the frequencies within 0.5 %, the damping ratios
within 10 % input–output and 20 % output-only), the calibration of the output-only
jackknife (±2σ coverage in a small Monte-Carlo), the numerical pieces, and (slow) the
issue's acceptance 2 on the ATR loop: 60 s closed- and open-loop records of three held-out
seeds identified from measurable signals — the recorded dither and the sensor voltages
(met), and the sensor voltages alone from ambient records (not met: strict xfail)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from numpy.lib.stride_tricks import sliding_window_view

from blade_analysis.errors import AnalysisError
from blade_analysis.identify import (
    DEFAULT_BANDS,
    DITHER,
    OUTPUT_ONLY,
    Settings,
    band_plan,
    identify_dither,
    identify_io,
    identify_output_only,
)
from blade_analysis.predict import (
    LoopModel,
    LoopPole,
    loop_model,
    pair_modes,
    paired_by_class,
    predictions,
)
from blade_analysis.stabilization import (
    STABLE,
    IdentifiedMode,
    StabilityCriteria,
    _merge_duplicates,
    label_modes,
    mac,
    select_modes,
    stabilization,
)
from blade_analysis.subspace import (
    correlations,
    era,
    lag_sums,
    lowpass_decimate,
    moesp,
    moesp_gram,
    select_references,
    window_gram,
)
from blade_analysis.synthetic import modal_truth, simulate
from blade_loop.direct import run_direct
from blade_model.control import Design
from blade_model.dither import Dither, DitherSpec
from blade_model.plant import Plant

from .conftest import NOISE

# Modes 12-250 Hz including ζ = 0.008 and 0.05: the range the identification must cover.
FREQ = (12.0, 31.0, 75.0, 140.0, 250.0)
ZETA = (0.008, 0.05, 0.02, 0.008, 0.05)
TRUTH = modal_truth(FREQ, ZETA, n_out=8, n_in=4, dt=1e-3, seed=0)
# IO: 4 measured white inputs, unmeasured process noise (10 % of the input), output noise
# 5 % of each output's RMS.
IO_SETTINGS = Settings(horizon=10, max_order=40)
OO_SETTINGS = Settings(ssi_max_order=40)


def _check(modes: list[IdentifiedMode], f_tol: float, z_tol: float) -> list[tuple[float, ...]]:
    """Match each true mode to the nearest identified one; return (f err, ζ err) rows."""
    f_id = np.array([m.frequency_hz for m in modes])
    out: list[tuple[float, ...]] = []
    for f, z in zip(FREQ, ZETA, strict=True):
        j = int(np.argmin(np.abs(f_id - f)))
        m = modes[j]
        ef, ez = m.frequency_hz / f - 1, m.damping_ratio / z - 1
        out.append((f, m.frequency_hz, z, m.damping_ratio, ef, ez))
        assert abs(ef) < f_tol, f"mode {f} Hz identified at {m.frequency_hz:.4f} Hz"
        assert abs(ez) < z_tol, f"mode {f} Hz: ζ {m.damping_ratio:.5f} vs {z}"
    return out


@pytest.mark.parametrize("seed", [1, 2])
def test_io_identification_60s(seed: int) -> None:
    """Input–output, 60 s at 1 kHz: frequencies within 0.5 %, ζ within 10 %."""
    run = simulate(TRUTH, 60.0, seed=seed)
    res = identify_io(run.y, run.u, run.dt, IO_SETTINGS)
    rows = _check(res.modes, 0.005, 0.10)
    assert len(res.modes) == len(FREQ)  # no spurious physical mode
    for m in res.modes:
        assert np.isfinite(m.damping_ratio_std)
        assert m.damping_ratio_std > 0
    assert max(abs(r[5]) for r in rows) < 0.05  # in fact within 5 % on these seeds


def test_output_only_identification_300s() -> None:
    """Output-only, 300 s: frequencies within 0.5 %, ζ within 20 %."""
    run = simulate(TRUTH, 300.0, seed=11)
    res = identify_output_only(run.y, run.dt, OO_SETTINGS)
    _check(res.modes, 0.005, 0.20)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [12, 13, 14])
def test_output_only_identification_300s_more_seeds(seed: int) -> None:
    run = simulate(TRUTH, 300.0, seed=seed)
    _check(identify_output_only(run.y, run.dt, OO_SETTINGS).modes, 0.005, 0.20)


def test_standard_errors_cover_the_spread_over_records() -> None:
    """The segment standard error of ζ is of the size of the record-to-record scatter."""
    est, se = [], []
    for seed in (21, 22, 23, 24):
        run = simulate(TRUTH, 30.0, seed=seed)
        m = identify_io(run.y, run.u, run.dt, IO_SETTINGS).modes[0]
        est.append(m.damping_ratio)
        se.append(m.damping_ratio_std)
    scatter = float(np.std(est, ddof=1))
    assert 0.2 < float(np.mean(se)) / scatter < 5.0


def test_window_gram_is_exact() -> None:
    v = np.random.default_rng(0).normal(size=(300, 3))
    for t in (1, 4, 9):
        w = sliding_window_view(v, (t, 3))[:, 0].reshape(-1, 3 * t)
        np.testing.assert_allclose(window_gram(v, t), w.T @ w, atol=1e-10)
    s = lag_sums(v, 5, chunk=17)
    for tau in range(5):
        np.testing.assert_allclose(s[tau], v[tau:].T @ v[:300 - tau], atol=1e-10)


def test_noise_free_realizations_are_exact() -> None:
    """Without noise both realizations return the true poles."""
    run = simulate(TRUTH, 4.0, seed=3, process_noise=0.0, output_noise=0.0)
    sets = moesp(moesp_gram(run.y, run.u, 6), [10], run.dt)  # (ridge 1e-10 on the Gram)
    np.testing.assert_allclose(sets[0].frequency_hz, FREQ, rtol=1e-4)
    np.testing.assert_allclose(sets[0].damping_ratio, ZETA, rtol=2e-3)
    # impulse response → ERA (the SSI-COV realization step)
    imp = np.zeros((400, TRUTH.C.shape[0], TRUTH.B.shape[1]))
    x = TRUTH.B.copy()
    for k in range(400):
        imp[k] = TRUTH.C @ x
        x = TRUTH.A @ x
    s = era(imp, [10], TRUTH.dt, 40, 40)[0]
    np.testing.assert_allclose(s.frequency_hz, FREQ, rtol=1e-8)
    np.testing.assert_allclose(s.damping_ratio, ZETA, rtol=1e-6)


def test_stabilization_and_selection() -> None:
    run = simulate(TRUTH, 20.0, seed=5)
    sets = moesp(moesp_gram(run.y, run.u, 10), list(range(8, 41, 4)), run.dt)
    dg = stabilization(sets)
    assert all(st.shape == (len(s),) for s, st in zip(dg.sets, dg.status, strict=True))
    assert (dg.status[0] == 0).all()  # nothing to compare the first order with
    assert sum(int((st == STABLE).sum()) for st in dg.status) > 20
    modes = select_modes(dg, "io")
    assert [round(m.frequency_hz) for m in modes] == [12, 31, 75, 140, 250]
    assert "MAC > 0.98" in dg.criteria.describe()


def test_mac_and_labels() -> None:
    a = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]], dtype=complex)
    np.testing.assert_allclose(mac(a, a * 1j), [[1.0, 0.25], [0.25, 1.0]])
    modes = [IdentifiedMode(10.2, 0.01, a[:, 1], 5, (1,), "io"),
             IdentifiedMode(9.9, 0.01, a[:, 0], 5, (1,), "io"),
             IdentifiedMode(30.0, 0.01, a[:, 0], 5, (1,), "io")]
    out = label_modes(modes, np.array([10.0, 10.1]), a, ("bf1", "bc1"))
    assert [m.label for m in out] == ["bc1", "bf1", None]  # shape decides, not order
    assert out[0].label_mac == pytest.approx(1.0)


def test_errors_name_the_problem() -> None:
    y = np.random.default_rng(0).normal(size=(500, 3))
    u = np.zeros((500, 2))
    with pytest.raises(AnalysisError, match="zero on every channel"):
        identify_io(y, u, 1e-3)
    with pytest.raises(AnalysisError, match="too few"):
        moesp_gram(y[:30], y[:30, :1], 10)
    with pytest.raises(AnalysisError, match="constant"):
        moesp_gram(np.ones((500, 2)), y[:, :1], 5)
    with pytest.raises(AnalysisError, match="too few"):
        correlations(y[:50], 40)


# --- output-only: bands, decimation, references, jackknife calibration -------------------

#: Two modes in one band (4 outputs): the small Monte-Carlo of the jackknife's coverage.
MC_FREQ, MC_ZETA = (20.0, 47.0), (0.02, 0.01)
MC_TRUTH = modal_truth(MC_FREQ, MC_ZETA, n_out=4, n_in=2, dt=1e-3, seed=4)
MC_SETTINGS = Settings(ssi_bands=((10.0, 60.0),), ssi_max_order=40)


def test_band_plan_of_the_atr_bands() -> None:
    """Low band decimated 6× (anti-alias corner 1.25 f_hi), middle 2×, top at full rate;
    block rows from 1.5 periods of the band's lowest frequency."""
    st = Settings()
    plans = [band_plan(lo, min(hi, 450.0), 1e-3, st) for lo, hi in DEFAULT_BANDS]
    assert [p.decimation for p in plans] == [6, 2, 1]
    assert plans[0].cutoff_hz == pytest.approx(56.25)
    assert plans[2].cutoff_hz == 0.0
    assert [p.rows for p in plans] == [25, 17, 12]
    # the Hankel matrix of the low band spans > 3 periods of a 12 Hz mode
    assert (2 * plans[0].rows + 1) * plans[0].dt * 12.0 > 3.0


def test_filtered_decimated_impulse_response_keeps_the_poles() -> None:
    """Causal low-pass + decimation adds the filter's poles and keeps the system's exactly
    (ERA of the decimated impulse response of the cascade)."""
    imp = np.zeros((6000, MC_TRUTH.C.shape[0]))
    x = MC_TRUTH.B[:, 0].copy()
    for k in range(1, imp.shape[0]):
        imp[k] = MC_TRUTH.C @ x
        x = MC_TRUTH.A @ x
    q = 4
    from scipy.signal import butter, sosfilt

    sos = butter(8, 75.0 / 500.0, output="sos")
    cascade = sosfilt(sos, imp, axis=0)  # impulse response of system × filter
    np.testing.assert_allclose(lowpass_decimate(imp, q, 75.0, 1e-3),
                               sosfilt(sos, imp - imp.mean(axis=0), axis=0)[::q], atol=1e-12)
    markov = cascade[q::q][:, :, None]  # y_{q j} = C' (A'^q)^(j-1) B'', j ≥ 1
    s = era(markov[:200], [12], q * 1e-3, 60, 60)[0]
    for f, z in zip(MC_FREQ, MC_ZETA, strict=True):
        j = int(np.argmin(np.abs(s.frequency_hz - f)))
        assert s.frequency_hz[j] == pytest.approx(f, rel=1e-6)
        assert s.damping_ratio[j] == pytest.approx(z, rel=1e-4)


def test_references_span_every_mode() -> None:
    """Channel 0 sees one mode, channel 1 the other, 2 and 3 copies of 0: two references
    are channel 1 and one of the copies, never two copies."""
    run = simulate(MC_TRUTH, 10.0, seed=3)
    rng = np.random.default_rng(0)
    y = np.column_stack([run.y[:, 0], run.y[:, 1], 2 * run.y[:, 0], -run.y[:, 0]])
    y = y + 1e-3 * rng.normal(size=y.shape)
    refs = select_references(correlations(y, 20), 2)
    assert 1 in refs
    assert len(refs) == 2


def test_output_only_jackknife_covers_the_truth() -> None:
    """20 synthetic 60 s records: both modes found, RMS error of f < 0.5 % and of ζ < 25 %,
    and the jackknife ±2σ interval contains the true f and ζ in ≥ 80 % of the (mode,
    record) pairs (calibration; bench/bench_identification_mc.py does the same on the ATR
    loop). On these seeds: coverage 0.95–1.0, the z-scores' spread ≈ 0.75 (σ slightly
    conservative)."""
    cov_f, cov_z, ef, ez = [], [], [], []
    for seed in range(20):
        run = simulate(MC_TRUTH, 60.0, seed=500 + seed)
        res = identify_output_only(run.y, run.dt, MC_SETTINGS)
        f_id = np.array([m.frequency_hz for m in res.modes])
        for f, z in zip(MC_FREQ, MC_ZETA, strict=True):
            m = res.modes[int(np.argmin(np.abs(f_id - f)))]
            assert abs(m.frequency_hz / f - 1) < 0.01, f"seed {seed}: {f} Hz not found"
            assert np.isfinite(m.damping_ratio_std)
            cov_f.append(abs(m.frequency_hz - f) <= 2 * m.frequency_std_hz)
            cov_z.append(abs(m.damping_ratio - z) <= 2 * m.damping_ratio_std)
            ef.append(m.frequency_hz / f - 1)
            ez.append(m.damping_ratio / z - 1)
    assert np.sqrt(np.mean(np.square(ef))) < 0.005
    assert np.sqrt(np.mean(np.square(ez))) < 0.25
    assert np.mean(cov_f) >= 0.8, f"f coverage {np.mean(cov_f):.2f}"
    assert np.mean(cov_z) >= 0.8, f"ζ coverage {np.mean(cov_z):.2f}"


# --- the dither method and the pairing of close modes -----------------------------------

def test_dither_identifies_the_closed_loop_consistently() -> None:
    """A synthetic closed loop u = −G y + d (the feedback correlates the commands with the
    process and output noise): IO from the dither d to y finds the closed-loop poles
    eig(A − B G C) within 0.5 % in f and 10 % in ζ, and their ±2σ jackknife intervals
    cover them; the noise reaches y through the loop only."""
    truth = modal_truth((15.0, 40.0), (0.02, 0.01), n_out=6, n_in=3, dt=1e-3, seed=5)
    gain = 10.0 * np.random.default_rng(1).normal(size=(3, 6))
    rng = np.random.default_rng(8)
    acl = truth.A - truth.B @ gain @ truth.C
    lam = np.linalg.eigvals(acl)
    assert np.max(np.abs(lam)) < 1.0
    s_cl = np.log(lam[lam.imag > 0]) / truth.dt
    s_cl = s_cl[np.argsort(np.abs(s_cl))]
    f_cl, z_cl = np.abs(s_cl) / (2 * np.pi), -s_cl.real / np.abs(s_cl)
    assert np.all(np.abs(z_cl / np.array([0.02, 0.01]) - 1) > 0.1)  # the loop moved them
    n = 60_000
    d = Dither(DitherSpec(1.0, seed=1), 3, truth.dt).voltages(n)
    e, v = rng.normal(size=(n, 3)), rng.normal(size=(n, 6))
    x = np.zeros(truth.A.shape[0])
    y = np.zeros((n, 6))
    for k in range(n):
        y[k] = truth.C @ x + 0.05 * v[k]
        u = -gain @ y[k] + d[k]
        x = truth.A @ x + truth.B @ (u + 0.5 * e[k])
    res = identify_dither(y, d, truth.dt, Settings(ssi_bands=((5.0, 60.0),), dither_horizons=(14,),
                                                   max_order=40))
    f_id = np.array([m.frequency_hz for m in res.modes])
    for f, z in zip(f_cl, z_cl, strict=True):
        m = res.modes[int(np.argmin(np.abs(f_id - f)))]
        assert m.frequency_hz == pytest.approx(f, rel=0.005)
        assert m.damping_ratio == pytest.approx(z, rel=0.10)
        assert abs(m.damping_ratio - z) <= 2 * m.damping_ratio_std
    with pytest.raises(AnalysisError, match="dither is zero"):
        identify_dither(y, np.zeros_like(d), truth.dt)


def _pole(mode: str, f: float, z: float, shape: np.ndarray) -> LoopPole:
    return LoopPole("physical", mode, f, z, (shape / np.linalg.norm(shape)).astype(complex), 1.0)


def test_close_modes_pair_by_their_subspace() -> None:
    """bf1 and bc1 of the open-loop ATR lie 0.5 % apart with orthogonal shapes; an
    identified pair whose first shape is mixed (MAC 0.2 with bf1) pairs by the S2MAC with
    the pair's subspace and then by frequency; the same mixed shape on an isolated mode
    stays unpaired (plain MAC)."""
    a = np.array([1.0, 1.0, -1.0, -1.0, 0.0])
    b = np.array([-1.0, 1.0, -1.0, 1.0, 0.0])
    c = np.array([0.0, 0.0, 0.0, 0.0, 1.0])
    poles = (_pole("bf1", 12.09, 0.008, a), _pole("bc1", 12.15, 0.008, b),
             _pole("bf2", 32.0, 0.008, c))
    loop = LoopModel("linear", 0.008, True, 1e-3, 6, poles, {p.mode: p for p in poles})
    mixed = (a + 2 * b) / np.linalg.norm(a + 2 * b)
    pr = pair_modes([12.094, 12.152], [0.0082, 0.0079], [mixed, b / 2], loop)
    assert [loop.poles[i].mode for i in pr.pole_of if i is not None] == ["bf1", "bc1"]
    assert pr.mac_of[0] == pytest.approx(0.2)
    alone = (c + 2 * b) / np.linalg.norm(c + 2 * b)
    assert pair_modes([32.01], [0.008], [alone], loop).pole_of == [None]


def test_a_heavily_damped_loop_pole_takes_no_identified_mode() -> None:
    """The main job's closed-loop tors3 (seed 1, 30 s): its identified pole (280.49 Hz,
    ζ 0.054, MAC 0.999 with tors3) was paired with an estimator pole of ζ 0.85 nearby, which
    freed tors3 for a folded mode at 274.87 Hz (ζ 0.024, MAC 0.51 through its close-mode
    group's S2MAC). Poles of ζ ≥ 0.3 are no candidates: tors3 gets its own pole and the
    folded mode pairs with nothing."""
    t = np.array([1.0, 0.0, 0.0, 0.2])
    e = np.array([0.8, 0.6, 0.0, 0.0])  # the estimator pole: MAC 0.62 with t
    x = np.array([0.7, 0.0, 0.7, 0.1])  # the folded mode's identified shape: MAC ~0.5
    poles = (_pole("ext1", 263.41, 0.05, np.array([0.0, 0.0, 1.0, 0.0])),
             dataclasses.replace(_pole("tors2", 275.83, 0.847, e), kind="estimator"),
             _pole("tors3", 281.23, 0.05, t))
    loop = LoopModel("linear", 0.008, False, 1e-3, 6, poles,
                     {p.mode: p for p in poles if p.kind == "physical"})
    ident = [x / np.linalg.norm(x), t / np.linalg.norm(t)]
    assert mac(ident[0], poles[2].shape)[0, 0] > 0.5  # eligible for tors3 (S2MAC ≥ MAC)
    assert mac(ident[1], poles[1].shape)[0, 0] > 0.5  # and tors3's own pole for the other
    pr = pair_modes([274.87, 280.49], [0.024, 0.054], ident, loop)
    assert pr.pole_of == [None, 2]
    with_it = pair_modes([274.87, 280.49], [0.024, 0.054], ident, loop, damping_max=1.0)
    assert with_it.pole_of == [2, 1]  # the old behaviour: the sum of two scores won


def test_two_clusters_at_the_same_orders_are_two_modes() -> None:
    """Close modes with alike identified shapes at the same orders stay two modes; a mode
    split by a gap in its stable run (disjoint orders) is merged."""
    sh = np.array([1.0, 0.1, 0.0], dtype=complex)
    m1 = IdentifiedMode(12.10, 0.009, sh, 20, tuple(range(40, 120, 4)), DITHER)
    m2 = IdentifiedMode(12.16, 0.008, sh, 22, tuple(range(36, 124, 4)), DITHER)
    assert len(_merge_duplicates([m1, m2], StabilityCriteria())) == 2
    m3 = dataclasses.replace(m2, orders=tuple(range(124, 160, 4)), n_stable=9)
    assert _merge_duplicates([m1, m3], StabilityCriteria()) == [m1]


# --- acceptance 2 (slow): ATR loop, 60 s, held-out seeds, measurable signals only -------

#: Seeds not used in development. Development: 1, 2, 11-16 and the bench's 1000-1019; also
#: 101, 202, 303 (the held-out seeds of the output-only method until the dither method was
#: tuned on them) and 404, 505, 606 (held out for a flat 300 V dither, which missed the
#: closed loop's bf1 bound in two of them: +19.4 %, −15.1 %; the tilt came after).
HELD_OUT = (707, 808, 909)

#: The dither of the acceptance runs: 350 V RMS per channel, 8-320 Hz (every design mode;
#: the band's edges clear of bf1 and tors3), tilt 0.4 (more power to bf1, which the
#: actuators excite least); peak |ua| about 1200 V in the closed loop, below the 1500 V
#: limit; the dither's peak rate 0.64 MV/s, below the LQR's 1 MV/s limit.
ACCEPTANCE_DITHER = DitherSpec(350.0, 8.0, 320.0, tilt=0.4)


def _acceptance(plant: Plant, des: Design, open_loop: bool, method: str) -> list[str]:
    """Identify 60 s records of the held-out seeds from measurable signals only — ``dither``:
    the recorded dither and the sensors (:func:`identify_dither`), ``output-only``: the
    sensors alone — pair them with the loop that ran as the report does (frequency and MAC,
    S2MAC for close modes) and return the failures of the issue's acceptance 2: every design
    mode, |Δf| ≤ 0.5 %, |Δζ| ≤ 10 % of the loop's ζ (bf1 15 %; open loop 15 %), ±2σ contains
    the truth (f and ζ) in ≥ 80 % of the (mode, seed) pairs. Prints the per-mode numbers."""
    loop = loop_model(plant, None if open_loop else des, "linear",
                      des.params.structural_damping, des.params.dt, des.params.modes,
                      des.filter)
    classes = predictions(plant, des).closed_classes
    fails: list[str] = []
    covered: list[bool] = []
    name = "open" if open_loop else "closed"
    for seed in HELD_OUT:
        if method == DITHER:
            spec = dataclasses.replace(ACCEPTANCE_DITHER, seed=seed)
            res = run_direct(plant, des, 60_000, seed, open_loop=open_loop, noise=NOISE,
                             dither=spec)
            assert res.dither is not None
            assert res.clamp_count == 0  # the dither applied as recorded: no clamp, the
            # controller's 1 MV/s rate limit cuts at most 1e-5 of the channel-steps (its own
            # rate and the dither's peak together, 0-2 of 1.44 M per run on the dev seeds)
            assert res.command_limited <= 1e-5 * res.ua.size
            print(f"{name} {seed}: {res.command_limited} rate-limited channel-steps")
            idn = identify_dither(res.us, res.dither, des.params.dt)
        else:
            res = run_direct(plant, des, 60_000, seed, open_loop=open_loop, noise=NOISE)
            idn = identify_output_only(res.us, des.params.dt)
        found = paired_by_class(idn.modes, loop)
        for c in classes:
            f, z = loop.physical[c].frequency_hz, loop.physical[c].damping_ratio
            m = found.get(c)
            if m is None:
                fails.append(f"{name} seed {seed} {c}: not identified")
                print(f"{name} {seed} {c:6s} missing (truth {f:.3f} Hz, ζ {z:.4f})")
                covered.append(False)
                continue
            ef, ez = m.frequency_hz / f - 1, m.damping_ratio / z - 1
            ok = (abs(m.frequency_hz - f) <= 2 * m.frequency_std_hz
                  and abs(m.damping_ratio - z) <= 2 * m.damping_ratio_std)
            covered.append(ok)
            print(f"{name} {seed} {c:6s} f {m.frequency_hz:8.3f} ({100 * ef:+.2f} %) ζ "
                  f"{m.damping_ratio:.4f} vs {z:.4f} ({100 * ez:+.1f} %, σ "
                  f"{m.damping_ratio_std:.4f}) ±2σ covers: {ok}")
            z_tol = 0.15 if open_loop or c == "bf1" else 0.10
            if abs(ef) > 0.005:
                fails.append(f"{name} seed {seed} {c}: Δf {100 * ef:+.2f} %")
            if abs(ez) > z_tol:
                fails.append(f"{name} seed {seed} {c}: Δζ {100 * ez:+.1f} %")
    cov = float(np.mean(covered))
    print(f"{name} ({method}): ±2σ covers the truth in {cov:.2f} of the (mode, seed) pairs")
    if cov < 0.8:
        fails.append(f"{name}: coverage {cov:.2f} < 0.8")
    return fails


@pytest.mark.slow
@pytest.mark.parametrize("open_loop", [False, True], ids=["closed", "open"])
def test_acceptance_2_dither_atr_60s(atr_plant: Plant, atr_design_zs008: Design,
                                     open_loop: bool) -> None:
    """Acceptance 2 of the issue from measurable signals: the recorded dither
    (:data:`ACCEPTANCE_DITHER`, added by the controller as the LQR node adds it) and the
    sensor voltages; no disturbance, no plant state."""
    fails = _acceptance(atr_plant, atr_design_zs008, open_loop, DITHER)
    assert not fails, f"{len(fails)} failures:\n" + "\n".join(fails)


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="issue 16 item 2's goal is not met: from a 60 s "
                   "ambient record (no dither) the sensors alone do not give every design "
                   "mode within the bounds (ext1 lies 0.03 half-power bandwidths from a "
                   "controller pole in the closed loop; and the |Δζ| bounds lie near the "
                   "statistical floor of a 60 s ambient record: "
                   "bench/bench_output_only_floor.py); the bar stays here, and this marker "
                   "goes when the test passes")
@pytest.mark.parametrize("open_loop", [False, True], ids=["closed", "open"])
def test_acceptance_2_output_only_atr_60s(atr_plant: Plant, atr_design_zs008: Design,
                                          open_loop: bool) -> None:
    """The same bar for the output-only method from ambient records (the sensors alone)."""
    fails = _acceptance(atr_plant, atr_design_zs008, open_loop, OUTPUT_ONLY)
    assert not fails, f"{len(fails)} failures:\n" + "\n".join(fails)


def test_whitening_maps_the_band_to_unit_covariance_and_back() -> None:
    """`_whiten`: the whitened channels have the identity as zero-lag covariance, and the
    returned matrix maps them back to the original ones."""
    from blade_analysis.identify import _whiten

    rng = np.random.default_rng(5)
    y = rng.normal(size=(4000, 6)) @ rng.normal(size=(6, 6))
    white, back = _whiten(y)
    np.testing.assert_allclose(white.T @ white / y.shape[0], np.eye(6), atol=1e-10)
    np.testing.assert_allclose(white @ back, y, rtol=1e-10, atol=1e-10)


def test_whitened_output_only_returns_the_shapes_in_the_sensor_channels() -> None:
    """With the spatial whitening, the identified shapes are mapped back to the original
    channels: MAC > 0.99 with the true shapes of a two-mode system."""
    freq, zeta = (32.0, 55.0), (0.05, 0.05)
    truth = modal_truth(freq, zeta, n_out=8, n_in=2, dt=1e-3, seed=3)
    run = simulate(truth, 60.0, seed=4, output_noise=0.01)
    st = Settings(ssi_bands=((20.0, 45.0), (45.0, 100.0)), ssi_max_order=40)
    assert st.ssi_whiten
    res = identify_output_only(run.y, run.dt, st)
    assert len(res.modes) == 2, [m.frequency_hz for m in res.modes]
    for m, f, phi in zip(res.modes, freq, truth.shapes.T, strict=True):
        assert abs(m.frequency_hz / f - 1) < 0.005
        assert mac(m.shape, phi.astype(complex))[0, 0] > 0.99


@pytest.mark.slow
def test_output_only_on_a_closed_loop_atr_record_finds_the_weak_modes(
        atr_plant: Plant, atr_design_zs008: Design) -> None:
    """A 60 s ambient closed-loop ATR record (dev seed 16): the whitened SSI-COV finds at
    least 10 of the 13 design modes, each within 1 % in f of the loop's physical pole and
    its ζ within 3σ (truth: :func:`loop_model`, an independent eigen-analysis of the sampled
    loop). Against the previous default (unwhitened, 8 pivoted-QR references) over 20
    seeds: ``bench/bench_identification_mc.py --legacy-output-only``."""
    des = atr_design_zs008
    res = run_direct(atr_plant, des, 60000, 16, noise=NOISE)
    loop = loop_model(atr_plant, des, "linear", des.params.structural_damping, des.params.dt,
                      des.params.modes, des.filter)
    classes = predictions(atr_plant, des).closed_classes
    new = {c: m for c, m in paired_by_class(
        identify_output_only(res.us, des.params.dt).modes, loop).items() if c in classes}
    print(f"\nfound {len(new)} of {len(classes)}: {sorted(new)}")
    assert len(new) >= 10
    for c, m in new.items():
        p = loop.physical[c]
        assert abs(m.frequency_hz / p.frequency_hz - 1) < 0.01, c
        assert abs(m.damping_ratio - p.damping_ratio) < 3 * m.damping_ratio_std, (
            c, m.damping_ratio, m.damping_ratio_std, p.damping_ratio)
