"""The design's controller closed around a simulated plant, sampled at the loop rate: the
closed-loop matrix with its noise inputs, its stability (growth rate and physical mode of
the worst pole) and the predicted RMS of node loads.

The plant (:func:`plant_model`) is the real modal form (Eq. 20, pole-corrected, modal damping
ζs) with every mode (``linear``; the ``nonlinear`` plant has exactly this linearization) or
the design's modes only (``reduced``: the design model as the plant), the ua states and the
sensor chain's anti-aliasing filter (:mod:`blade_model.sensorchain`), discretized exactly
(ZOH) at the loop rate, so that modes above the Nyquist frequency appear at their aliases
as the sampler sees them. The controller is the design's current-estimator Kalman filter and
LQR with its loop delay d (:func:`loop_system`). Everything here is linear and ignores the
voltage clamps (a loop that reaches them is not in its linear regime).

Noise inputs of one period (standard deviations per sample, as the sim loop draws them,
:class:`blade_model.noise.NoiseSpec`): the disturbance w held over the period, the
command noise added to the applied rate, the sensor (ADC) noise added to the sampled us.
A dither (:mod:`blade_model.dither`), a known periodic input the controller adds to its
command, gives its own, deterministic part of the node RMS (:func:`dither_rms`, exact in the
frequency domain), independent of the noise's (:func:`combined_rms`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from .discrete import zoh
from .errors import BladeError
from .names import PLANT_KINDS
from .sensorchain import AntiAliasFilter, with_filter

if TYPE_CHECKING:
    from collections.abc import Callable, Iterable, Iterator

    from .dither import Dither
    from .noise import NoiseSpec
    from .plant import Plant

__all__ = [
    "GROWTH_TOLERANCE",
    "LINE_TOLERANCE",
    "ClosedLoop",
    "Controller",
    "LoopStability",
    "PlantModel",
    "UnstableLoopError",
    "combined_rms",
    "dither_rms",
    "from_rest_rms",
    "loop_stability",
    "loop_system",
    "node_output_matrix",
    "periodic_rms",
    "plant_model",
    "predicted_rms",
    "recorded_dither_rms",
    "require_stable",
    "stability_for",
]

FloatArray = NDArray[np.float64]

#: Largest growth rate (1/s) of a closed-loop pole that still counts as stable: numerical
#: noise of the eigenvalues of a loop whose undamped residual modes (ζs = 0) are left alone
#: by the controller (an amplitude doubling time of eight days).
GROWTH_TOLERANCE = 1.0e-6


class Controller(Protocol):
    """What the closed loop needs of a design (a `Design` or a loaded `DesignFile`): the
    discrete controller model ``Ad, Bd, C``, the LQR gain ``K``, the Kalman gain ``M``."""

    @property
    def Ad(self) -> FloatArray:
        """(n_x, n_x) discrete controller model."""
        ...

    @property
    def Bd(self) -> FloatArray:
        """(n_x, n_act) its input matrix (u̇a)."""
        ...

    @property
    def C(self) -> FloatArray:
        """(n_s, n_x) its output matrix (filtered us)."""
        ...

    @property
    def K(self) -> FloatArray:
        """(n_act, n_x + d n_act) LQR gain."""
        ...

    @property
    def M(self) -> FloatArray:
        """(n_x, n_s) current-estimator Kalman gain."""
        ...

    @property
    def params(self) -> Any:
        """The design parameters (``dt``, ``delay_steps``, ``modes``, ...)."""
        ...


@dataclasses.dataclass(frozen=True)
class PlantModel:
    """A simulated plant's continuous model ``ṡ = A s + B [u̇a; w]``, ``us = C s``.

    Attributes:
        kind: ``linear`` | ``reduced`` | ``nonlinear`` (see :data:`~.names.PLANT_KINDS`).
        A, B, C: the system (state ``[z; ua; xf]``: modal coordinates, ua, filter states).
        basis: (12N, 2m) Θ_R of the modal coordinates (X̂ ≈ Θ_R z).
        n_modal: 2m; n_act: actuators.
        filter: the anti-aliasing filter (None: none).
        structural_damping: ζs of every mode.
    """

    kind: str
    A: FloatArray
    B: FloatArray
    C: FloatArray
    basis: FloatArray
    n_modal: int
    n_act: int
    filter: AntiAliasFilter | None
    structural_damping: float

    @property
    def n_states(self) -> int:
        """Number of plant states."""
        return int(self.A.shape[0])

    def ua_slice(self) -> slice:
        """Where ua sits in the state."""
        return slice(self.n_modal, self.n_modal + self.n_act)


def plant_model(plant: Plant, kind: str, structural_damping: float, design_modes: int,
                filt: AntiAliasFilter | None) -> PlantModel:
    """The continuous model of the sim loop's plant of ``kind`` (module docstring)."""
    if kind not in PLANT_KINDS:
        msg = f"plant kind {kind!r}: expected one of {', '.join(PLANT_KINDS)}"
        raise ValueError(msg)
    n = design_modes if kind == "reduced" else None
    model = plant.modal_model(n, structural_damping=structural_damping)
    a, b, c = with_filter(model.system.A, model.system.B, model.system.C, filt)
    return PlantModel(kind, a, b, c, model.basis, int(model.basis.shape[1]),
                      plant.layout.n_actuators, filt, structural_damping)


