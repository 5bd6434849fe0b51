"""Eigen-analysis, mode classification and the real modal form (paper Section 2.2.2, Eq. 20).

Eigenvalues of ``A = -J_Ẋ⁻¹ J_X`` come in conjugate pairs ``λ = σ ± iω_d``. A mode is one
pair (the member with ω_d > 0); its natural frequency is ``|λ|`` and its damping ratio
``ζ = -σ/|λ|`` (negative = positively damped pole). Eigenvectors are normalized to unit
energy ``½ Σ Δl (σ̄ᴴ [[R,S],[Sᵀ,T]] σ̄ + v̄ᴴ [[μΔ,−μξ̃],[μξ̃,I]] v̄) = 1 J`` (σ̄ = (F̄, M̄),
v̄ = (V̄, Ω̄) of the perturbation), so modal coordinates are in √J.

Classes follow the paper: bf (flap bending, b3 displacement), bc (chord bending, b2), tors
(torsion), ext (extension), decided by which group of generalized strains holds most of the
mode's strain energy (bf: M2 and shear F3; bc: M3 and shear F2; tors: M1; ext: F1); they are
numbered by frequency within each class (bf1, bf2, ..., bc1, ...).
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from typing import Any

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

from .fe import Discretization, nodal_values
from .kinematics import ReferenceLine, reference_line
from .linear import LinearModel, StateSpace
from .steady import SteadyState

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]

CLASS_OF_STRAIN = ("ext", "bc", "bf", "tors", "bf", "bc")  # F1 F2 F3 M1 M2 M3
CLASS_NAMES = ("bf", "bc", "tors", "ext")
# Elements above which :func:`compute_modes` with a mode count uses shift-invert Arnoldi
# (bench_core: at N = 50 the dense two-sided eig takes ~0.9 s, Arnoldi for 20 modes ~0.02 s).
DENSE_EIG_LIMIT = 20


@dataclasses.dataclass(frozen=True)
class Modes:
    """A set of modes sorted by natural frequency.

    Attributes:
        eigenvalues: (m,) λ with Im λ > 0 (uncorrected).
        vectors: (12N, m) right eigenvectors, unit modal energy.
        left: (12N, m) left eigenvectors with ψᴴθ = 1 (None from the sparse solver).
        classes: mode labels (bf1, bc1, tors1, ...).
        strain_energy: (m, 4) strain-energy fractions in (bf, bc, tors, ext).
    """

    eigenvalues: ComplexArray
    vectors: ComplexArray
    left: ComplexArray | None
    classes: tuple[str, ...]
    strain_energy: FloatArray

    @property
    def frequency_rad_s(self) -> FloatArray:
        """Natural frequencies (rad/s) of the modes, |λ|."""
        out: FloatArray = np.abs(self.eigenvalues)
        return out

    @property
    def frequency_hz(self) -> FloatArray:
        """Natural frequencies (Hz) of the modes."""
        return self.frequency_rad_s / (2 * np.pi)

    @property
    def damping_ratio(self) -> FloatArray:
        """Damping ratios of the modes, −Re λ / |λ|."""
        out: FloatArray = -self.eigenvalues.real / np.abs(self.eigenvalues)
        return out

    def __len__(self) -> int:
        return int(self.eigenvalues.shape[0])

    def subset(self, idx: slice | NDArray[np.intp] | list[int]) -> Modes:
        """The modes at ``idx`` (classes keep their original numbering)."""
        return Modes(
            self.eigenvalues[idx],
            self.vectors[:, idx],
            None if self.left is None else self.left[:, idx],
            tuple(np.asarray(self.classes, dtype=object)[idx].tolist()),
            self.strain_energy[idx],
        )

    def index_of(self, label: str) -> int:
        """Position of the mode labelled ``label`` (e.g. 'bf1')."""
        try:
            return self.classes.index(label)
        except ValueError:
            msg = f"no mode {label!r} among {', '.join(self.classes)}"
            raise KeyError(msg) from None


def _element_perturbations(disc: Discretization, vecs: ComplexArray) -> ComplexArray:
    """(m, N, 12) barred element values of perturbation vectors (zero boundary values)."""
    out = []
    zero = np.zeros(6)
    for k in range(vecs.shape[1]):
        xn = nodal_values(disc, vecs[:, k], zero, zero)
        out.append(0.5 * (xn[1:] + xn[:-1]))
    return np.stack(out)


def energy_terms(disc: Discretization, vecs: ComplexArray) -> tuple[FloatArray, FloatArray]:
    """Per mode: strain energy per strain component (m, 6) and kinetic energy (m,)."""
    bar = _element_perturbations(disc, vecs)
    sig = bar[..., 0:6]
    vel = bar[..., 6:12]
    cs = np.einsum("nij,mnj->mni", disc.flexibility, sig)
    mv = np.einsum("nij,mnj->mni", disc.mass, vel)
    strain = 0.5 * np.einsum("n,mni->mi", disc.dl, (np.conj(sig) * cs).real)
    kinetic = 0.5 * np.einsum("n,mn->m", disc.dl, np.sum((np.conj(vel) * mv).real, axis=-1))
    return strain, kinetic


def classify(disc: Discretization, vecs: ComplexArray) -> tuple[tuple[str, ...], FloatArray]:
    """Class labels (numbered in the given order) and strain-energy fractions (m, 4)."""
    strain, _ = energy_terms(disc, vecs)
    groups = np.zeros((strain.shape[0], len(CLASS_NAMES)))
    for comp, cls in enumerate(CLASS_OF_STRAIN):
        groups[:, CLASS_NAMES.index(cls)] += strain[:, comp]
    total = groups.sum(axis=1, keepdims=True)
    frac = groups / np.where(total > 0, total, 1.0)
    counts: Counter[str] = Counter()
    labels = []
    for row in frac:
        cls = CLASS_NAMES[int(np.argmax(row))]
        counts[cls] += 1
        labels.append(f"{cls}{counts[cls]}")
    return tuple(labels), frac


def _normalize(disc: Discretization, vecs: ComplexArray) -> ComplexArray:
    strain, kinetic = energy_terms(disc, vecs)
    energy = strain.sum(axis=1) + kinetic
    vecs = vecs / np.sqrt(energy)[None, :]
    # phase: make the largest component real and positive (deterministic real form)
    big = np.argmax(np.abs(vecs), axis=0)
    phase = vecs[big, np.arange(vecs.shape[1])]
    out: ComplexArray = vecs * (np.abs(phase) / phase)[None, :]
    return out


def _build(disc: Discretization, lam: ComplexArray, right: ComplexArray,
           left: ComplexArray | None, count: int | None) -> Modes:
    scale = np.maximum(np.abs(lam), 1e-300)
    keep = lam.imag > 1e-9 * scale
    lam, right = lam[keep], right[:, keep]
    left = None if left is None else left[:, keep]
    order = np.argsort(np.abs(lam), kind="stable")
    if count is not None:
        order = order[:count]
    lam, right = lam[order], right[:, order]
    right = _normalize(disc, right)
    if left is not None:
        left = left[:, order]
        left = left / np.conj(np.sum(np.conj(left) * right, axis=0))[None, :]
    classes, frac = classify(disc, right)
    return Modes(lam, right, left, classes, frac)


def compute_modes(lin: LinearModel, count: int | None = None, *,
                  sparse: bool | None = None, sigma: float = 0.0) -> Modes:
    """Modes of the linearized blade (uncorrected eigenvalues of Eq. 19's X̂ block).

    Args:
        lin: the linear model.
        count: number of lowest modes to return (default: all).
        sparse: use shift-invert Arnoldi (scipy ``eigs``) around ``sigma``; default for
            large models when ``count`` is given. The dense path also returns left vectors.
        sigma: real shift for the sparse path (rad/s).
    """
    disc = lin.steady.disc
    n = lin.n_x
    use_sparse = (count is not None and disc.n_elements > DENSE_EIG_LIMIT) if sparse is None \
        else sparse
    if use_sparse and count is not None and 2 * count + 2 < n:
        lu = spla.splu(sp.csc_matrix(lin.JX + sigma * lin.JXdot))
        jxd = lin.JXdot

        def matvec(v: NDArray[Any]) -> NDArray[Any]:
            out: NDArray[Any] = -lu.solve(np.asarray(jxd @ v))
            return out

        op = spla.LinearOperator((n, n), matvec=matvec, dtype=float)
        k = min(2 * count + 4, n - 2)
        # A fixed start vector: scipy's default is a fresh OS-entropy random one, which made
        # the result (and, for an unlucky vector, ARPACK's convergence within its default
        # 10 n iterations) differ from run to run.
        v0 = np.random.default_rng(0).uniform(-1.0, 1.0, n)
        nu, vecs = spla.eigs(op, k=k, which="LM", tol=1e-12, v0=v0)
        lam = sigma + 1.0 / nu
        return _build(disc, lam, vecs, None, count)
    lam, vl, vr = _two_sided_eig(lin)
    return _build(disc, lam, vr, vl, count)


def _two_sided_eig(lin: LinearModel) -> tuple[ComplexArray, ComplexArray, ComplexArray]:
    """Dense eigen-decomposition of A = -J_Ẋ⁻¹ J_X accurate at both ends of the spectrum.

    The spectrum spans many decades (nearly rigid extension/shear and tiny rotary inertia put
    modes at 1e8 rad/s next to bending at 2 rad/s), and a dense eigen-solver's error is
    absolute, ~ε‖A‖: the low modes' damping ratios would carry ~1e-10 of pure round-off.
    So the upper part of the spectrum comes from A, the lower part from A⁻¹ = -J_X⁻¹ J_Ẋ
    (same eigenvectors, eigenvalues 1/λ), split at the widest gap near the geometric mean.
    """
    jx, jxd = lin.JX.toarray(), lin.JXdot.toarray()
    lam, vl, vr = sla.eig(-sla.solve(jxd, jx), left=True, right=True)
    try:
        a_inv = -sla.solve(jx, jxd)
    except (sla.LinAlgError, ValueError):
        return lam, vl, vr
    nu, vl_i, vr_i = sla.eig(a_inv, left=True, right=True)
    with np.errstate(divide="ignore"):
        lam_i = 1.0 / nu
    mag = np.sort(np.abs(lam))
    if mag[0] <= 0 or not np.all(np.isfinite(lam_i)):
        return lam, vl, vr
    logs = np.log(mag)
    centre = 0.5 * (logs[0] + logs[-1])
    gaps = np.diff(logs)
    mids = 0.5 * (logs[1:] + logs[:-1])
    window = np.abs(mids - centre) < np.log(10.0)
    if not np.any(window):
        return lam, vl, vr
    k = int(np.argmax(np.where(window, gaps, -1.0)))
    threshold = np.exp(mids[k])
    low = np.abs(lam_i) < threshold
    high = np.abs(lam) >= threshold
    if int(low.sum() + high.sum()) != lam.shape[0]:
        return lam, vl, vr
    return (np.concatenate([lam_i[low], lam[high]]),
            np.hstack([vl_i[:, low], vl[:, high]]),
            np.hstack([vr_i[:, low], vr[:, high]]))


@dataclasses.dataclass(frozen=True)
class ModalModel:
    """Real modal form of Eq. (19) truncated to n modes plus the ua states (Eq. 20).

    State ``[z; ua]`` with z = (z₁₁, z₁₂, …, zₙ₁, zₙ₂) and ``X̂ ≈ Θ_R z``; for mode i the
    block of A is ``[[σᵢ, ωᵢ], [−ωᵢ, σᵢ]]``. Inputs ``[u̇a; w]``, output us.

    Attributes:
        system: the reduced state space.
        modes: the kept modes (uncorrected eigenvalues).
        basis: (12N, 2n) Θ_R = [Re θ₁, Im θ₁, …].
        projector: (2n, 12N) W with W Θ_R = I (from the left eigenvectors).
        pole_correction: real parts were replaced (Section 3.2).
        structural_damping: modal damping ratio ζs applied after pole correction.
    """

    system: StateSpace
    modes: Modes
    basis: FloatArray
    projector: FloatArray
    pole_correction: bool
    structural_damping: float

    @property
    def n_modes(self) -> int:
        """Number of kept modes."""
        return len(self.modes)

    @property
    def eigenvalues(self) -> ComplexArray:
        """Eigenvalues of the (corrected) modal blocks, Im > 0."""
        blocks = self.system.A[: 2 * self.n_modes, : 2 * self.n_modes]
        idx = 2 * np.arange(self.n_modes)
        out: ComplexArray = blocks[idx, idx] + 1j * blocks[idx, idx + 1]
        return out


def real_modal_basis(modes: Modes) -> tuple[FloatArray, FloatArray]:
    """Θ_R (12N, 2n) and W (2n, 12N) with W Θ_R = I, from right and left eigenvectors."""
    if modes.left is None:
        msg = "real modal form needs left eigenvectors (use the dense eigen-solver)"
        raise ValueError(msg)
    n = len(modes)
    basis = np.empty((modes.vectors.shape[0], 2 * n))
    basis[:, 0::2] = modes.vectors.real
    basis[:, 1::2] = modes.vectors.imag
    psi_h = np.conj(modes.left).T  # (n, 12N)
    proj = np.empty((2 * n, modes.vectors.shape[0]))
    proj[0::2] = 2 * psi_h.real
    proj[1::2] = -2 * psi_h.imag
    return basis, proj


def modal_blocks(eigenvalues: ComplexArray, *, pole_correction: bool,
                 structural_damping: float = 0.0) -> FloatArray:
    """Block-diagonal ``[[σ, ω], [−ω, σ]]`` per mode (Eq. 20).

    With ``pole_correction`` the real parts are set to zero (Section 3.2) and then, if
    ``structural_damping`` ζs > 0, every mode gets ``σ = −ζs |λ|``, ``ω = |λ| √(1 − ζs²)``.
    """
    n = eigenvalues.shape[0]
    sig, om = eigenvalues.real.copy(), eigenvalues.imag.copy()
    if pole_correction:
        wn = np.abs(eigenvalues)
        sig = -structural_damping * wn
        om = wn * np.sqrt(1.0 - structural_damping**2)
    elif structural_damping:
        msg = "structural damping is applied after pole correction; enable pole_correction"
        raise ValueError(msg)
    a = np.zeros((2 * n, 2 * n))
    i = 2 * np.arange(n)
    a[i, i] = sig
    a[i + 1, i + 1] = sig
    a[i, i + 1] = om
    a[i + 1, i] = -om
    return a


def modal_correction(lin: LinearModel, *, structural_damping: float = 0.0) -> FloatArray:
    """(12N, 12N) K such that ``ẋ = (A + K) x`` has the pole-corrected spectrum of Eq. 20.

    ``A + K = Θ_R blocks(λ, corrected, ζs) W`` over *all* modes, i.e. every pole moved onto
    the imaginary axis at its own |λ| (Section 3.2: the discretized intrinsic equations'
    damping errors, ζ from −1.4e-3 to +1.5e-3 on the ATR) and then, with ``structural_damping``
    ζs > 0, to ``σ = −ζs |λ|`` — the full-order linear plant of the sim loop. Added to the
    nonlinear equations as ``R − J_Ẋ K (x − x_ss)`` (:class:`blade_model.nonlinear.BladeProblem`
    ``correction``) it gives the nonlinear plant exactly that linearization at the steady
    state. Needs a complete set of oscillatory modes (dense eigen-solve, left vectors).
    """
    modes = compute_modes(lin, sparse=False)
    if 2 * len(modes) != lin.n_x:
        msg = (f"modal correction needs {lin.n_x // 2} oscillatory modes, the linearization "
               f"has {len(modes)} (real eigenvalues: rigid or overdamped directions)")
        raise ValueError(msg)
    basis, proj = real_modal_basis(modes)
    lam = modes.eigenvalues
    delta = (modal_blocks(lam, pole_correction=True, structural_damping=structural_damping)
             - modal_blocks(lam, pole_correction=False))
    k: FloatArray = basis @ delta @ proj
    return k


def modal_reduction(lin: LinearModel, modes: Modes, *, pole_correction: bool = True,
                    structural_damping: float = 0.0) -> ModalModel:
    """Reduce Eq. (19) to the given modes plus the ua states, in real modal form (Eq. 20)."""
    basis, proj = real_modal_basis(modes)
    b_ua, b_uad, b_w = lin.input_matrices()
    n2, na, nw = 2 * len(modes), lin.n_actuators, b_w.shape[1]
    a = np.zeros((n2 + na, n2 + na))
    a[:n2, :n2] = modal_blocks(modes.eigenvalues, pole_correction=pole_correction,
                               structural_damping=structural_damping)
    a[:n2, n2:] = proj @ b_ua
    b = np.zeros((n2 + na, na + nw))
    b[:n2, :na] = proj @ b_uad
    b[:n2, na:] = proj @ b_w
    b[n2:, :na] = np.eye(na)
    c = np.hstack([lin.SM @ basis, lin.SA])
    return ModalModel(StateSpace(a, b, c), modes, basis, proj, pole_correction,
                      structural_damping)


def mode_reference_line(steady: SteadyState, vector: ComplexArray, amplitude: float,
                        phase: float = 0.0) -> ReferenceLine:
    """Deformed reference line of the steady state plus ``amplitude · Re(e^{iφ} θ)``.

    The mode's strain perturbation ``δ(γ, κ) = [[R, S], [Sᵀ, T]] δ(F̄, M̄)`` is added to the
    steady strains and integrated with Eqs. (4)-(5) (paper Fig. 6). ``vector`` is a (12N,)
    eigenvector (unit modal energy, so ``amplitude`` is in √J).
    """
    disc = steady.disc
    bar = _element_perturbations(disc, vector[:, None])[0]
    d_strain = np.einsum("nij,nj->ni", disc.flexibility, bar[:, 0:6])
    d_strain = (amplitude * np.exp(1j * phase) * d_strain).real
    st = steady.elements
    gamma = np.asarray(st.gamma) + d_strain[:, 0:3]
    kappa = np.asarray(st.kappa) + d_strain[:, 3:6]
    return reference_line(disc.s, disc.dl, gamma, kappa)
