"""Our hand-assembled design and loop matrices against python-control's own assembly.

python-control builds each piece from state-space objects: the filtered modal model as
``c2d(series(modal, filter))``, the delay-augmented LQR model as an ``interconnect`` with a
delay line, the sampled closed loop as ``feedback`` (d = 0) or ``interconnect`` of plant,
delay line, estimator and LQR gain (d = 1); ``dlqr``/``dlqe``/``dlyap`` give the gains and
the residual-mode covariance. Without slycot python-control's Riccati and Lyapunov solvers
are scipy's (ours), so the equations' residuals are checked too (solver-independent).
Complements ``test_control.py::test_riccati_solutions_match_python_control`` (dlqr/dlqe on
the paper's filter-free, delay-free design): here the blade's anti-aliasing filter is in the
model, with and without a loop delay, on the ATR at 1 kHz, fixed weights (no tuning: fast).
"""

from __future__ import annotations

from typing import Any

import control as ct
import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

from blade_model.control import (
    Design,
    DesignParameters,
    delay_augmented,
    design,
    lqr_weights,
    residual_sensor_covariance,
)
from blade_model.modal import modal_reduction
from blade_model.plant import Plant
from blade_model.sampled_loop import loop_system, plant_model

Q_MODES = (1.0e6,) * 13  # fixed modal weights: no tuning iterations
#: Bound on gains python-control recomputes: its dare is scipy's (ours) without slycot,
#: SLICOT's sg02ad with it (then a different solver on a DARE of condition ~1e6).
GAIN_TOL = 1e-7 if ct.slycot_check() else 1e-10


def _rel(ours: Any, ref: Any) -> float:
    a, b = np.asarray(ours), np.asarray(ref)
    return float(np.abs(a - b).max() / np.abs(b).max())


def _pole_gap(z1: NDArray[Any], z2: NDArray[Any]) -> float:
    """Largest |Δz| over the one-to-one pairing of two spectra."""
    rows, cols = linear_sum_assignment(np.abs(z1[:, None] - z2[None, :]))
    return float(np.abs(z1[rows] - z2[cols]).max())


def _names(prefix: str, n: int) -> list[str]:
    return [f"{prefix}[{i}]" for i in range(n)]


def _design(plant: Plant, delay: int) -> Design:
    return design(plant, DesignParameters.paper(sensor_filter=None, delay_steps=delay,
                                                modal_weights=Q_MODES,
                                                structural_damping=0.008))


@pytest.fixture(scope="module")
def des0(atr_plant: Plant) -> Design:
    """13 modes + the blade's 2nd-order anti-aliasing filter, no loop delay."""
    return _design(atr_plant, 0)


@pytest.fixture(scope="module")
def des1(atr_plant: Plant) -> Design:
    """The same with a loop delay of one period."""
    return _design(atr_plant, 1)


def test_design_model_is_c2d_of_the_series_filter(atr_plant: Plant, des1: Design) -> None:
    """Ad, Bd, Bwd, C of the design: ZOH of the 13-mode model with the filter in series."""
    assert des1.filter is not None
    p = des1.params
    model = atr_plant.modal_model(p.modes, structural_damping=p.structural_damping)
    n_s = model.system.C.shape[0]
    af, bf, cf = des1.filter.state_space(n_s)
    cont = ct.series(ct.ss(model.system.A, model.system.B, model.system.C, 0),
                     ct.ss(af, bf, cf, 0))
    dsys = ct.c2d(cont, p.dt, "zoh")
    na = atr_plant.layout.n_actuators
    assert des1.n_x == 2 * 13 + na + af.shape[0]
    assert _rel(des1.Ad, dsys.A) < 1e-13
    assert _rel(des1.Bd, dsys.B[:, :na]) < 1e-13
    assert _rel(des1.Bwd, dsys.B[:, na:]) < 1e-13
    np.testing.assert_array_equal(des1.C, dsys.C)