def node_output_matrix(plant: Plant, pm: PlantModel, node: int) -> FloatArray:
    """(12, n_states) map from the plant state to (F, M, V, Ω) at 1-based FE ``node``
    (perturbation, B frame; root V, Ω and tip F, M are zero)."""
    disc = plant.disc
    if not 1 <= node <= disc.n_elements + 1:
        msg = f"node {node} outside 1..{disc.n_elements + 1}"
        raise ValueError(msg)
    out = np.zeros((12, pm.n_states))
    idx = disc.index[node - 1]
    for comp in range(12):
        if idx[comp] >= 0:
            out[comp, : pm.n_modal] = pm.basis[idx[comp]]
    return out


@dataclasses.dataclass(frozen=True)
class ClosedLoop:
    """``s_{k+1} = A s_k + G n_k + G_d r_k`` with n = [w; command noise; sensor noise]
    (unit-less intensities applied by the caller) and r the dither rate, state ``[plant;
    prior estimate x⁻; u_{k-1}; …; u_{k-d}]`` (open loop: the plant only).

    Attributes:
        A: (n, n); G_w, G_c, G_v: the columns of the disturbance (6N), the command noise
            (n_act) and the sensor noise (n_s).
        n_plant: plant states (first in the state); n_est: estimator states.
        G_d: (n, n_act) the columns of the dither rate r_k (V/s), added to the command u_k
            like the command itself (:class:`blade_model.feedback.LqrController`): unlike
            the command noise the estimator knows it. d = 0: the plant's ``bp`` and the
            estimator's ``Bd``; d > 0: the register's newest entry (identity), which reaches
            plant and estimator d periods later; open loop: ``bp`` (the rate alone).
    """

    A: FloatArray
    G_w: FloatArray
    G_c: FloatArray
    G_v: FloatArray
    n_plant: int
    n_est: int
    G_d: FloatArray


