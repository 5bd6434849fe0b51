"""Control design (paper Section 4): controllability, LQR, Kalman filter, spillover.

Everything is designed on the real modal form (Eq. 20) of the actuated blade, truncated to
the first n modes plus the 24 ua states, pole-corrected (Section 3.2) and with an optional
structural damping ζs. The state is ``x = [z; ua]`` (z in √J, ua in V), the control input the
voltage rate ``u̇a`` (V/s), the measurement the sensor voltages ``us`` (V).

Discrete design at the loop rate (default 1 kHz), exact ZOH discretization:

    x_{k+1} = Ad x_k + Bd u̇a_k + Bwd w_k,      us_k = C x_k + v_k
    predict   x⁻_k = Ad x_{k-1|k-1} + Bd u̇a_{k-1}
    update    x_{k|k} = x⁻_k + M (us_k − C x⁻_k)            (current-estimator Kalman)
    control   u̇a_k = −K x_{k|k}                              (LQR)

Noise model of the Kalman filter (standard deviations per sample, stated once):
- disturbance w: ``disturbance_std`` N (N m) on every element force/moment component;
- command noise on the applied rate: ``command_noise_std`` V/s per channel;
- measurement: the sensors' electronic noise (blade file ``sensors.noise_std``) **plus** the
  sensor output of the truncated modes under the same disturbance (their covariance from the
  full model with ``residual_damping``). The latter is what a reduced-order filter really
  sees as "noise"; leaving it out gives a high-bandwidth filter whose observation spillover
  destabilizes the residual modes.

LQR weights: ``q_i`` on each kept mode's two modal coordinates, ``ua_weight`` on ua,
``uadot_weight`` on u̇a; the ``q_i`` are tuned (a few Riccati solves) so that each kept mode
reaches ``target_damping`` in closed loop.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from typing import Any

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

from .discrete import zoh
from .modal import ModalModel, Modes
from .plant import Plant

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]

RESIDUAL_DAMPING = 0.008  # damping assumed for the truncated modes in the noise model


@dataclasses.dataclass(frozen=True)
class DesignParameters:
    """Everything that defines a controller design besides the blade (hashed)."""

    modes: int = 13
    rate_hz: float = 1000.0
    omega: tuple[float, float, float] | None = None  # None: the blade file's motion
    structural_damping: float = 0.0
    target_damping: float = 0.05
    ua_weight: float = 1.0e-6  # 1/V²
    uadot_weight: float = 1.0e-7  # 1/(V/s)²
    disturbance_std: float = 1.0  # N, N m per element component and sample
    command_noise_std: float = 100.0  # V/s per channel and sample
    sensor_noise_std: float | None = None  # V; None: the blade file's sensors.noise_std
    residual_damping: float = RESIDUAL_DAMPING
    modal_weights: tuple[float, ...] | None = None  # q_i; None: tuned to target_damping
    tuning_iterations: int = 80
    max_modal_weight: float = 1.0e9  # cap of q_i while tuning (weakly controllable modes)
    delay_steps: int = 0

    @property
    def dt(self) -> float:
        """Sample time of the loop (s)."""
        return 1.0 / self.rate_hz

    def as_dict(self) -> dict[str, Any]:
        """The parameters as a plain dict (what :func:`digest` hashes)."""
        return dataclasses.asdict(self)

    def validate(self) -> None:
        """Raise ValueError naming the first invalid parameter."""
        checks = [
            ("modes", self.modes >= 1), ("rate_hz", self.rate_hz > 0),
            ("structural_damping", 0 <= self.structural_damping < 1),
            ("target_damping", 0 < self.target_damping < 1),
            ("ua_weight", self.ua_weight > 0), ("uadot_weight", self.uadot_weight > 0),
            ("disturbance_std", self.disturbance_std > 0),
            ("command_noise_std", self.command_noise_std >= 0),
            ("residual_damping", 0 < self.residual_damping < 1),
            ("tuning_iterations", self.tuning_iterations >= 0),
            ("delay_steps", self.delay_steps >= 0),
            ("modal_weights", self.modal_weights is None or (
                len(self.modal_weights) == self.modes and min(self.modal_weights) > 0)),
        ]
        for name, ok in checks:
            if not ok:
                msg = f"design parameter {name}={getattr(self, name)!r} is out of range"
                raise ValueError(msg)


def continuous_poles(z: ComplexArray, dt: float) -> ComplexArray:
    """Continuous poles s = ln(z)/dt of the discrete poles z."""
    out: ComplexArray = np.log(z.astype(complex)) / dt
    return out


def modal_damping(a: FloatArray, reference: FloatArray, dt: float | None = None
                  ) -> tuple[FloatArray, FloatArray]:
    """Frequency (rad/s) and damping ratio of each of the first ``n_modes`` modal blocks.

    ``a`` is a (closed-loop) matrix in modal coordinates (first 2 n states modal) and
    ``reference`` the n open-loop natural frequencies (rad/s). Modes and oscillatory
    eigenvalues are paired one to one (an assignment problem, so that close modes such as bf1
    and bc1 of the ATR never share an eigenvalue), maximizing the participation of the
    mode's block in the eigenvector among eigenvalues within 25 % of the mode's open-loop
    frequency. ``dt`` marks ``a`` as discrete.
    """
    n_modes = reference.shape[0]
    lam, vec = np.linalg.eig(a)
    s = lam if dt is None else continuous_poles(lam, dt)
    osc = np.flatnonzero(s.imag > 1e-9)
    part = np.abs(vec[: 2 * n_modes][:, osc]) ** 2
    part = part[0::2] + part[1::2]  # (n_modes, n_osc) participation of each block
    part = part / np.maximum(part.sum(axis=0, keepdims=True), 1e-300)
    near = np.abs(np.abs(s[osc])[None, :] / reference[:, None] - 1.0) < 0.25
    part = np.where(near, part, part * 1e-6)
    rows, cols = linear_sum_assignment(-part)  # one eigenvalue per mode, most participating
    freq = np.full(n_modes, np.nan)
    zeta = np.full(n_modes, np.nan)
    sj = s[osc[cols]]
    freq[rows] = np.abs(sj)
    zeta[rows] = -sj.real / np.abs(sj)
    return freq, zeta


@dataclasses.dataclass(frozen=True)
class Controllability:
    """Modal controllability by the actuators (PBH test, Section 4.1).

    Attributes:
        classes: mode labels.
        measure: (m,) ‖ψᴴ(B_ua + λ B_u̇a)‖ V_max / |λ|: the modal amplitude (√J) that all
            actuators at full voltage reach quasi-statically; 0 ⇔ uncontrollable (PBH).
        per_station: (m, stations) the same norm over each station's 4 AFCs.
        controllable: (m,) PBH verdict (measure above 1e-9 of the largest).
    """

    classes: tuple[str, ...]
    frequency_hz: FloatArray
    measure: FloatArray
    per_station: FloatArray
    controllable: NDArray[np.bool_]


def controllability(plant: Plant, n_modes: int | None = None) -> Controllability:
    """PBH controllability of each mode of the augmented system [X̂; ua] by u̇a.

    For mode λ with left eigenvector ψ of the X̂ block, the augmented left eigenvector is
    ``[ψ; (B_uaᴴψ)/λ̄]``, so the PBH row is ``ψᴴ(B_u̇a + B_ua/λ)``; scaled by V_max it is the
    measure above.
    """
    modes = plant.modes if n_modes is None else plant.modes.subset(slice(0, n_modes))
    if modes.left is None:
        msg = "controllability needs left eigenvectors"
        raise ValueError(msg)
    b_ua, b_uad, _ = plant.linear.input_matrices()
    lam = modes.eigenvalues
    psi_h = np.conj(modes.left).T
    rows = (psi_h @ b_ua + lam[:, None] * (psi_h @ b_uad)) / np.abs(lam)[:, None]
    rows = rows * plant.layout.max_voltage  # (m, n_act)
    measure = np.linalg.norm(rows, axis=1)
    st = plant.layout.stations
    per_station = np.linalg.norm(rows.reshape(len(modes), st, 4), axis=2)
    ok = measure > 1e-9 * max(float(measure.max()), 1e-300)
    return Controllability(modes.classes, modes.frequency_hz, measure, per_station, ok)


@dataclasses.dataclass(frozen=True)
class Design:
    """A discrete LQR + Kalman design on the reduced modal model.

    Attributes:
        params: the design parameters; blade_digest / digest: hashes (see :func:`digest`).
        model: the continuous reduced model (Eq. 20 + ua states).
        Ad, Bd, Bwd, C: discrete reduced model (inputs u̇a, w; output us).
        K: (n_act, n_x + d n_act) LQR gain on ``[x̂; u_{k-1}; …; u_{k-d}]`` (d = delay_steps;
            d = 0: on x̂ only); M: (n_x, n_s) current-estimator Kalman gain.
        q: (n_modes,) tuned modal weights; Qn, Rn: Kalman process/measurement covariances.
        closed_loop_freq, closed_loop_damping: per kept mode from eig(Ad − Bd K).
        estimator_poles: eig((I − M C) Ad) as continuous poles.
        continuous_K, continuous_damping: the continuous LQR with the same weights (the
            paper's design is continuous), for comparison.
    """

    params: DesignParameters
    blade_digest: str
    digest: str
    model: ModalModel
    Ad: FloatArray
    Bd: FloatArray
    Bwd: FloatArray
    C: FloatArray
    K: FloatArray
    M: FloatArray
    q: FloatArray
    Qn: FloatArray
    Rn: FloatArray
    closed_loop_freq: FloatArray
    closed_loop_damping: FloatArray
    estimator_poles: ComplexArray
    continuous_K: FloatArray  # noqa: N815 - K as in the paper
    continuous_damping: FloatArray
    P_post: FloatArray  # posterior error covariance P_{k|k} of the filter

    @property
    def kept(self) -> Modes:
        """The kept modes of the reduced model."""
        return self.model.modes

    @property
    def n_x(self) -> int:
        """Number of states x of the design model (2 per kept mode + the ua states)."""
        return int(self.Ad.shape[0])


def digest(blade_digest: str, params: DesignParameters) -> str:
    """SHA-256 of the blade content and the design parameters (what defines a design)."""
    text = json.dumps({"blade": blade_digest, "params": params.as_dict()}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def delay_augmented(ad: FloatArray, bd: FloatArray, d: int) -> tuple[FloatArray, FloatArray]:
    """The design model with a loop delay of d periods: the command computed at step k is
    applied over [k+d, k+d+1). State ``[x; u_{k-1}; …; u_{k-d}]`` (the commands still in
    flight, known to the controller); d = 0 returns the model unchanged."""
    if d == 0:
        return ad, bd
    n, m = bd.shape
    a = np.zeros((n + d * m, n + d * m))
    a[:n, :n] = ad
    a[:n, n + (d - 1) * m:] = bd  # x_{k+1} = Ad x_k + Bd u_{k-d}
    for i in range(1, d):  # shift register
        a[n + i * m:n + (i + 1) * m, n + (i - 1) * m:n + i * m] = np.eye(m)
    b = np.zeros((n + d * m, m))
    b[n:n + m] = np.eye(m)
    return a, b


def lqr_weights(q_modes: FloatArray, p: DesignParameters, n_x: int,
                n_act: int) -> tuple[FloatArray, FloatArray]:
    """LQR state weight (q_i on both coordinates of mode i, ``ua_weight`` on ua, nothing on
    delayed commands) and input weight (``uadot_weight`` on u̇a)."""
    qm = np.zeros((n_x, n_x))
    idx = np.arange(2 * q_modes.shape[0])
    qm[idx, idx] = np.repeat(q_modes, 2)
    end = idx.size + n_act
    qm[idx.size:end, idx.size:end] = p.ua_weight * np.eye(n_act)
    return qm, p.uadot_weight * np.eye(n_act)


def _lqr(ad: FloatArray, bd: FloatArray, q_modes: FloatArray, p: DesignParameters,
         n_act: int) -> FloatArray:
    qm, r = lqr_weights(q_modes, p, ad.shape[0], n_act)
    x = sla.solve_discrete_are(ad, bd, qm, r)
    gain: FloatArray = np.linalg.solve(r + bd.T @ x @ bd, bd.T @ x @ ad)
    return gain


def residual_sensor_covariance(plant: Plant, p: DesignParameters) -> FloatArray:
    """Covariance of us produced by the truncated modes under the design disturbance."""
    if p.modes >= len(plant.modes):
        return np.zeros((plant.linear.SM.shape[0],) * 2)
    res = plant.modes.subset(slice(p.modes, None))
    from .modal import modal_reduction

    rm = modal_reduction(plant.linear, res, structural_damping=p.residual_damping)
    n2, na = 2 * len(res), plant.layout.n_actuators
    a = rm.system.A[:n2, :n2]
    bw = rm.system.B[:n2, na:]
    ad, bwd = zoh(a, bw, p.dt)
    x = sla.solve_discrete_lyapunov(ad, p.disturbance_std**2 * bwd @ bwd.T)
    c = rm.system.C[:, :n2]
    out: FloatArray = c @ x @ c.T
    return 0.5 * (out + out.T)


def tune_modal_weights(ad: FloatArray, bd: FloatArray, reference: FloatArray,
                       p: DesignParameters, n_act: int
                       ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Scale each mode's LQR weight until it reaches ``target_damping``.

    Multiplicative updates ``q_i ← q_i · (ζ_target / ζ_i)`` (clipped to [0.5, 3] per step,
    q_i ≤ ``max_modal_weight``); keeps the best iterate (smallest worst relative error among
    modes that have not hit the cap — a mode at the cap is as damped as the actuators allow).

    Returns:
        q, K, closed-loop frequencies (rad/s) and damping ratios of the best iterate.
    """
    q = np.ones(reference.shape[0])
    best: tuple[float, FloatArray, FloatArray, FloatArray, FloatArray] | None = None
    for _ in range(max(p.tuning_iterations, 1)):
        gain = _lqr(ad, bd, q, p, n_act)
        freq, zeta = modal_damping(ad - bd @ gain, reference, p.dt)
        err = np.where(q >= p.max_modal_weight, 0.0, np.abs(zeta / p.target_damping - 1))
        score = float(err.max())
        if best is None or score < best[0]:
            best = (score, q.copy(), gain, freq, zeta)
        if score < 1e-3:
            break
        step = np.clip(p.target_damping / np.clip(zeta, 1e-6, 0.3), 0.5, 3.0)
        q = np.minimum(q * step, p.max_modal_weight)
    assert best is not None
    return best[1], best[2], best[3], best[4]


def design(plant: Plant, params: DesignParameters | None = None) -> Design:
    """Discrete LQR + Kalman design on the first ``params.modes`` modes of ``plant``."""
    p = DesignParameters() if params is None else params
    p.validate()
    n_act = plant.layout.n_actuators
    model = plant.modal_model(p.modes, structural_damping=p.structural_damping)
    a, b, c = model.system.A, model.system.B, model.system.C
    ad, bd = zoh(a, b[:, :n_act], p.dt)
    _, bwd = zoh(a, b[:, n_act:], p.dt)
    ref = model.modes.frequency_rad_s
    ad_l, bd_l = delay_augmented(ad, bd, p.delay_steps)
    if p.modal_weights is not None:
        q = np.asarray(p.modal_weights, dtype=float)
        gain = _lqr(ad_l, bd_l, q, p, n_act)
        freq, zeta = modal_damping(ad_l - bd_l @ gain, ref, p.dt)
    else:
        q, gain, freq, zeta = tune_modal_weights(ad_l, bd_l, ref, p, n_act)
    sigma_s = plant.sensors.noise_std if p.sensor_noise_std is None else p.sensor_noise_std
    qn = p.disturbance_std**2 * bwd @ bwd.T + p.command_noise_std**2 * bd @ bd.T
    rn = sigma_s**2 * np.eye(c.shape[0]) + np.diag(np.diag(residual_sensor_covariance(plant, p)))
    pf = sla.solve_discrete_are(ad.T, c.T, qn, rn)
    kal: FloatArray = np.linalg.solve(c @ pf @ c.T + rn, c @ pf).T
    est = continuous_poles(np.linalg.eigvals((np.eye(ad.shape[0]) - kal @ c) @ ad).astype(complex),
                           p.dt)
    kc = continuous_lqr(a, b[:, :n_act], q, p)  # without delay (the paper's design)
    _, zeta_c = modal_damping(a - b[:, :n_act] @ kc, ref)
    bdig = plant.blade.digest()
    p_post = (np.eye(ad.shape[0]) - kal @ c) @ pf
    return Design(p, bdig, digest(bdig, p), model, ad, bd, bwd, c, gain, kal, q, qn, rn,
                  freq, zeta, est, kc, zeta_c, 0.5 * (p_post + p_post.T))


def continuous_lqr(a: FloatArray, b: FloatArray, q_modes: FloatArray,
                   p: DesignParameters) -> FloatArray:
    """Continuous LQR gain with the same weights as the discrete design."""
    qm, r = lqr_weights(q_modes, p, a.shape[0], b.shape[1])
    x = sla.solve_continuous_are(a, b, qm, r)
    gain: FloatArray = np.linalg.solve(r, b.T @ x)
    return gain


@dataclasses.dataclass(frozen=True)
class Spillover:
    """The discrete compensator closed around the full-order plant."""

    structural_damping: float
    worst_damping_ratio: float
    worst_frequency_hz: float
    max_abs_pole: float  # spectral radius of the discrete closed loop (< 1: stable)
    n_states: int

    @property
    def stable(self) -> bool:
        """Whether the discrete closed loop is stable (spectral radius < 1)."""
        return self.max_abs_pole < 1.0


def closed_loop_matrix(des: Design, ap: FloatArray, bp: FloatArray,
                       cp: FloatArray) -> FloatArray:
    """Discrete closed loop of a plant (ap, bp, cp; input u̇a, output us) with the design's
    current-estimator Kalman filter and LQR, including its loop delay d.

    State ``[plant; prior estimate x⁻; u_{k-1}; …; u_{k-d}]``; the plant and the estimator's
    prediction both use the applied command u_{k-d}.
    """
    d, na, nx = des.params.delay_steps, bp.shape[1], des.n_x
    k_x, k_b = des.K[:, :nx], des.K[:, nx:]
    m, c = des.M, des.C
    f = np.eye(nx) - m @ c
    npl = ap.shape[0]
    n = npl + nx + d * na
    acl = np.zeros((n, n))
    # u_k = -k_x x_{k|k} - k_b b_k with x_{k|k} = f x⁻ + m cp s
    u_s, u_x, u_b = -k_x @ m @ cp, -k_x @ f, -k_b
    if d == 0:
        acl[:npl, :npl] = ap + bp @ u_s
        acl[:npl, npl:] = bp @ u_x
        ak = des.Ad - des.Bd @ k_x
        acl[npl:, :npl] = ak @ m @ cp
        acl[npl:, npl:] = ak @ f
        return acl
    bsl = slice(npl + nx, n)
    last = slice(n - na, n)  # u_{k-d}
    acl[:npl, :npl] = ap
    acl[:npl, last] = bp
    acl[npl:npl + nx, :npl] = des.Ad @ m @ cp
    acl[npl:npl + nx, npl:npl + nx] = des.Ad @ f
    acl[npl:npl + nx, last] = des.Bd
    first = slice(npl + nx, npl + nx + na)  # new u_{k} enters the register
    acl[first, :npl] = u_s
    acl[first, npl:npl + nx] = u_x
    acl[first, bsl] = u_b
    for i in range(1, d):
        acl[npl + nx + i * na:npl + nx + (i + 1) * na,
            npl + nx + (i - 1) * na:npl + nx + i * na] = np.eye(na)
    return acl


def spillover(des: Design, plant: Plant, structural_damping: float | None = None) -> Spillover:
    """Close the design's LQR + Kalman around the full plant (all 12 N X̂ states + ua).

    The full plant is the real modal form with every mode, pole-corrected, with
    ``structural_damping`` (default: the design's ζs), discretized exactly at the loop rate.
    """
    zs = des.params.structural_damping if structural_damping is None else structural_damping
    full = plant.modal_model(None, structural_damping=zs)
    n_act = plant.layout.n_actuators
    ap, bp = zoh(full.system.A, full.system.B[:, :n_act], des.params.dt)
    acl = closed_loop_matrix(des, ap, bp, full.system.C)
    z = np.linalg.eigvals(acl).astype(complex)
    s = continuous_poles(z, des.params.dt)
    osc = s[np.abs(s.imag) > 1e-6]
    zeta = -osc.real / np.abs(osc)
    i = int(np.argmin(zeta))
    return Spillover(zs, float(zeta[i]), float(abs(osc[i]) / (2 * np.pi)),
                     float(np.abs(z).max()), int(acl.shape[0]))
