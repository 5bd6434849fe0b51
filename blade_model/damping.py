"""Structural damping: Kelvin–Voigt (stiffness-proportional) strain-rate damping.

The paper's model (Eqs. 1-11, 15) has no structural damping. We add the simplest physically
meaningful one, a viscous stress proportional to the rate of the *elastic* strain: the
cross-section carries, besides the elastic resultants σ = (F, M) of Eq. (10), the viscous
resultants

    σ_v = μs K ε̇_e = μs σ̇        (K = [[R, S], [Sᵀ, T]]⁻¹, ε_e = (γ, κ) − (γa, κa)),

with one time constant μs (s). The strains (γ, κ) stay those of Eq. (10) (the compatibility
equations f3, f4 of Eq. 15 are untouched); the equilibrium equations f1, f2 (Eqs. 1-2) are
linear in the stress resultants at given strains, so the viscous part adds, per element n,

    f1 += F_v' + κ̃ F̄_v
    f2 += M_v' + κ̃ M̄_v + (ẽ1 + γ̃) F̄_v                 (Eq. 15 with σ → σ + σ_v)

with the nodal σ_v = μs dσ̂/dt barred and differenced as in Eqs. (13), (16). Actuation
strains are not damped (σ_v is zero while the actuators strain a force-free blade), the
steady state is unchanged (σ̇ = 0) and the damping dissipates power ``σ_v · ε̇_e =
μs σ̇ᵀ R σ̇ ≥ 0`` at every frequency.

Which modes get which damping ratio. For a linear elastic structure the stiffness-
proportional law gives ``ζᵢ = μs ωᵢ / 2`` times the share of the mode's potential energy
that is elastic strain energy; geometric stiffness (the centrifugal stiffening of a rotating
blade) is not damped. So ζ grows with frequency and is lower for centrifugally stiffened
modes. :func:`tune` chooses μs so that a reference mode (default the lowest) gets exactly
ζs, from the eigenvalues of the damped linearization; :func:`damping_ratios` lists what every
mode then gets. The stiff extension/shear modes (10⁵-10⁸ rad/s for nearly rigid sections)
become overdamped (ζ ≫ 1): physically right for a viscous law and harmless for the implicit
integrator.

Relation to the linear modal plant. :func:`blade_model.modal.modal_blocks` applies one ratio
ζs to every kept mode after pole correction. With this model both plants agree on the
reference mode; the other modes of the nonlinear (and of the damped full linear,
:func:`damped_linear_model`) plant have the ratios :func:`damping_ratios` reports instead
of ζs. The alternative that makes the nonlinear plant's linearization *equal* the linear
modal plant's (every mode at ζs, pole-corrected) is
:class:`blade_model.nonlinear.LinearCorrection`; the sim loop's nonlinear plant uses that.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from .fe import Assembler, Discretization
from .linear import LinearModel
from .modal import Modes, compute_modes
from .so3 import tilde

FloatArray = NDArray[np.float64]

__all__ = [
    "StructuralDamping",
    "damped_linear_model",
    "damping_jacobian_rate",
    "damping_ratios",
    "tune",
]


@dataclasses.dataclass(frozen=True)
class StructuralDamping:
    """Rayleigh-like damping: Kelvin–Voigt strain rate (β) plus relative velocity (α).

    Attributes:
        time_constant: β = μs (s) ≥ 0 of the viscous resultants ``σ_v = μs σ̇``.
        mass_coefficient: α (1/s) ≥ 0 of the distributed force and moment
            ``−α (P − P_ref, H − H_ref)`` (Eq. 11 momenta of the deviation of (V, Ω) from
            the reference state's).
        reference: (N+1, 12) nodal values whose (V̂, Ω̂) are "at rest" for the α term (the
            steady state; the plants fill it in when None).
        anchors: labels of the modes it was tuned on (empty if given directly).
        anchor_zeta: their damping ratios.
    """

    time_constant: float = 0.0
    mass_coefficient: float = 0.0
    reference: FloatArray | None = dataclasses.field(default=None, repr=False, compare=False)
    anchors: tuple[str, ...] = ()
    anchor_zeta: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        for name in ("time_constant", "mass_coefficient"):
            v = getattr(self, name)
            if not np.isfinite(v) or v < 0:
                msg = f"damping {name} must be finite and >= 0, got {v}"
                raise ValueError(msg)

    @property
    def enabled(self) -> bool:
        """Whether any structural damping term is set."""
        return self.time_constant > 0 or self.mass_coefficient > 0

    def with_reference(self, nodal: FloatArray) -> StructuralDamping:
        """A copy whose α term is measured from ``nodal`` (N+1, 12) if none is set."""
        if self.reference is not None:
            return self
        return dataclasses.replace(self, reference=np.array(nodal, dtype=float))


NONE = StructuralDamping(0.0)


def element_blocks_rate(disc: Discretization, gamma: FloatArray,
                        kappa: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(N, 12, 6) ∂fⁿ/∂σ_vⁿ (left node) and ∂fⁿ/∂σ_vⁿ⁺¹ (right node) of the viscous terms.

    Per element the equilibrium operator on a nodal resultant pair is
    ``L σ = σ' + [[κ̃, 0], [ẽ1 + γ̃, κ̃]] σ̄`` on rows f1, f2 (zero on f3, f4).
    """
    n = disc.n_elements
    op = np.zeros((n, 6, 6))
    kt = tilde(kappa)
    op[:, 0:3, 0:3] = kt
    op[:, 3:6, 0:3] = tilde(gamma + np.array([1.0, 0.0, 0.0]))
    op[:, 3:6, 3:6] = kt
    eye = np.eye(6)[None] / disc.dl[:, None, None]
    left = np.zeros((n, 12, 6))
    right = np.zeros((n, 12, 6))
    left[:, 0:6] = 0.5 * op - eye
    right[:, 0:6] = 0.5 * op + eye
    return left, right


def element_blocks_state(disc: Discretization, sigma_v_bar: FloatArray) -> FloatArray:
    """(N, 12, 6) ∂fⁿ/∂σ̄ⁿ of the viscous terms through the strains' dependence on σ̄ (Eq. 10).

    ``κ̃ F_v = −F̃_v κ``, ``κ̃ M_v = −M̃_v κ``, ``γ̃ F_v = −F̃_v γ`` and ``(γ, κ) = K⁻¹ σ̄ + …``.
    Multiply by ½ for a node's share.
    """
    n = disc.n_elements
    d = np.zeros((n, 12, 6))
    ft = tilde(sigma_v_bar[:, 0:3])
    mt = tilde(sigma_v_bar[:, 3:6])
    d[:, 0:3, 3:6] = -ft
    d[:, 3:6, 0:3] = -ft
    d[:, 3:6, 3:6] = -mt
    out: FloatArray = d @ disc.flexibility
    return out


def damping_jacobian_rate(disc: Discretization, xn: FloatArray, ua: FloatArray,
                          damping: StructuralDamping) -> sp.csc_matrix:
    """(12N, 12N) sparse ∂(Kelvin–Voigt terms)/∂ẋ at nodal values ``xn``.

    At a steady state (σ̇ = 0) this is the Kelvin–Voigt part's only change to the
    linearization of Eq. (15): ``J_Ẋ → J_Ẋ + μs ∂(L σ̇)/∂σ̇``.
    """
    from .fe import element_state

    st = element_state(disc, xn, ua)
    left, right = element_blocks_rate(disc, np.asarray(st.gamma), np.asarray(st.kappa))
    n = disc.n_elements
    mu = damping.time_constant
    full_l = np.zeros((n, 12, 12))
    full_r = np.zeros((n, 12, 12))
    full_l[:, :, 0:6] = mu * left
    full_r[:, :, 0:6] = mu * right
    return Assembler.for_disc(disc).matrix(full_l, full_r)


def mass_blocks(disc: Discretization, alpha: float) -> FloatArray:
    """(N, 12, 12) ∂fⁿ/∂X̂ⁿ (= ∂fⁿ/∂X̂ⁿ⁺¹) of the α term ``−α M (v̄ − v̄_ref)`` (rows f1, f2)."""
    n = disc.n_elements
    out = np.zeros((n, 12, 12))
    out[:, 0:6, 6:12] = -0.5 * alpha * disc.mass
    return out


def damping_jacobian_state(disc: Discretization, damping: StructuralDamping) -> sp.csc_matrix:
    """(12N, 12N) sparse ∂(α term)/∂x (constant)."""
    blk = mass_blocks(disc, damping.mass_coefficient)
    return Assembler.for_disc(disc).matrix(blk, blk)


def damped_linear_model(lin: LinearModel, damping: StructuralDamping) -> LinearModel:
    """The linearization (Eq. 19) of the damped equations about ``lin.steady``.

    The Kelvin–Voigt part changes J_Ẋ only (its terms vanish with σ̇, and so does their
    x-derivative); the α part adds its constant ∂/∂x to J_X (measured from the steady state).
    A dead tip load's tip values are prescribed resultants, so carry no viscous term.
    """
    if not damping.enabled:
        return lin
    ss = lin.steady
    jxd = lin.JXdot
    jx = lin.JX
    if damping.time_constant > 0:
        jxd = sp.csc_matrix(jxd + damping_jacobian_rate(ss.disc, ss.nodal, ss.ua, damping))
    if damping.mass_coefficient > 0:
        jx = sp.csc_matrix(jx + damping_jacobian_state(ss.disc, damping))
    return dataclasses.replace(lin, JX=jx, JXdot=jxd)


def damping_ratios(lin: LinearModel, damping: StructuralDamping,
                   count: int | None = None) -> Modes:
    """Oscillatory modes (sorted by |λ|) of the damped linearization;
    ``.damping_ratio`` is what each mode gets."""
    return compute_modes(damped_linear_model(lin, damping), count, sparse=False)


def tune(lin: LinearModel, zeta: float, anchors: tuple[int | str, ...] = (0,), *,
         tol: float = 1e-6, max_iter: int = 20) -> StructuralDamping:
    """Damping coefficients giving the anchor modes the damping ratio ζ exactly.

    One anchor: Kelvin–Voigt only (β = μs; α = 0). Two anchors: Rayleigh-like, α and β
    (both must come out ≥ 0). The ratios are computed from the eigenvalues of the damped
    linearization (:func:`damping_ratios`), starting from the elastic estimates
    (ζ ≈ βω/2, ζ ≈ α/(2ω)) and corrected by a secant/Newton iteration on ζ(α, β); geometric
    (centrifugal) stiffness is not damped by β, which is why the estimate needs correcting.

    Args:
        lin: undamped linearization (Eq. 19) about the operating point.
        zeta: target damping ratio (0 ≤ ζ < 1).
        anchors: mode indices in frequency order, or class labels ('bf1', 'tors1', ...).
        tol: relative tolerance on ζ.
        max_iter: iterations.
    """
    if not 0.0 <= zeta < 1.0:
        msg = f"damping ratio must be in [0, 1), got {zeta}"
        raise ValueError(msg)
    if len(anchors) not in (1, 2):
        msg = f"give one or two anchor modes, got {len(anchors)}"
        raise ValueError(msg)
    base = compute_modes(lin, sparse=False)
    idx = [base.index_of(a) if isinstance(a, str) else int(a) for a in anchors]
    labels = tuple(base.classes[i] for i in idx)
    lam0 = base.eigenvalues[idx]
    omega = np.abs(lam0)
    ref = lin.steady.nodal
    if zeta == 0.0:
        return StructuralDamping(0.0, 0.0, ref, labels, tuple(0.0 for _ in idx))

    def zetas(alpha: float, beta: float) -> FloatArray:
        modes = damping_ratios(lin, StructuralDamping(beta, alpha, ref))
        k = [int(np.argmin(np.abs(modes.eigenvalues - lam))) for lam in lam0]
        return np.asarray(modes.damping_ratio[k], dtype=float)

    # sensitivities ∂ζ/∂α, ∂ζ/∂β from one small evaluation each (ζ is nearly linear)
    a0 = 2.0 * zeta * float(omega.min())
    b0 = 2.0 * zeta / float(omega.max())
    sens_a = zetas(a0, 0.0) / a0
    sens_b = zetas(0.0, b0) / b0
    target = np.full(len(idx), zeta)
    if len(idx) == 1:
        coef = np.array([0.0, zeta / sens_b[0]])
        jac = np.array([[0.0, sens_b[0]]])
    else:
        jac = np.column_stack([sens_a, sens_b])
        coef = np.linalg.solve(jac, target)
    if np.any(coef < 0):
        msg = (f"no non-negative Rayleigh coefficients put zeta = {zeta} on modes "
               f"{', '.join(labels)} (alpha = {coef[0]:.3g}, beta = {coef[1]:.3g})")
        raise ValueError(msg)
    z = zetas(*coef)
    for _ in range(max_iter):
        if np.all(np.abs(z - zeta) <= tol * zeta):
            break
        if len(idx) == 1:
            coef[1] *= zeta / z[0]
        else:
            coef = coef + np.linalg.solve(jac, target - z)
            coef = np.maximum(coef, 0.0)
        z = zetas(*coef)
    return StructuralDamping(float(coef[1]), float(coef[0]), ref, labels,
                             tuple(float(v) for v in z))