def test_delayed_lqr_gain_is_dlqr_of_the_interconnected_delay_line(des1: Design) -> None:
    """K on [x̂; u_{k-1}]: dlqr of the design model behind a one-period delay line, and the
    discrete Riccati equation holds for python-control's X."""
    p, na, nx = des1.params, des1.Bd.shape[1], des1.n_x
    model = ct.ss(des1.Ad, des1.Bd, np.eye(nx), 0, p.dt, inputs=_names("applied", na),
                  outputs=_names("x", nx), name="model")
    line = ct.ss(np.zeros((na, na)), np.eye(na), np.eye(na), 0, p.dt, inputs=_names("u", na),
                 outputs=_names("applied", na), name="delay")
    aug = ct.interconnect([model, line], inplist=_names("u", na), outlist=_names("x", nx))
    ad_l, bd_l = delay_augmented(des1.Ad, des1.Bd, 1)
    assert _rel(ad_l, aug.A) < 1e-15  # interconnect's products round the last bit
    np.testing.assert_array_equal(aug.B, bd_l)
    qm, r = lqr_weights(des1.q, p, nx + na, na)
    k_same, _, _ = ct.dlqr(ad_l, bd_l, qm, r)
    assert _rel(des1.K, k_same) < GAIN_TOL
    # the DARE amplifies interconnect's last-bit rounding of A (1e-16) to ~2e-10 in K
    k_ref, x, _ = ct.dlqr(aug.A, aug.B, qm, r)
    assert _rel(des1.K, k_ref) < max(GAIN_TOL, 1e-8)
    a, b = aug.A, aug.B
    residual = a.T @ x @ a - x - a.T @ x @ b @ k_ref + qm
    assert np.abs(residual).max() < 1e-9 * np.abs(x).max()


def test_kalman_with_filter_states_is_dlqe(des1: Design) -> None:
    """M (current estimator) vs dlqe's predictor gain L = Ad M, the posterior covariance
    P_post = (I − M C) P, the estimator poles eig(Ad − L C), the Riccati residual."""
    ad, c = des1.Ad, des1.C
    n = des1.n_x
    l_pred, pf, e = ct.dlqe(ad, np.eye(n), c, des1.Qn, des1.Rn)
    assert _rel(ad @ des1.M, l_pred) < GAIN_TOL
    p_post = (np.eye(n) - des1.M @ c) @ pf
    assert _rel(des1.P_post, 0.5 * (p_post + p_post.T)) < GAIN_TOL
    s_ref = np.log(np.asarray(e, dtype=complex)) / des1.params.dt
    assert _pole_gap(des1.estimator_poles, s_ref) < 1e-8 * np.abs(s_ref).max()
    s = c @ pf @ c.T + des1.Rn
    residual = ad @ pf @ ad.T - pf - ad @ pf @ c.T @ np.linalg.solve(s, c @ pf @ ad.T) + des1.Qn
    assert np.abs(residual).max() < 1e-9 * np.abs(pf).max()


def test_residual_noise_covariance_is_dlyap(atr_plant: Plant, des1: Design) -> None:
    """The measurement noise Rn = σ² I + diag(us covariance of the 59 truncated modes
    through the filter), that covariance from dlyap of c2d(series(residual modes, filter))."""
    p = des1.params
    assert des1.filter is not None
    na, first = atr_plant.layout.n_actuators, des1.controller_modes
    res = atr_plant.modes.subset(slice(first, None))
    rm = modal_reduction(atr_plant.linear, res, structural_damping=p.residual_damping)
    n2, n_s = 2 * len(res), rm.system.C.shape[0]
    af, bf, cf = des1.filter.state_space(n_s)
    cont = ct.series(ct.ss(rm.system.A[:n2, :n2], rm.system.B[:n2, na:], rm.system.C[:, :n2],
                           0), ct.ss(af, bf, cf, 0))
    dsys = ct.c2d(cont, p.dt, "zoh")
    q = p.disturbance_std**2 * dsys.B @ dsys.B.T
    x = ct.dlyap(dsys.A, q)
    assert np.abs(dsys.A @ x @ dsys.A.T - x + q).max() < 1e-10 * np.abs(x).max()
    cov = dsys.C @ x @ dsys.C.T
    ours = residual_sensor_covariance(atr_plant, p, first, des1.filter)
    assert _rel(ours, 0.5 * (cov + cov.T)) < 1e-12
    sigma = atr_plant.sensors.noise_std
    assert _rel(des1.Rn, sigma**2 * np.eye(n_s) + np.diag(np.diag(cov))) < 1e-12


