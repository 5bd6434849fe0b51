"""What the model and the design predict, in the form the identification measures.

- open loop: the pole-corrected plant with structural damping ζs (every mode at ζs, natural
  frequency |λ| of the Eq. 19 model);
- closed loop: the design's eig(Ad − Bd K) per kept mode (``Design.closed_loop_*``) and, when
  the full :class:`~blade_model.control.Design` is at hand, every pole of the compensator
  closed around the full-order plant (what a recording of the simulated loop contains);
- the estimator poles eig((I − M C) Ad);
- the plant modes above the Nyquist frequency as the sampled loop sees them (aliases: the
  identification finds them, folded, with a raised damping ratio);
- mode shapes at the sensors ``SM θ`` (the design's sensor matrix times the mode's X̂
  eigenvector, complex, unit norm) for MAC labelling;
- a Campbell diagram: modes over rotor speed, tracked by MAC.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

from blade_model.blade import Blade
from blade_model.control import Design, continuous_poles
from blade_model.designfile import DesignFile
from blade_model.plant import Plant
from blade_model.sampled_loop import closed_loop, plant_model
from blade_model.validation import blade_modes

from .progress import Progress, quiet
from .stabilization import mac
from .subspace import ComplexArray, FloatArray, normalize_shapes

__all__ = [
    "Campbell",
    "Predictions",
    "campbell",
    "predictions",
    "sensor_shapes",
]


def sensor_shapes(plant: Plant, n_modes: int | None = None) -> ComplexArray:
    """(n_sensors, n_modes) predicted mode shapes at the sensors, ``SM θ`` (unit norm)."""
    vec = plant.modes.vectors if n_modes is None else plant.modes.vectors[:, :n_modes]
    out: ComplexArray = normalize_shapes(plant.linear.SM @ vec)
    return out


@dataclasses.dataclass(frozen=True)
class Predictions:
    """Predicted modal properties of the open and the closed loop.

    Attributes:
        classes: (k,) labels of the plant modes considered (first k by frequency).
        open_frequency_hz, open_damping_ratio: (k,) open loop (pole-corrected, ζs).
        shapes: (n_sensors, k) open-loop shapes at the sensors.
        structural_damping: ζs.
        closed_classes: labels of the design's kept modes.
        closed_frequency_hz, closed_damping_ratio: design eig(Ad − Bd K) per kept mode.
        estimator_poles: (m,) continuous estimator poles (rad/s, Im ≥ 0).
        full_closed_poles: continuous poles of the compensator around the full plant
            (rad/s, Im > 0) or None (not computed from a design file).
        design_digest, blade_digest: hashes of what produced the predictions.
    """

    classes: tuple[str, ...]
    open_frequency_hz: FloatArray
    open_damping_ratio: FloatArray
    shapes: ComplexArray
    structural_damping: float
    closed_classes: tuple[str, ...]
    closed_frequency_hz: FloatArray
    closed_damping_ratio: FloatArray
    estimator_poles: ComplexArray
    full_closed_poles: ComplexArray | None
    design_digest: str
    blade_digest: str
    aliases: tuple[tuple[str, float, float, float], ...] = ()

    def alias_near(self, frequency_hz: float, damping_ratio: float, tol: float = 0.01
                   ) -> tuple[str, float] | None:
        """(class, true frequency Hz) of a plant mode above Nyquist whose sampled pole
        ``ln(exp(λ dt))/dt`` lies within ``tol`` in frequency and 30 % in ζ, if any."""
        for cls, f_true, f_a, z_a in self.aliases:
            if abs(f_a - frequency_hz) < tol * frequency_hz and abs(
                    z_a - damping_ratio) < 0.3 * z_a:
                return cls, f_true
        return None

    def open_of(self, label: str) -> tuple[float, float]:
        """(frequency Hz, ζ) of a plant mode in open loop."""
        i = self.classes.index(label)
        return float(self.open_frequency_hz[i]), float(self.open_damping_ratio[i])

    def closed_of(self, label: str) -> tuple[float, float] | None:
        """(frequency Hz, ζ) predicted in closed loop, None for a mode the design dropped."""
        if label not in self.closed_classes:
            return None
        i = self.closed_classes.index(label)
        return float(self.closed_frequency_hz[i]), float(self.closed_damping_ratio[i])

    def full_closed_near(self, frequency_hz: float, tol: float = 0.01
                         ) -> tuple[float, float] | None:
        """The full-plant closed-loop pole nearest ``frequency_hz`` (within tol), if any."""
        if self.full_closed_poles is None or not self.full_closed_poles.size:
            return None
        f = np.abs(self.full_closed_poles) / (2 * np.pi)
        j = int(np.argmin(np.abs(f - frequency_hz)))
        if abs(f[j] - frequency_hz) > tol * frequency_hz:
            return None
        s = self.full_closed_poles[j]
        return float(f[j]), float(-s.real / abs(s))


def _osc(s: ComplexArray) -> ComplexArray:
    out: ComplexArray = s[s.imag > 1e-9 * np.maximum(np.abs(s), 1e-300)]
    return out[np.argsort(np.abs(out))]


def predictions(plant: Plant, des: Design | DesignFile | None, n_modes: int = 16,
                structural_damping: float | None = None, *, full_closed_loop: bool = True
                ) -> Predictions:
    """Predictions of a design (a :class:`Design` or a loaded design file) on ``plant``.

    Args:
        plant: the plant the design was made for (rebuild it from the design's blade).
        des: the design (None: open-loop predictions only).
        n_modes: plant modes considered (labels, open-loop predictions, shapes).
        structural_damping: ζs of the simulated plant (default: the design's).
        full_closed_loop: also close the compensator around the full plant (needs a
            :class:`Design`; a few hundred states, about a second).
    """
    if structural_damping is not None:
        zs = structural_damping
    else:
        zs = 0.0 if des is None else des.params.structural_damping
    k = min(n_modes, len(plant.modes))
    modes = plant.modes.subset(slice(0, k))
    wn = modes.frequency_rad_s
    if des is None:  # no design: open-loop predictions only
        cl_classes: tuple[str, ...] = ()
        cl_f = cl_z = np.zeros(0)
        est = np.zeros(0, dtype=complex)
        ddig, bdig = "", plant.blade.digest()
    elif isinstance(des, Design):
        cl_classes = des.kept.classes
        cl_f = des.closed_loop_freq / (2 * np.pi)
        cl_z = des.closed_loop_damping
        est = des.estimator_poles
        ddig, bdig = des.digest, des.blade_digest
    else:
        cl_classes = des.classes
        cl_f = np.asarray(des.arrays["closed_loop_freq"], dtype=float) / (2 * np.pi)
        cl_z = np.asarray(des.arrays["closed_loop_damping"], dtype=float)
        ad, m, c = (np.asarray(des.arrays[n], dtype=float) for n in ("Ad", "M", "C"))
        z = np.linalg.eigvals((np.eye(ad.shape[0]) - m @ c) @ ad).astype(complex)
        est = continuous_poles(z, des.params.dt)
        ddig, bdig = des.digest, des.blade_digest
    full = None
    if full_closed_loop and isinstance(des, Design):
        pm = plant_model(plant, "linear", zs, des.params.modes, des.filter)
        acl = closed_loop(des, pm, des.params.dt).A
        full = _osc(continuous_poles(np.linalg.eigvals(acl).astype(complex), des.params.dt))
    return Predictions(
        aliases=_aliases(plant, zs, des.params.dt if des is not None else None),
        classes=modes.classes,
        open_frequency_hz=wn / (2 * np.pi),
        open_damping_ratio=np.full(k, zs),
        shapes=sensor_shapes(plant, k),
        structural_damping=zs,
        closed_classes=tuple(cl_classes),
        closed_frequency_hz=np.asarray(cl_f, dtype=float),
        closed_damping_ratio=np.asarray(cl_z, dtype=float),
        estimator_poles=_osc(np.asarray(est, dtype=complex)),
        full_closed_poles=full,
        design_digest=ddig,
        blade_digest=bdig,
    )


def _aliases(plant: Plant, zs: float, dt: float | None
             ) -> tuple[tuple[str, float, float, float], ...]:
    """Plant modes above the Nyquist frequency as the sampled loop sees them.

    A mode λ = −ζs ω + iω√(1−ζs²) sampled at dt has the discrete pole exp(λ dt), i.e. the
    apparent continuous pole ln(exp(λ dt))/dt: folded frequency, damping ratio raised by
    the fold (the real part is kept). Returns (class, true Hz, apparent Hz, apparent ζ).
    """
    if dt is None:
        return ()
    wn = plant.modes.frequency_rad_s
    out = []
    for cls, w in zip(plant.modes.classes, wn, strict=True):
        if w * dt <= np.pi or zs * w * dt > 30:  # below Nyquist, or decays within a sample
            continue
        lam = -zs * w + 1j * w * np.sqrt(1 - zs**2)
        sa = np.log(np.exp(lam * dt)) / dt
        if abs(sa.imag) < 1e-9:
            continue
        sa = complex(sa.real, abs(sa.imag))
        out.append((cls, float(w / (2 * np.pi)), float(abs(sa) / (2 * np.pi)),
                    float(-sa.real / abs(sa))))
    return tuple(out)


@dataclasses.dataclass(frozen=True)
class Campbell:
    """Natural frequencies over rotor speed, modes tracked by MAC.

    Attributes:
        omega: (n_speeds,) rotor speeds about b3 (rad/s).
        frequency_hz: (n_speeds, n_modes) tracked frequencies (column j = one mode).
        labels: (n_modes,) class labels at the last speed (the nominal one).
        track_mac: (n_speeds − 1, n_modes) MAC between consecutive speeds.
        first_labels: (n_modes,) class labels of the same tracked modes at the first speed
            (differ from ``labels`` where modes veer and swap character).
    """

    omega: FloatArray
    frequency_hz: FloatArray
    labels: tuple[str, ...]
    track_mac: FloatArray
    first_labels: tuple[str, ...] = ()


def campbell(blade: Blade, omegas: Sequence[float] | FloatArray, n_modes: int = 10,
             elements: int | None = None, progress: Progress = quiet) -> Campbell:
    """Modes of ``blade`` at each rotor speed, tracked from speed to speed by MAC.

    Consecutive speeds are paired by the assignment maximizing the MAC of the X̂ eigenvectors
    (more modes are computed than tracked so that a mode crossing the cut-off is kept).
    """
    n_el = blade.elements if elements is None else elements
    extra = n_modes + 4
    om = np.asarray(omegas, dtype=float)
    freq = np.full((om.size, n_modes), np.nan)
    macs = np.full((max(om.size - 1, 0), n_modes), np.nan)
    prev_vec: ComplexArray | None = None
    idx = np.arange(n_modes)
    labels: tuple[str, ...] = ()
    first: tuple[str, ...] = ()
    for j, w in enumerate(om):
        progress("Campbell diagram", j / om.size)
        md = blade_modes(blade, n_el, float(w), 0.0, count=extra)
        vec = md.vectors
        if prev_vec is None:
            idx = np.arange(n_modes)
        else:
            m = mac(prev_vec, vec)  # (n_modes, extra)
            rows, cols = linear_sum_assignment(-m)
            new_idx = np.empty(n_modes, dtype=int)
            new_idx[rows] = cols
            macs[j - 1] = m[rows, cols]
            idx = new_idx
        freq[j] = md.frequency_hz[idx]
        prev_vec = vec[:, idx]
        labels = tuple(md.classes[i] for i in idx)
        if j == 0:
            first = labels
    progress("Campbell diagram", 1.0)
    return Campbell(om, freq, labels, macs, first)