def loop_system(des: Controller | None, pm: PlantModel, dt: float) -> ClosedLoop:
    """The sampled loop of ``pm`` with the design's controller (None: open loop, zero rate).

    The plant and the estimator's prediction both use the applied command u_{k-d} (the
    estimator does not know the command noise); ``u_k = −K [x_{k|k}; u_{k-1}; …; u_{k-d}]``
    (+ the dither rate, through ``G_d``: the estimator knows it),
    ``x_{k|k} = (I − M C) x⁻_k + M (us_k + v_k)``.
    """
    na = pm.n_act
    ap, bpall = zoh(pm.A, pm.B, dt)
    bp, bw = bpall[:, :na], bpall[:, na:]
    cp = pm.C
    npl = ap.shape[0]
    ns = cp.shape[0]
    if des is None:
        return ClosedLoop(ap, bw, bp, np.zeros((npl, ns)), npl, 0, bp)
    d = int(des.params.delay_steps)
    nx = des.Ad.shape[0]
    k_x, k_b = des.K[:, :nx], des.K[:, nx:]
    m = des.M
    f = np.eye(nx) - m @ des.C
    n = npl + nx + d * na
    acl = np.zeros((n, n))
    g_w = np.zeros((n, bw.shape[1]))
    g_c = np.zeros((n, na))
    g_v = np.zeros((n, ns))
    g_d = np.zeros((n, na))
    g_w[:npl] = bw
    g_c[:npl] = bp
    # u_k = u_s s + u_x x⁻ + u_b b − k_x M v
    u_s, u_x, u_b, u_v = -k_x @ m @ cp, -k_x @ f, -k_b, -k_x @ m
    est = slice(npl, npl + nx)
    if d == 0:
        acl[:npl, :npl] = ap + bp @ u_s
        acl[:npl, est] = bp @ u_x
        g_v[:npl] = bp @ u_v
        ak = des.Ad - des.Bd @ k_x
        acl[est, :npl] = ak @ m @ cp
        acl[est, est] = ak @ f
        g_v[est] = ak @ m
        g_d[:npl] = bp  # applied now, and known to the estimator's prediction
        g_d[est] = des.Bd
        return ClosedLoop(acl, g_w, g_c, g_v, npl, nx, g_d)
    last = slice(n - na, n)  # u_{k-d}
    first = slice(npl + nx, npl + nx + na)  # u_k enters the register
    acl[:npl, :npl] = ap
    acl[:npl, last] = bp
    acl[est, :npl] = des.Ad @ m @ cp
    acl[est, est] = des.Ad @ f
    acl[est, last] = des.Bd
    g_v[est] = des.Ad @ m
    acl[first, :npl] = u_s
    acl[first, est] = u_x
    acl[first, npl + nx:] = u_b
    g_v[first] = u_v
    g_d[first] = np.eye(na)  # enters the register with u_k, applied (and known) d periods on
    for i in range(1, d):
        acl[npl + nx + i * na:npl + nx + (i + 1) * na,
            npl + nx + (i - 1) * na:npl + nx + i * na] = np.eye(na)
    return ClosedLoop(acl, g_w, g_c, g_v, npl, nx, g_d)


@dataclasses.dataclass(frozen=True)
class LoopStability:
    """Stability of the sampled closed loop on one plant.

    Attributes:
        plant_kind, structural_damping: the plant.
        growth_rate: max Re s over the closed-loop poles s = ln(z)/dt (1/s; > 0: grows as
            e^{σt}).
        frequency_hz: |Im s| / 2π of that pole (the alias the sampler sees).
        mode: the physical mode that dominates its eigenvector (``bf9``), or
            ``estimator (near bf2)`` when the estimator's states dominate it.
        mode_frequency_hz: that mode's own frequency (above Nyquist for an alias).
        spectral_radius: max |z|.
        n_states: size of the closed loop.
        worst_damping_ratio, worst_damping_frequency_hz: the smallest damping ratio
            −Re s/|s| among the oscillatory poles and its frequency (the paper's measure of
            spillover; a fold raises an alias's apparent damping ratio, so the growth rate
            is the measure of stability).
    """

    plant_kind: str
    structural_damping: float
    growth_rate: float
    frequency_hz: float
    mode: str
    mode_frequency_hz: float
    spectral_radius: float
    n_states: int
    worst_damping_ratio: float = float("nan")
    worst_damping_frequency_hz: float = float("nan")

    @property
    def stable(self) -> bool:
        """No pole grows faster than :data:`GROWTH_TOLERANCE`."""
        return self.growth_rate <= GROWTH_TOLERANCE

    def describe(self) -> str:
        """One line: verdict, growth rate, worst mode."""
        alias = (f", aliased from {self.mode_frequency_hz:.1f} Hz"
                 if abs(self.mode_frequency_hz - self.frequency_hz) > 0.5 else "")
        verdict = "stable" if self.stable else "UNSTABLE"
        return (f"{verdict} on the {self.plant_kind} plant (zeta_s = "
                f"{self.structural_damping:g}, {self.n_states}-state sampled closed loop): "
                f"worst pole grows at {self.growth_rate:+.3g} 1/s at {self.frequency_hz:.1f} Hz"
                f" ({self.mode}{alias}); spectral radius {self.spectral_radius:.7f}")

    def as_dict(self) -> dict[str, Any]:
        """Plain values (JSON, design file metadata)."""
        return {**dataclasses.asdict(self), "stable": self.stable}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LoopStability:
        """Inverse of :meth:`as_dict`."""
        names = [f.name for f in dataclasses.fields(cls)]
        return cls(**{k: data[k] for k in names if k in data})


