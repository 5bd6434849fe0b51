"""Control design (paper Section 4): controllability, LQR, Kalman filter, spillover.

Everything is designed on the real modal form (Eq. 20) of the actuated blade, pole-corrected
(Section 3.2) and with an optional structural damping ζs, plus the 24 ua states and the
sensor chain's anti-aliasing filter (:mod:`blade_model.sensorchain`). The state is
``x = [z; ua; xf]`` (z in √J, ua in V, xf the filter states in V), the control input the
voltage rate ``u̇a`` (V/s), the measurement the sampled, filtered sensor voltages ``us`` (V).

**Design modes and the controller model.** The LQR targets the first n modes (the paper's
13, ``modes``). The controller's model holds those modes — the paper's reduced-order
controller — unless that controller is unstable on the full sampled plant (residual modes
above the design band fold into it through the sampler and are destabilized by observation
and control spillover; at ζs = 0 the ATR's bf9 grows at +1.37 1/s). Then, with
``controller_modes`` left at "auto", the design is redone with every mode in the controller
model: the estimator models the residual modes (no observation spillover to ignore) and the
LQR gives them a small weight ``residual_weight`` (they keep about their open-loop damping;
the Riccati equation needs a weight on undamped modes), while the design modes get the same
targets. On the plant the model describes, the separation principle makes that loop stable
by construction. Every design's stability on the full and the reduced plant is computed
(:func:`blade_model.sampled_loop.loop_stability`) and stored with it.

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

LQR weights: ``q_i`` on each design mode's two modal coordinates, ``ua_weight`` on ua,
``uadot_weight`` on u̇a, nothing on the filter states; the ``q_i`` are tuned (a few Riccati
solves) so that each design mode reaches ``target_damping`` in closed loop.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from typing import Any

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from .discrete import zoh
from .modal import ModalModel, Modes
from .plant import Plant
from .sampled_loop import LoopStability, loop_stability, stability_for
from .sensorchain import AntiAliasFilter, parse_filter, with_filter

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
    sensor_filter: str | None = None  # None: the blade file's sensors.anti_alias; "none"; ...
    controller_modes: int | None = None  # modes in the controller model; None: auto
    residual_weight: float = 1.0  # q of the controller-model modes beyond the design modes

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
            ("controller_modes", self.controller_modes is None
             or self.controller_modes >= self.modes),
            ("residual_weight", self.residual_weight > 0),
        ]
        for name, ok in checks:
            if not ok:
                msg = f"design parameter {name}={getattr(self, name)!r} is out of range"
                raise ValueError(msg)
        if self.sensor_filter is not None:
            parse_filter(self.sensor_filter, "design parameter sensor_filter")

    @classmethod
    def paper(cls, **changes: Any) -> DesignParameters:
        """The paper's configuration: its 13-mode reduced-order controller, no sensor
        filter (the paper models none)."""
        return cls(**{"sensor_filter": "none", "controller_modes": 13, **changes})


def continuous_poles(z: ComplexArray, dt: float) -> ComplexArray:
    """Continuous poles s = ln(z)/dt of the discrete poles z."""
    out: ComplexArray = np.log(z.astype(complex)) / dt
    return out


def modal_damping(a: FloatArray, reference: FloatArray, dt: float | None = None, *,
                  modal_states: int | None = None) -> tuple[FloatArray, FloatArray]:
    """Frequency (rad/s) and damping ratio of each of the first ``n_modes`` modal blocks.

    ``a`` is a (closed-loop) matrix in modal coordinates (first 2 n states modal) and
    ``reference`` the n open-loop natural frequencies (rad/s). Modes and oscillatory
    eigenvalues are paired one to one (an assignment problem, so that close modes such as bf1
    and bc1 of the ATR never share an eigenvalue), maximizing the participation of the
    mode's block in the eigenvector among eigenvalues within 25 % of the mode's open-loop
    frequency. Participation is the block's share of the eigenvector's energy in the first
    ``modal_states`` states (default 2 n: a model of the n modes only; a larger model's
    residual-mode eigenvectors then do not pass for design modes). ``dt`` marks ``a`` as
    discrete.
    """
    n_modes = reference.shape[0]
    lam, vec = np.linalg.eig(a)
    s = lam if dt is None else continuous_poles(lam, dt)
    osc = np.flatnonzero(s.imag > 1e-9)
    energy = np.abs(vec[: 2 * n_modes if modal_states is None else modal_states][:, osc]) ** 2
    part = energy[: 2 * n_modes]
    part = part[0::2] + part[1::2]  # (n_modes, n_osc) participation of each block
    part = part / np.maximum(energy.sum(axis=0, keepdims=True), 1e-300)
    near = np.abs(np.abs(s[osc])[None, :] / reference[:, None] - 1.0) < 0.25
    part = np.where(near, part, part * 1e-6)
    from scipy.optimize import linear_sum_assignment  # here: scipy.optimize takes ~0.2 s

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
    """A discrete LQR + Kalman design on the controller's modal model.

    Attributes:
        params: the design parameters; blade_digest / digest: hashes (see :func:`digest`).
        model: the continuous modal model of the controller's modes (Eq. 20 + ua states;
            without the filter states).
        Ad, Bd, Bwd, C: discrete controller model with the filter states (inputs u̇a, w;
            output the filtered us).
        K: (n_act, n_x + d n_act) LQR gain on ``[x̂; u_{k-1}; …; u_{k-d}]`` (d = delay_steps;
            d = 0: on x̂ only); M: (n_x, n_s) current-estimator Kalman gain.
        q: (controller modes,) modal weights (tuned for the design modes, residual_weight
            beyond); Qn, Rn: Kalman process/measurement covariances.
        closed_loop_freq, closed_loop_damping: per design mode from eig(Ad − Bd K).
        estimator_poles: eig((I − M C) Ad) as continuous poles.
        continuous_K, continuous_damping: the continuous LQR with the same weights on the
            design modes (the paper's design is continuous), for comparison.
        filter: the anti-aliasing filter in the model (None: none).
        controller_modes: modes in the controller model; why: how that number was chosen.
        stability: the sampled closed loop on the ``linear`` (full) and ``reduced`` plants
            at the design's ζs.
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
    filter: AntiAliasFilter | None = None
    controller_modes: int = 13
    why: str = ""
    stability: dict[str, LoopStability] = dataclasses.field(default_factory=dict)

    @property
    def kept(self) -> Modes:
        """The design modes (the LQR's targets; the first ``params.modes``)."""
        return self.model.modes.subset(slice(0, self.params.modes))

    @property
    def n_x(self) -> int:
        """Number of states x of the controller model (2 per mode + ua + filter states)."""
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


def residual_sensor_covariance(plant: Plant, p: DesignParameters, first: int,
                               filt: AntiAliasFilter | None) -> FloatArray:
    """Covariance of the sampled, filtered us produced by the modes from index ``first`` on
    (those the controller model leaves out) under the design disturbance."""
    n_s = plant.linear.SM.shape[0]
    if first >= len(plant.modes):
        return np.zeros((n_s, n_s))
    res = plant.modes.subset(slice(first, None))
    from .modal import modal_reduction

    rm = modal_reduction(plant.linear, res, structural_damping=p.residual_damping)
    n2, na = 2 * len(res), plant.layout.n_actuators
    a, bw, c = with_filter(rm.system.A[:n2, :n2], rm.system.B[:n2, na:],
                           rm.system.C[:, :n2], filt)
    ad, bwd = zoh(a, bw, p.dt)
    x = sla.solve_discrete_lyapunov(ad, p.disturbance_std**2 * bwd @ bwd.T)
    out: FloatArray = c @ x @ c.T
    return 0.5 * (out + out.T)


def tune_modal_weights(ad: FloatArray, bd: FloatArray, reference: FloatArray,
                       p: DesignParameters, n_act: int, *, fixed: FloatArray | None = None,
                       start: FloatArray | None = None
                       ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Scale each design mode's LQR weight until it reaches ``target_damping``.

    Multiplicative updates ``q_i ← q_i · (ζ_target / ζ_i)`` (clipped to [0.5, 3] per step,
    q_i ≤ ``max_modal_weight``); keeps the best iterate (smallest worst relative error among
    modes that have not hit the cap — a mode at the cap is as damped as the actuators allow).
    The model's modes beyond the design modes keep the weights ``fixed``; ``start`` is the
    first iterate (default all ones).

    Returns:
        q (design modes), K, closed-loop frequencies (rad/s) and damping ratios of the best
        iterate.
    """
    q = np.ones(reference.shape[0]) if start is None else np.array(start, dtype=float)
    extra = np.zeros(0) if fixed is None else fixed
    best: tuple[float, FloatArray, FloatArray, FloatArray, FloatArray] | None = None
    for _ in range(max(p.tuning_iterations, 1)):
        gain = _lqr(ad, bd, np.concatenate([q, extra]), p, n_act)
        freq, zeta = modal_damping(ad - bd @ gain, reference, p.dt,
                                   modal_states=2 * (q.size + extra.size))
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


def design_filter(plant: Plant, p: DesignParameters) -> AntiAliasFilter | None:
    """The anti-aliasing filter a design models: ``p.sensor_filter`` if set, else the blade
    file's ``sensors.anti_alias``."""
    if p.sensor_filter is not None:
        return parse_filter(p.sensor_filter, "design parameter sensor_filter")
    return plant.sensors.anti_alias


def design(plant: Plant, params: DesignParameters | None = None) -> Design:
    """Discrete LQR + Kalman design for the first ``params.modes`` modes of ``plant``, with
    the controller model chosen as the module docstring says (``controller_modes``)."""
    p = DesignParameters() if params is None else params
    p.validate()
    filt = design_filter(plant, p)
    if p.controller_modes is not None:
        n = min(p.controller_modes, len(plant.modes))
        return _design(plant, p, filt, n, None, f"{n} modes (controller_modes)")
    reduced = _design(plant, p, filt, p.modes, None,
                      f"{p.modes} modes: stable on the full plant")
    full_check = reduced.stability["linear"]
    if full_check.stable or p.modes >= len(plant.modes):
        return reduced
    why = (f"every mode ({len(plant.modes)}): the {p.modes}-mode controller is unstable on "
           f"the full plant (+{full_check.growth_rate:.3g} 1/s, {full_check.mode})")
    return _design(plant, p, filt, len(plant.modes), reduced.q, why)


def _design(plant: Plant, p: DesignParameters, filt: AntiAliasFilter | None, n_ctrl: int,
            q_start: FloatArray | None, why: str) -> Design:
    n_act = plant.layout.n_actuators
    model = plant.modal_model(n_ctrl, structural_damping=p.structural_damping)
    a, b, c = with_filter(model.system.A, model.system.B, model.system.C, filt)
    ad, bd = zoh(a, b[:, :n_act], p.dt)
    _, bwd = zoh(a, b[:, n_act:], p.dt)
    ref = model.modes.frequency_rad_s[: p.modes]
    ad_l, bd_l = delay_augmented(ad, bd, p.delay_steps)
    extra = np.full(n_ctrl - p.modes, p.residual_weight)
    if p.modal_weights is not None:
        q = np.asarray(p.modal_weights, dtype=float)
        gain = _lqr(ad_l, bd_l, np.concatenate([q, extra]), p, n_act)
        freq, zeta = modal_damping(ad_l - bd_l @ gain, ref, p.dt, modal_states=2 * n_ctrl)
    else:
        q, gain, freq, zeta = tune_modal_weights(ad_l, bd_l, ref, p, n_act, fixed=extra,
                                                 start=q_start)
    sigma_s = plant.sensors.noise_std if p.sensor_noise_std is None else p.sensor_noise_std
    qn = p.disturbance_std**2 * bwd @ bwd.T + p.command_noise_std**2 * bd @ bd.T
    rn = sigma_s**2 * np.eye(c.shape[0]) + np.diag(np.diag(
        residual_sensor_covariance(plant, p, n_ctrl, filt)))
    pf = sla.solve_discrete_are(ad.T, c.T, qn, rn)
    kal: FloatArray = np.linalg.solve(c @ pf @ c.T + rn, c @ pf).T
    est = continuous_poles(np.linalg.eigvals((np.eye(ad.shape[0]) - kal @ c) @ ad).astype(complex),
                           p.dt)
    red = plant.modal_model(p.modes, structural_damping=p.structural_damping)
    try:  # the paper's (continuous) design with the same weights, for comparison only
        kc = continuous_lqr(red.system.A, red.system.B[:, :n_act], q, p)
        _, zeta_c = modal_damping(red.system.A - red.system.B[:, :n_act] @ kc, ref)
    except (ValueError, np.linalg.LinAlgError):  # ill-conditioned for these weights
        kc = np.full((n_act, red.system.A.shape[0]), np.nan)
        zeta_c = np.full(p.modes, np.nan)
    bdig = plant.blade.digest()
    p_post = (np.eye(ad.shape[0]) - kal @ c) @ pf
    des = Design(p, bdig, digest(bdig, p), model, ad, bd, bwd, c, gain, kal,
                 np.concatenate([q, extra]), qn, rn, freq, zeta, est, kc, zeta_c,
                 0.5 * (p_post + p_post.T), filt, n_ctrl, why)
    for kind in ("linear", "reduced"):
        des.stability[kind] = loop_stability(des, plant, kind, p.structural_damping, filt)
    return des


def continuous_lqr(a: FloatArray, b: FloatArray, q_modes: FloatArray,
                   p: DesignParameters) -> FloatArray:
    """Continuous LQR gain with the same weights as the discrete design."""
    qm, r = lqr_weights(q_modes, p, a.shape[0], b.shape[1])
    x = sla.solve_continuous_are(a, b, qm, r)
    gain: FloatArray = np.linalg.solve(r, b.T @ x)
    return gain


def spillover(des: Design, plant: Plant, structural_damping: float | None = None
              ) -> LoopStability:
    """The design closed around the full sampled plant (every mode, the design's sensor
    filter) at ``structural_damping`` (default the design's ζs): the paper's spillover
    check (the design's own record when it is for that ζs,
    :func:`blade_model.sampled_loop.stability_for`)."""
    zs = des.params.structural_damping if structural_damping is None else structural_damping
    return stability_for(des, plant, "linear", zs)
