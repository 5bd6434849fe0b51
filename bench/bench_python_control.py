"""Our scipy calls and hand assembly vs python-control, side by side, on the ATR default design.

The default design (``blade design`` with no options: every mode in the controller model,
the blade's 2nd-order 200 Hz anti-aliasing filter, ζs = 0, 1 kHz) is built once (~8 s);
then each step the runtime does is timed against the python-control call that would do
the same job, and the results are compared:

(a) ZOH of the full plant: :func:`blade_model.discrete.zoh` vs ``control.c2d(sys, dt)``;
(a') the sensor filter in series: :func:`blade_model.sensorchain.with_filter` vs
     ``control.series``;
(b) the LQR gain: ``control._lqr`` (scipy DARE) vs ``control.dlqr``, and the paper's
     continuous comparison gain ``continuous_lqr`` vs ``control.lqr``;
(c) the current-estimator Kalman gain M (scipy DARE on the dual) vs ``control.dlqe``
     (predictor gain L = Ad M);
(d) the sampled closed loop: :func:`blade_model.sampled_loop.loop_system` (ZOH + hand
     assembly) vs ``c2d`` + ``control.feedback`` (plant and controller ``ss`` objects) and
     ``c2d`` + ``control.interconnect`` (plant, estimator and gain ``ss`` objects);
(e) the stationary residual-mode covariance of the noise model (scipy discrete Lyapunov)
     vs ``control.dlyap`` (the default design's 13-mode first attempt: 59 residual modes +
     filter).

Times are medians of ``--reps`` runs, one BLAS thread (as ``blade`` uses); differences
are ``max|ours − theirs| / max|theirs|``; closed-loop eigenvalues are paired one to one
(assignment on |Δz|) before comparing. Without slycot python-control's ``dare``/``dlyap``
call the same scipy routines (printed below), so (b), (c), (e) compare the wrappers, not the
solvers; (d) compares two independent assemblies.

    python bench/bench_python_control.py [--reps 5]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

from blade_model.blade import load_blade
from blade_model.control import (
    _lqr,
    continuous_lqr,
    delay_augmented,
    design,
    lqr_weights,
    residual_sensor_covariance,
)
from blade_model.discrete import zoh
from blade_model.modal import modal_reduction
from blade_model.plant import build_plant
from blade_model.sampled_loop import loop_system, plant_model
from blade_model.sensorchain import with_filter

FloatArray = NDArray[np.float64]


def median_time(fn: Callable[[], Any], reps: int) -> tuple[float, Any]:
    """Median wall time (s) of ``reps`` calls and the last result."""
    times = []
    out = None
    for _ in range(reps):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def rel(ours: Any, ref: Any) -> float:
    """Relative difference max|ours − ref| / max|ref|."""
    a, b = np.asarray(ours), np.asarray(ref)
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


def eig_match(z1: NDArray[np.complex128], z2: NDArray[np.complex128]) -> float:
    """The largest |Δz| over the one-to-one pairing of two spectra (discrete poles, |z| ≤ ~1)."""
    rows, cols = linear_sum_assignment(np.abs(z1[:, None] - z2[None, :]))
    return float(np.abs(z1[rows] - z2[cols]).max())


def row(label: str, ours: float, theirs: float, diff: str) -> None:
    print(f"  {label:<34} {ours * 1e3:9.2f} ms {theirs * 1e3:9.2f} ms "
          f"{theirs / ours:7.2f}x   {diff}")


def import_time(reps: int) -> float:
    """Median extra start-up time of ``import control`` over numpy + scipy.linalg (s)."""
    code = ("import time, numpy, scipy.linalg, scipy.signal; t = time.perf_counter(); "
            "import control; print(time.perf_counter() - t)")
    runs = [float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                 check=True).stdout) for _ in range(reps)]
    return statistics.median(runs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=5, help="timed repetitions (median)")
    args = ap.parse_args()
    reps = args.reps

    import control as ct

    t0 = time.perf_counter()
    plant = build_plant(load_blade("atr"))
    des = design(plant)
    t_build = time.perf_counter() - t0
    p = des.params
    dt = p.dt
    na = plant.layout.n_actuators
    filt = des.filter
    pm = plant_model(plant, "linear", p.structural_damping, p.modes, filt)
    ns = pm.C.shape[0]
    slycot = ct.slycot_check()
    print(f"python-control {ct.__version__}, slycot {'present' if slycot else 'absent'} "
          f"(dare/dlyap backend: {'SLICOT' if slycot else 'scipy.linalg, the same as ours'})")
    print(f"ATR default design built in {t_build:.1f} s: {des.why}; filter {filt}; "
          f"{p.rate_hz:g} Hz, zeta_s = {p.structural_damping:g}, delay {p.delay_steps}")
    print(f"  controller model: {des.n_x} states, {na} inputs (u_dot_a) + "
          f"{des.Bwd.shape[1]} disturbance inputs, {des.C.shape[0]} outputs")
    print(f"  full plant model: {pm.n_states} states ({pm.n_modal} modal + {na} ua + "
          f"{pm.n_states - pm.n_modal - na} filter), {pm.B.shape[1]} inputs "
          f"({na} u_dot_a + {pm.B.shape[1] - na} w), {ns} outputs")
    print(f"  sampled closed loop: {pm.n_states + des.n_x} states")
    print(f"medians of {reps} runs, 1 BLAS thread; diff = max|ours - python-control| / "
          "max|python-control|")
    print(f"  {'step':<34} {'ours':>12} {'python-control':>15} {'ratio':>7}   agreement")

    # (a) ZOH of the full plant (both: expm of the augmented matrix)
    t_ours, (ad, bd) = median_time(lambda: zoh(pm.A, pm.B, dt), reps)
    t_ct, dsys = median_time(lambda: ct.c2d(ct.ss(pm.A, pm.B, pm.C, 0), dt, "zoh"), reps)
    row("(a) ZOH plant (216+96 expm)", t_ours, t_ct,
        f"Ad {rel(ad, dsys.A):.1e}, Bd {rel(bd, dsys.B):.1e}")

    # (a') the anti-aliasing filter in series with the modal model
    if filt is not None:
        mm = plant.modal_model(None, structural_damping=p.structural_damping)
        af, bf, cf = filt.state_space(ns)
        t_ours, (fa, fb, fc) = median_time(
            lambda: with_filter(mm.system.A, mm.system.B, mm.system.C, filt), reps)
        t_ct, ser = median_time(lambda: ct.series(
            ct.ss(mm.system.A, mm.system.B, mm.system.C, 0), ct.ss(af, bf, cf, 0)), reps)
        row("(a') sensor filter in series", t_ours, t_ct,
            f"A {rel(fa, ser.A):.1e}, B {rel(fb, ser.B):.1e}, C {rel(fc, ser.C):.1e}")

    # (b) LQR gain on the design model (the tuned weights)
    ad_l, bd_l = delay_augmented(des.Ad, des.Bd, p.delay_steps)
    qm, r = lqr_weights(des.q, p, ad_l.shape[0], na)
    t_ours, k_ours = median_time(lambda: _lqr(ad_l, bd_l, des.q, p, na), reps)
    t_ct, (k_ct, _, _) = median_time(lambda: ct.dlqr(ad_l, bd_l, qm, r), reps)
    row(f"(b) LQR gain, dlqr ({ad_l.shape[0]} states)", t_ours, t_ct,
        f"K {rel(k_ours, k_ct):.1e} (vs design.K {rel(des.K, k_ct):.1e})")
    red = plant.modal_model(p.modes, structural_damping=p.structural_damping)
    qc, rc = lqr_weights(des.q[: p.modes], p, red.system.A.shape[0], na)
    bc = red.system.B[:, :na]
    t_ours, kc_ours = median_time(
        lambda: continuous_lqr(red.system.A, bc, des.q[: p.modes], p), reps)
    t_ct, (kc_ct, _, _) = median_time(lambda: ct.lqr(red.system.A, bc, qc, rc), reps)
    row(f"(b') continuous LQR, lqr ({red.system.A.shape[0]} st.)", t_ours, t_ct,
        f"K {rel(kc_ours, kc_ct):.1e}")

    # (c) Kalman gain: our current-estimator M; python-control's predictor L = Ad M
    a_k, c_k = des.Ad, des.C

    def kalman_ours() -> FloatArray:
        pf = sla.solve_discrete_are(a_k.T, c_k.T, des.Qn, des.Rn)
        out: FloatArray = np.linalg.solve(c_k @ pf @ c_k.T + des.Rn, c_k @ pf).T
        return out

    eye = np.eye(des.n_x)
    t_ours, m_ours = median_time(kalman_ours, reps)
    t_ct, (l_ct, _, _) = median_time(lambda: ct.dlqe(a_k, eye, c_k, des.Qn, des.Rn), reps)
    row(f"(c) Kalman gain, dlqe ({des.n_x} states)", t_ours, t_ct,
        f"Ad M vs L {rel(a_k @ m_ours, l_ct):.1e} (M vs design.M {rel(m_ours, des.M):.1e})")

    # (d) the sampled closed loop on the full plant
    kx, m = des.K[:, : des.n_x], des.M
    f = np.eye(des.n_x) - m @ des.C
    ak = des.Ad - des.Bd @ kx

    nw = pm.B.shape[1] - na
    pad = np.zeros((nw, des.n_x))

    def loop_feedback() -> Any:  # inputs [u̇a (command noise); w], as closed_loop's G_c, G_w
        plant_d = ct.c2d(ct.ss(pm.A, pm.B, pm.C, 0), dt, "zoh")
        ctrl = ct.ss(ak @ f, ak @ m, np.vstack([-kx @ f, pad]),  # us -> [u̇a; 0]: x⁻ state
                     np.vstack([-kx @ m, np.zeros((nw, ns))]), dt)
        return ct.feedback(plant_d, ctrl, sign=1)

    def loop_interconnect() -> Any:
        ps = ct.c2d(ct.ss(pm.A, pm.B, pm.C, 0), dt, "zoh")
        ps = ct.ss(ps.A, ps.B, ps.C, ps.D, dt, inputs=[f"u[{i}]" for i in range(na)]
                   + [f"w[{i}]" for i in range(nw)],
                   outputs=[f"us[{i}]" for i in range(ns)], name="plant")
        est = ct.ss(des.Ad @ f, np.hstack([des.Ad @ m, des.Bd]), f,
                    np.hstack([m, np.zeros((des.n_x, na))]), dt,
                    inputs=[f"us[{i}]" for i in range(ns)] + [f"u[{i}]" for i in range(na)],
                    outputs=[f"xh[{i}]" for i in range(des.n_x)], name="estimator")
        lqr = ct.ss(np.zeros((0, 0)), np.zeros((0, des.n_x)), np.zeros((na, 0)), -kx, dt,
                    inputs=[f"xh[{i}]" for i in range(des.n_x)],
                    outputs=[f"u[{i}]" for i in range(na)], name="lqr")
        return ct.interconnect([ps, est, lqr], inplist=[f"w[{i}]" for i in range(nw)],
                               outlist=[f"us[{i}]" for i in range(ns)])

    t_ours, cl = median_time(lambda: loop_system(des, pm, dt), reps)
    t_fb, fb = median_time(loop_feedback, reps)
    t_ic, ic = median_time(loop_interconnect, reps)
    z_ours = np.linalg.eigvals(cl.A)
    z_fb = np.linalg.eigvals(fb.A)
    z_ic = np.linalg.eigvals(ic.A)
    growth = [float(np.max(np.log(z.astype(complex)).real) / dt) for z in (z_ours, z_fb, z_ic)]
    scale = float(np.abs(z_ours).max())
    row("(d) closed loop: c2d + feedback", t_ours, t_fb,
        f"A_cl {rel(cl.A, fb.A):.1e}, G_c|G_w {rel(np.hstack([cl.G_c, cl.G_w]), fb.B):.1e}, "
        f"poles {eig_match(z_ours, z_fb) / scale:.1e}")
    row("(d) closed loop: c2d + interconnect", t_ours, t_ic,
        f"A_cl {rel(cl.A, ic.A):.1e}, G_w {rel(cl.G_w, ic.B):.1e}, "
        f"poles {eig_match(z_ours, z_ic) / scale:.1e}")
    print(f"      worst growth rate (1/s): ours {growth[0]:+.6e}, feedback {growth[1]:+.6e}, "
          f"interconnect {growth[2]:+.6e}; stored in the design "
          f"{des.stability['linear'].growth_rate:+.6e}")

    # (e) the residual-mode covariance (Lyapunov) of the default design's 13-mode attempt
    res = plant.modes.subset(slice(p.modes, None))
    rm = modal_reduction(plant.linear, res, structural_damping=p.residual_damping)
    n2 = 2 * len(res)
    a_r, bw_r, c_r = with_filter(rm.system.A[:n2, :n2], rm.system.B[:n2, na:],
                                 rm.system.C[:, :n2], filt)
    ad_r, bwd_r = zoh(a_r, bw_r, dt)
    q_r = p.disturbance_std**2 * bwd_r @ bwd_r.T
    t_ours, x_ours = median_time(lambda: sla.solve_discrete_lyapunov(ad_r, q_r), reps)
    t_ct, x_ct = median_time(lambda: ct.dlyap(ad_r, q_r), reps)
    cov = residual_sensor_covariance(plant, p, p.modes, filt)
    cxc = c_r @ x_ct @ c_r.T
    row(f"(e) dlyap ({ad_r.shape[0]} residual states)", t_ours, t_ct,
        f"X {rel(x_ours, x_ct):.1e} (sym. C X C' vs runtime "
        f"{rel(0.5 * (cxc + cxc.T), cov):.1e})")

    t_imp = import_time(min(reps, 5))
    print(f"  import control (after numpy, scipy): {t_imp * 1e3:.0f} ms")


if __name__ == "__main__":
    main()
