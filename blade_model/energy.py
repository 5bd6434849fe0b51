"""Energy and momentum of nodal values: kinetic and strain energy (Eqs. 10-11), the deformed
line (Eqs. 4-5), the angular momentum about the root and the Jacobi integral.

:func:`energy` gives kinetic + strain energy (Eqs. 10-11, element-barred values, Eq. 16). A
root driven at constant ω does work on the blade, so T + U is not conserved in rotation; the
conserved quantity (v = 0) is :func:`jacobi_integral`, ``T + U − ω·h``. The discretized
equations themselves are not conservative: their linearization has damping errors of both
signs (the paper's Section 3.2; ATR at 12 elements: ζ from −1.4e-3 to +1.5e-3, e.g. bf3 at
394 rad/s −6.8e-5, shrinking ~1/N²). Numerical dissipation out-damps the negative ones only
where it is strong enough: ρ∞ = 0.5 at Δt = 1 ms does, ρ∞ = 0.9 (dissipation ~1e-6 per step
at ωΔt = 0.4) does not and the energy of an undamped rotating ATR grows. The remedy is the
paper's own, carried into the nonlinear equations:
:class:`blade_model.nonlinear.LinearCorrection` (pole correction; then ρ∞ = 0.9 and 0.5 lose
energy and ρ∞ = 1 keeps it; ``bench_timeint`` part 4).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .blade import Motion
from .fe import Discretization, element_state
from .kinematics import ReferenceLine, reference_line
from .so3 import expm_so3

FloatArray = NDArray[np.float64]

__all__ = ["angular_momentum", "deformed_line", "energy", "jacobi_integral"]


def energy(disc: Discretization, xn: FloatArray,
           reference: FloatArray | None = None) -> tuple[float, float]:
    """Kinetic and strain energy (J) of nodal values ``xn`` (N+1, 12).

    ``T = ½ Σ Δl v̄ᵀ [[μΔ, −μξ̃], [μξ̃, I]] v̄`` (Eq. 11), ``U = ½ Σ Δl σ̄ᵀ [[R, S], [Sᵀ, T]] σ̄``
    (Eq. 10, elastic strain energy), barred element values (Eq. 16), as in the modal energy
    norm of :mod:`blade_model.modal`. With ``reference`` (a steady state's nodal values) the
    energy of the deviation ``xn − reference`` (the free-vibration energy).
    """
    d = xn if reference is None else xn - reference
    bar = 0.5 * (d[1:] + d[:-1])
    sig, vel = bar[:, 0:6], bar[:, 6:12]
    u = 0.5 * float(np.einsum("n,ni,nij,nj->", disc.dl, sig, disc.flexibility, sig))
    t = 0.5 * float(np.einsum("n,ni,nij,nj->", disc.dl, vel, disc.mass, vel))
    return t, u


def deformed_line(disc: Discretization, xn: FloatArray,
                  ua: FloatArray | None = None) -> ReferenceLine:
    """Displacement and rotation along the span (Eqs. 4-5) of nodal values ``xn``."""
    st = element_state(disc, xn, np.zeros(disc.n_actuators) if ua is None else ua)
    return reference_line(disc.s, disc.dl, np.asarray(st.gamma), np.asarray(st.kappa))


def angular_momentum(disc: Discretization, xn: FloatArray,
                     ua: FloatArray | None = None) -> FloatArray:
    """(3,) angular momentum about the root, b frame: ``Σ Δl (r × Cᵀ P̄ + Cᵀ H̄)``.

    Midpoint rule per element: r and C at the element centre from Eqs. (4)-(5).
    """
    ua_ = np.zeros(disc.n_actuators) if ua is None else ua
    st = element_state(disc, xn, ua_)
    kap = np.asarray(st.kappa)
    line = reference_line(disc.s, disc.dl, np.asarray(st.gamma), kap)
    c_mid = expm_so3(-0.5 * kap * disc.dl[:, None]) @ line.rotation[:-1]
    r_mid = 0.5 * (line.position[1:] + line.position[:-1])
    p_b = np.einsum("nji,nj->ni", c_mid, np.asarray(st.P))
    h_b = np.einsum("nji,nj->ni", c_mid, np.asarray(st.H))
    return np.asarray(np.sum(disc.dl[:, None] * (np.cross(r_mid, p_b) + h_b), axis=0))


def jacobi_integral(disc: Discretization, xn: FloatArray, motion: Motion,
                    ua: FloatArray | None = None) -> float:
    """``T + U − ω·h`` (J): the conserved energy of a blade whose root spins at constant ω
    about a fixed axis through the root (v = 0).

    With the root driven, kinetic + strain energy alone is not conserved: the drive does the
    work ``ω · dh/dt``. (Recovered positions make it conserved only to the spatial
    discretization's accuracy.)
    """
    t, u = energy(disc, xn)
    return t + u - float(motion.angular_velocity @ angular_momentum(disc, xn, ua))