def loop_stability(des: Controller, plant: Plant, kind: str, structural_damping: float,
                   filt: AntiAliasFilter | None) -> LoopStability:
    """Close ``des`` around the sim loop's plant of ``kind`` and find the worst pole."""
    p = des.params
    pm = plant_model(plant, kind, structural_damping, p.modes, filt)
    cl = loop_system(des, pm, p.dt)
    lam, vec = np.linalg.eig(cl.A)
    s = np.log(lam.astype(complex)) / p.dt
    i = int(np.argmax(s.real))
    v = vec[:, i]
    plant_energy = np.abs(v[: pm.n_modal]) ** 2
    n_ctrl = _controller_modal_states(des, cl)
    est_energy = np.abs(v[cl.n_plant:cl.n_plant + n_ctrl]) ** 2
    modes = plant.modes
    if plant_energy.sum() >= est_energy.sum():
        j = int(np.argmax(plant_energy[0::2] + plant_energy[1::2]))
        label, f_mode = modes.classes[j], float(modes.frequency_hz[j])
    else:
        j = int(np.argmax(est_energy[0::2] + est_energy[1::2]))
        label, f_mode = f"estimator (near {modes.classes[j]})", float(modes.frequency_hz[j])
    osc = s[np.abs(s.imag) > 1e-6]
    zeta = -osc.real / np.abs(osc)
    w = int(np.argmin(zeta))
    return LoopStability(kind, float(structural_damping), float(s[i].real),
                         float(abs(s[i].imag) / (2 * np.pi)), label, f_mode,
                         float(np.abs(lam).max()), int(cl.A.shape[0]), float(zeta[w]),
                         float(abs(osc[w]) / (2 * np.pi)))


class UnstableLoopError(BladeError, ValueError):
    """A design whose sampled closed loop is unstable on the plant it would run on (the
    message names the worst pole's mode and growth rate and lists the remedies)."""

    def __init__(self, stability: LoopStability) -> None:
        self.stability = stability
        super().__init__(
            f"refusing to close the loop: the design is {stability.describe()}. Remedies: a "
            "realistic structural damping (--structural-damping 0.008); the blade's "
            "anti-aliasing filter (--sensor-filter; default: the blade file's); the "
            "automatic controller model (leave --controller-modes unset: every mode when the "
            f"{'design' if stability.plant_kind == 'reduced' else '13'}-mode controller is "
            "unstable); a design for this plant kind (blade loop --plant reduced designs the "
            "paper's reduced-order controller); or --allow-unstable to run it anyway (the "
            "runtime stability monitor then trips to the safe state on sustained growth)")


def stability_for(des: Any, plant: Plant | Callable[[], Plant], kind: str,
                  structural_damping: float) -> LoopStability:
    """The stability of ``des`` (a `Design` or `DesignFile`) on the sim loop's plant of
    ``kind`` with ζs = ``structural_damping``: the design's own record when it covers that
    plant (the nonlinear plant has the linear plant's linearization), else computed.

    ``plant`` may be a function that builds it: it is called only when the record does not
    cover the plant (building the ATR plant takes most of a second).
    """
    key = "linear" if kind == "nonlinear" else kind
    rec: LoopStability | None = des.stability.get(key)
    if rec is None or rec.structural_damping != structural_damping:
        built = plant() if callable(plant) else plant
        rec = loop_stability(des, built, key, structural_damping, des.filter)
    return dataclasses.replace(rec, plant_kind=kind)


def require_stable(stability: LoopStability, allow_unstable: bool = False) -> None:
    """Raise :class:`UnstableLoopError` for an unstable loop unless ``allow_unstable``."""
    if not stability.stable and not allow_unstable:
        raise UnstableLoopError(stability)


def _controller_modal_states(des: Controller, cl: ClosedLoop) -> int:
    """Modal coordinates at the start of the estimator state (2 per controller-model mode)."""
    n_ctrl = int(getattr(des, "controller_modes", des.params.modes))
    return max(0, min(2 * n_ctrl, cl.n_est))