def _check_loop(des: Design, ours_a: NDArray[np.float64], ref_a: NDArray[np.float64]) -> None:
    assert ours_a.shape == ref_a.shape
    assert _rel(ours_a, ref_a) < 1e-12
    z1, z2 = np.linalg.eigvals(ours_a), np.linalg.eigvals(ref_a)
    assert _pole_gap(z1, z2) < 1e-9
    growth = [float(np.log(z.astype(complex)).real.max()) / des.params.dt for z in (z1, z2)]
    assert growth[0] == pytest.approx(growth[1], abs=1e-8)
    assert growth[0] == pytest.approx(des.stability["linear"].growth_rate, abs=1e-8)


def test_closed_loop_without_delay_is_feedback(atr_plant: Plant, des0: Design) -> None:
    """No delay: the full sampled plant (72 modes + filter) with the controller us -> u̇a
    (state x⁻) in positive feedback; same state order [plant; x⁻], so A, G_c, G_w compare
    entry by entry."""
    p = des0.params
    pm = plant_model(atr_plant, "linear", p.structural_damping, p.modes, des0.filter)
    cl = loop_system(des0, pm, p.dt)
    nw, ns = pm.B.shape[1] - pm.n_act, pm.C.shape[0]
    plant_d = ct.c2d(ct.ss(pm.A, pm.B, pm.C, 0), p.dt, "zoh")
    kx, m = des0.K, des0.M
    f = np.eye(des0.n_x) - m @ des0.C
    ak = des0.Ad - des0.Bd @ kx
    ctrl = ct.ss(ak @ f, ak @ m, np.vstack([-kx @ f, np.zeros((nw, des0.n_x))]),
                 np.vstack([-kx @ m, np.zeros((nw, ns))]), p.dt)
    loop = ct.feedback(plant_d, ctrl, sign=1)
    assert cl.A.shape[0] == pm.n_states + des0.n_x == 144 + 24 + 48 + 26 + 24 + 48
    _check_loop(des0, cl.A, loop.A)
    assert _rel(np.hstack([cl.G_c, cl.G_w]), loop.B) < 1e-12


def test_closed_loop_with_delay_is_interconnect(atr_plant: Plant, des1: Design) -> None:
    """One period of delay: plant, estimator (us, applied u̇a -> x̂), delay line (commanded -> applied
    u̇a, its state u_{k-1} also an output) and LQR gain ([x̂; u_{k-1}] -> commanded u̇a),
    connected by signal name in the order of our state [plant; x⁻; u_{k-1}]."""
    p = des1.params
    pm = plant_model(atr_plant, "linear", p.structural_damping, p.modes, des1.filter)
    cl = loop_system(des1, pm, p.dt)
    na, nw, ns, nx = pm.n_act, pm.B.shape[1] - pm.n_act, pm.C.shape[0], des1.n_x
    pd = ct.c2d(ct.ss(pm.A, pm.B, pm.C, 0), p.dt, "zoh")
    sim = ct.ss(pd.A, pd.B, pd.C, pd.D, p.dt, inputs=_names("applied", na) + _names("w", nw),
                outputs=_names("us", ns), name="plant")
    m, f = des1.M, np.eye(nx) - des1.M @ des1.C
    est = ct.ss(des1.Ad @ f, np.hstack([des1.Ad @ m, des1.Bd]), f,
                np.hstack([m, np.zeros((nx, na))]), p.dt,
                inputs=_names("us", ns) + _names("applied", na), outputs=_names("xh", nx),
                name="estimator")
    line = ct.ss(np.zeros((na, na)), np.eye(na), np.vstack([np.eye(na), np.eye(na)]), 0, p.dt,
                 inputs=_names("cmd", na), outputs=_names("applied", na) + _names("b", na),
                 name="delay")
    gain = ct.ss(np.zeros((0, 0)), np.zeros((0, nx + na)), np.zeros((na, 0)), -des1.K, p.dt,
                 inputs=_names("xh", nx) + _names("b", na), outputs=_names("cmd", na),
                 name="lqr")
    loop = ct.interconnect([sim, est, line, gain], inplist=_names("w", nw),
                           outlist=_names("us", ns))
    assert cl.A.shape[0] == pm.n_states + nx + na
    _check_loop(des1, cl.A, loop.A)
    assert _rel(cl.G_w, loop.B) < 1e-12