def _weighted_sums(a: FloatArray, q: FloatArray, n: int) -> FloatArray:
    """``(1/n) Σ_{k=0}^{n-1} P_k`` with ``P_0 = 0``, ``P_{k+1} = a P_k aᵀ + q``: the
    covariance averaged over the n samples of a run that starts at rest.

    ``Σ_k P_k = Σ_{j<n} (n − 1 − j) aʲ q aʲᵀ = (n − 1) T_n − U_n`` with
    ``T_m = Σ_{j<m} aʲ q aʲᵀ``
    and ``U_m = Σ_{j<m} j aʲ q aʲᵀ``, both built by binary doubling (``T_{2m} = T_m +
    aᵐ T_m aᵐᵀ``, ``U_{2m} = U_m + aᵐ (m T_m + U_m) aᵐᵀ``) in O(log n) products; exact also
    for an unstable or marginal loop (no stationary covariance needed).
    """
    # prefix (length L): t_l, u_l, a_l = a^L; block (length m): t_m, u_m, a_m = a^m
    t_l = np.zeros_like(q)
    u_l = np.zeros_like(q)
    a_l = np.eye(a.shape[0])
    length = 0
    t_m, u_m, a_m, m = q.copy(), np.zeros_like(q), a.copy(), 1
    rest = n
    while rest:
        if rest & 1:
            t_new = t_l + a_l @ t_m @ a_l.T
            u_l = u_l + a_l @ (length * t_m + u_m) @ a_l.T
            t_l = t_new
            a_l = a_l @ a_m
            length += m
        rest >>= 1
        if rest:
            t_next = t_m + a_m @ t_m @ a_m.T
            u_m = u_m + a_m @ (m * t_m + u_m) @ a_m.T
            t_m = t_next
            a_m = a_m @ a_m
            m *= 2
    out: FloatArray = t_l - (t_l + u_l) / n
    return 0.5 * (out + out.T)


def _node_loop(des: Controller | None, plant: Plant, kind: str, structural_damping: float,
               filt: AntiAliasFilter | None, dt: float, design_modes: int,
               node: int) -> tuple[ClosedLoop, FloatArray]:
    """The sampled loop of the sim loop's plant of ``kind`` with ``des`` (None: open loop)
    and the (12, n) map from its state to (F, M, V, Ω) at ``node``."""
    pm = plant_model(plant, kind, structural_damping, design_modes, filt)
    cl = loop_system(des, pm, dt)
    h = np.zeros((12, cl.A.shape[0]))
    h[:, : pm.n_states] = node_output_matrix(plant, pm, node)
    return cl, h


def _by_quantity(r: FloatArray) -> dict[str, FloatArray]:
    """The 12 node values as {F, M, V, Omega} 3-vectors."""
    return {"F": r[0:3], "M": r[3:6], "V": r[6:9], "Omega": r[9:12]}


def predicted_rms(des: Controller | None, plant: Plant, kind: str, structural_damping: float,
                  filt: AntiAliasFilter | None, noise: NoiseSpec, steps: int, dt: float,
                  design_modes: int, node: int = 6) -> dict[str, FloatArray]:
    """RMS over a run of ``steps`` samples (from rest) of (F, M, V, Ω) at ``node``, as the
    sim loop reports it (:meth:`blade_loop.direct.LoopResult.rms_node`), from the
    covariance of the sampled loop (``des`` None: open loop).

    The white disturbance is supported per sample (``disturbance_bandwidth_hz`` None); a
    low-passed one adds its first-order filter to the state. A dither's part is
    :func:`dither_rms` (add it with :func:`combined_rms`).
    """
    cl, h = _node_loop(des, plant, kind, structural_damping, filt, dt, design_modes, node)
    mask = noise.mask(plant.disc.n_elements).reshape(-1)
    w_std = noise.disturbance_std * mask
    a = cl.A
    n = a.shape[0]
    g_c = cl.G_c * noise.command_std
    g_v = cl.G_v * noise.sensor_std
    bw = noise.disturbance_bandwidth_hz
    if bw is None:
        g = np.hstack([cl.G_w * w_std, g_c, g_v])
        q = g @ g.T
        big = a
    else:  # w_{k+1} = ρ w_k + sqrt(1 − ρ²) e_k, applied over [k, k+1): augment the state
        rho = float(np.exp(-2 * np.pi * bw * dt))
        nw = cl.G_w.shape[1]
        big = np.zeros((n + nw, n + nw))
        big[:n, :n] = a
        big[:n, n:] = cl.G_w * rho  # w_k = ρ w_{k-1} + ... is what the period applies
        big[n:, n:] = rho * np.eye(nw)
        e = np.zeros((n + nw, nw))
        e[:n] = cl.G_w * np.sqrt(1 - rho * rho)
        e[n:] = np.sqrt(1 - rho * rho) * np.eye(nw)
        e = e * w_std
        gn = np.vstack([np.hstack([g_c, g_v]), np.zeros((nw, g_c.shape[1] + g_v.shape[1]))])
        g = np.hstack([e, gn])
        q = g @ g.T
        h = np.hstack([h, np.zeros((12, nw))])
    p_avg = _weighted_sums(big, q, steps)
    var = np.einsum("ij,jk,ik->i", h, p_avg, h)
    return _by_quantity(np.sqrt(np.clip(var, 0.0, None)))


#: Lines of a periodic input whose largest magnitude is below this fraction of the largest
#: line are left out of :func:`periodic_rms` (the rounding residue of an exactly band-limited
#: table: their share of the mean square is below 1e-20 of it).
LINE_TOLERANCE = 1.0e-10

#: Columns (DFT lines or time steps) handled at once: (n, chunk) complex arrays of ~32 MB.
_CHUNK_ELEMENTS = 1 << 21


@dataclasses.dataclass(frozen=True)
class _EigenForm:
    """``y = h s``, ``s_{k+1} = A s_k + G r_k`` in the eigenvector coordinates of the balanced
    ``T⁻¹ A T = V Λ V⁻¹`` (T diagonal, :func:`scipy.linalg.matrix_balance`; the eigenvectors
    of the unbalanced loop are far worse conditioned): ``s = T V q``, ``q_{k+1} = Λ q_k +
    vg r_k``, ``y = hv q`` with ``hv = h T V``, ``vg = V⁻¹ T⁻¹ G``."""

    lam: NDArray[np.complex128]
    hv: NDArray[np.complex128]
    vg: NDArray[np.complex128]

    @classmethod
    def of(cls, a: FloatArray, g: FloatArray, h: FloatArray) -> _EigenForm:
        ab, (scale, _) = scipy.linalg.matrix_balance(a, permute=False, separate=True)
        lam, vec = np.linalg.eig(ab)
        return cls(lam.astype(complex), ((h * scale) @ vec).astype(complex),
                   np.linalg.solve(vec, g / scale[:, None]).astype(complex))

    @property
    def chunk(self) -> int:
        return max(1, _CHUNK_ELEMENTS // max(1, self.lam.size))


def periodic_rms(a: FloatArray, g: FloatArray, h: FloatArray, lines: NDArray[np.complex128],
                 period: int) -> FloatArray:
    """RMS over one period, in periodic steady state, of ``y_k = h s_k`` for ``s_{k+1} = A s_k
    + G r_k`` driven by a real P-periodic input r whose DFT lines ``R_j = Σ_k r_k z_j^{−k}``,
    ``z_j = e^{2πi j/P}``, j = 0 … P/2, are ``lines`` (``numpy.fft.rfft(r, axis=0)``, shape
    (P//2 + 1, n_in)).

    Per line ``Y_j = H(z_j) R_j`` with ``H(z) = h (zI − A)⁻¹ G``, evaluated through one
    eigendecomposition of the balanced matrix ``T⁻¹ A T = V Λ V⁻¹`` (`_EigenForm`):
    ``H(z) = (h T V) (zI − Λ)⁻¹ (V⁻¹ T⁻¹ G)``, a diagonal solve per line. Parseval:
    ``RMS² = (1/P) Σ_k y_k² = (1/P²) Σ_{j<P} |Y_j|²``, the lines 0 < j < P/2 counted twice
    (``Y_{P−j} = conj Y_j``). Lines below :data:`LINE_TOLERANCE` are skipped (the DC line of
    a rate, zero, among them: a loop with integrators, the open loop's ua, has the zero-mean
    periodic solution, the one a run from rest reaches).

    Raises:
        ValueError: A has an eigenvalue on a line that carries input (no periodic steady
            state: the response grows).
    """
    period = int(period)
    n_lines = lines.shape[0]
    if n_lines != period // 2 + 1:
        msg = f"{n_lines} DFT lines for a period of {period}: expected {period // 2 + 1}"
        raise ValueError(msg)
    mag = np.abs(lines).max(axis=1)
    top = float(mag.max()) if mag.size else 0.0
    if top == 0.0:
        return np.zeros(h.shape[0])
    keep = np.flatnonzero(mag > LINE_TOLERANCE * top)
    weight = np.where((keep == 0) | (2 * keep == period), 1.0, 2.0)
    z = np.exp(2j * np.pi * keep / period)
    form = _EigenForm.of(a, g, h)
    lam = form.lam
    gap = float(np.abs(z[:, None] - lam[None, :]).min(initial=np.inf))
    if not gap > 1e-13:
        msg = ("the loop has a pole on a line of the periodic input (|z - lambda| = "
               f"{gap:.3g}): it has no periodic steady state")
        raise ValueError(msg)
    acc = np.zeros(h.shape[0])
    for i in range(0, keep.size, form.chunk):
        sl = slice(i, i + form.chunk)
        q = (form.vg @ lines[keep[sl]].T) / (z[None, sl] - lam[:, None])
        acc += (np.abs(form.hv @ q) ** 2) @ weight[sl]
    out: FloatArray = np.sqrt(acc) / period
    return out


def from_rest_rms(a: FloatArray, g: FloatArray, h: FloatArray,
                  inputs: Iterable[FloatArray]) -> FloatArray:
    """RMS over the run of ``y_k = h s_k``, k = 0 … n − 1, for ``s_{k+1} = A s_k + G r_k`` from
    rest (s_0 = 0), r_0 … r_{n−1} the rows of the blocks ``inputs`` (each (L, n_in), in
    order): what a run reports, transient and partial period included.

    Exact, in the eigenvector coordinates of `periodic_rms` (the same decomposition): one
    first-order recurrence ``q_{k+1} = λ q_k + (vg r_k)`` per eigenvalue
    (:func:`scipy.signal.lfilter`), ``y_k = Re(hv q_k)``; O(n (n_in + 12)) per step.
    """
    import scipy.signal  # here, not at the top: it costs a node process 0.8 s to import

    form = _EigenForm.of(a, g, h)
    lam = form.lam
    q = np.zeros(lam.size, dtype=complex)  # q_k before the block's first step
    acc = np.zeros(h.shape[0])
    steps = 0
    for block in inputs:
        for i in range(0, block.shape[0], form.chunk):
            r = block[i:i + form.chunk]
            b = form.vg @ r.T  # (n, L): b_k = vg r_k
            # q_{k+1} = λ q_k + b_k for the block's steps; y uses q_k (before its input)
            nxt = np.empty_like(b)
            for j in range(lam.size):
                nxt[j], _ = scipy.signal.lfilter([1.0], [1.0, -lam[j]], b[j],
                                                 zi=np.array([lam[j] * q[j]]))
            cur = np.hstack([q[:, None], nxt[:, :-1]])
            acc += np.sum((form.hv @ cur).real ** 2, axis=1)
            q = nxt[:, -1]
            steps += r.shape[0]
    out: FloatArray = np.sqrt(acc / max(steps, 1))
    return out


def dither_rms(des: Controller | None, plant: Plant, kind: str, structural_damping: float,
               filt: AntiAliasFilter | None, dither: Dither, dt: float, design_modes: int,
               node: int = 6, steps: int | None = None) -> dict[str, FloatArray]:
    """RMS of the dither-driven part of (F, M, V, Ω) at ``node`` (``des`` None: open loop, the
    dither rate alone commanded, at once), exact: over one period in periodic steady state
    (``steps`` None), or over a run of ``steps`` samples from rest (as the sim loop reports it,
    like :func:`predicted_rms`).

    The controller adds the dither rate ``r_k = (d_k − d_{k−1}) / dt`` to its command (the
    estimator knows it): ``s_{k+1} = A s_k + G_d r_k``, ``y_k = h s_k`` (:class:`ClosedLoop`,
    :func:`node_output_matrix`). Periodic steady state: with the dither's P-sample table d
    (``dither.table``) and its DFT ``D_j = Σ_k d_k z_j^{−k}``, ``z_j = e^{2πi j/P}``, per line

        ``Y_j = h (z_j I − A)⁻¹ G_d R_j``,   ``R_j = (1 − z_j⁻¹) / dt · D_j``,

    and ``RMS² = (1/P²) Σ_{j<P} |Y_j|²`` (Parseval; :func:`periodic_rms`). From rest
    (d_{−1} = 0, the run's first command): :func:`from_rest_rms`. A lightly damped loop
    (ζs = 0: undamped residual modes, or aliases of them, in the band) takes far longer than a
    run to reach the periodic steady state, whose resonant lines then dominate it: the run's
    figure is the from-rest one. The loop being linear and the dither independent of the
    noise, the total RMS is ``sqrt(noise² + dither²)`` (:func:`combined_rms`).
    """
    if not math.isclose(dither.dt, dt, rel_tol=1e-12):
        msg = f"dither sampled at dt = {dither.dt:g} s, the loop at {dt:g} s"
        raise ValueError(msg)
    cl, h = _node_loop(des, plant, kind, structural_damping, filt, dt, design_modes, node)
    if dither.n_act != cl.G_d.shape[1]:
        msg = f"dither of {dither.n_act} channels for a plant of {cl.G_d.shape[1]} actuators"
        raise ValueError(msg)
    if steps is not None:
        return _by_quantity(from_rest_rms(cl.A, cl.G_d, h, _rates(dither, int(steps))))
    period = dither.period
    d = np.fft.rfft(dither.table, axis=0)
    z = np.exp(2j * np.pi * np.arange(d.shape[0]) / period)
    rate = ((1.0 - 1.0 / z) / dt)[:, None] * d
    return _by_quantity(periodic_rms(cl.A, cl.G_d, h, rate, period))


def _rates(dither: Dither, steps: int, block: int = 1 << 14) -> Iterator[FloatArray]:
    """The dither rates r_0 … r_{steps−1} (``Dither.rate``, d_{−1} = 0) in blocks."""
    prev = np.zeros(dither.n_act)
    for k0 in range(0, steps, block):
        v = dither.table[np.arange(k0, min(steps, k0 + block)) % dither.period]
        yield np.diff(v, axis=0, prepend=prev[None, :]) / dither.dt
        prev = v[-1]


def recorded_dither_rms(des: Controller | None, plant: Plant, kind: str,
                        structural_damping: float, filt: AntiAliasFilter | None,
                        voltages: FloatArray, dt: float, design_modes: int, node: int = 6
                        ) -> dict[str, FloatArray]:
    """:func:`dither_rms` over a run from rest for a *recorded* dither: ``voltages`` (n,
    n_act) the dither voltage d_k of each step (topic ``dither``, field ``ua``), its rate
    ``(d_k − d_{k−1}) / dt`` the input (d_{−1} = 0)."""
    cl, h = _node_loop(des, plant, kind, structural_damping, filt, dt, design_modes, node)
    v = np.asarray(voltages, dtype=float)
    if v.ndim != 2 or v.shape[1] != cl.G_d.shape[1]:
        msg = f"dither of shape {v.shape} for a plant of {cl.G_d.shape[1]} actuators"
        raise ValueError(msg)
    rates = np.diff(v, axis=0, prepend=np.zeros((1, v.shape[1]))) / dt
    return _by_quantity(from_rest_rms(cl.A, cl.G_d, h, [rates]))


def combined_rms(*parts: dict[str, FloatArray]) -> dict[str, FloatArray]:
    """The RMS of a sum of independent (uncorrelated) parts, e.g. the noise's
    (:func:`predicted_rms`) and the dither's (:func:`dither_rms`): per component
    ``sqrt(Σ part²)``."""
    out: dict[str, FloatArray] = {}
    for k in parts[0]:
        sq = np.zeros_like(np.asarray(parts[0][k], dtype=float))
        for p in parts:
            sq = sq + np.asarray(p[k], dtype=float) ** 2
        out[k] = np.sqrt(sq)
    return out
