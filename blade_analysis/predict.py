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
- the loop that ran (:func:`loop_model`): every pole of the sampled closed loop of the plant
  that was simulated (its kind and ζs; plant + sensor filter + estimator + controller, from
  :mod:`blade_model.sampled_loop`), each labelled physical mode or estimator pole, with its
  shape at the sensors for MAC pairing (:func:`pair_modes`);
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
from blade_model.sampled_loop import Controller, loop_system, plant_model
from blade_model.validation import blade_modes

from .progress import Progress, quiet
from .stabilization import IdentifiedMode, StabilityCriteria, mac
from .subspace import ComplexArray, FloatArray, normalize_shapes

__all__ = [
    "Campbell",
    "LoopModel",
    "LoopPole",
    "Pairing",
    "Predictions",
    "campbell",
    "loop_model",
    "pair_modes",
    "paired_by_class",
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
        acl = loop_system(des, pm, des.params.dt).A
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
class LoopPole:
    """One oscillatory pole (Im s > 0, below Nyquist) of the sampled loop that ran.

    Attributes:
        kind: ``physical`` (the plant's modal coordinates dominate the eigenvector, the
            estimation error is small), ``estimator`` (the estimation error x̂ − z of the
            controller's modes dominates), ``alias`` (a plant mode above Nyquist, folded) or
            ``controller`` (filter, ua and delay states; quasi-static modal response).
        mode: the class of the dominant plant mode (physical) or of the dominant estimation
            error (estimator).
        frequency_hz, damping_ratio: of s = ln(z)/dt.
        shape: (n_sensors,) complex shape at the (filtered) sensors, unit norm.
        share: the dominant mode's share of the pole's sensor signal (physical: the
            largest mode's, before the assignment of one pole per mode).
    """

    kind: str
    mode: str
    frequency_hz: float
    damping_ratio: float
    shape: ComplexArray
    share: float

    @property
    def name(self) -> str:
        """``bf1`` for a physical pole, ``estimator (near bf2)`` for an estimator pole."""
        return self.mode if self.kind == "physical" else f"{self.kind} (near {self.mode})"


@dataclasses.dataclass(frozen=True)
class LoopModel:
    """The sampled closed loop (or the open loop) of the plant that ran.

    Attributes:
        plant_kind, structural_damping: the simulated plant.
        open_loop: no controller.
        dt: sampling period; n_states: size of the loop.
        poles: oscillatory poles below Nyquist (frequency order).
        physical: per plant mode class below Nyquist, its own pole (one per mode, by
            assignment; the modes above Nyquist fold: their poles stay ``controller``).
    """

    plant_kind: str
    structural_damping: float
    open_loop: bool
    dt: float
    n_states: int
    poles: tuple[LoopPole, ...]
    physical: dict[str, LoopPole]

    @property
    def nyquist_hz(self) -> float:
        """Half the sampling rate."""
        return 0.5 / self.dt

    def describe(self) -> str:
        """One line: which loop."""
        what = "open loop" if self.open_loop else "sampled closed loop (plant + sensor " \
            "filter + estimator + LQR)"
        return (f"{what} of the {self.plant_kind} plant, zeta_s = {self.structural_damping:g}, "
                f"{self.n_states} states")


def loop_model(plant: Plant, des: Controller | None, kind: str, structural_damping: float,
               dt: float, design_modes: int, filt: object = None) -> LoopModel:
    """Every pole of the sampled loop of the plant of ``kind`` with ζs (``des`` None: open
    loop), labelled (:class:`LoopPole`), from :func:`blade_model.sampled_loop.loop_system`.

    The nonlinear plant is its linearization (the linear plant).
    """
    key = "linear" if kind == "nonlinear" else kind
    f = getattr(des, "filter", None) if filt is None else filt
    pm = plant_model(plant, key, structural_damping, design_modes, f)  # type: ignore[arg-type]
    cl = loop_system(des, pm, dt)
    lam, vec = np.linalg.eig(cl.A)
    s = np.log(lam.astype(complex)) / dt
    nm, npl, nx = pm.n_modal, cl.n_plant, cl.n_est
    n_ctrl = 0
    if des is not None:
        n_ctrl = int(getattr(des, "controller_modes", des.params.modes))
        n_ctrl = max(0, min(2 * n_ctrl, nx, nm))
    classes = plant.modes.classes
    f_modes = np.asarray(plant.modes.frequency_hz, dtype=float)
    c_modal = plant.linear.SM @ pm.basis  # unfiltered sensor signal of each modal coordinate
    poles: list[LoopPole] = []
    scores: list[tuple[int, FloatArray]] = []  # physical candidates: mode share x closeness
    for i in np.argsort(np.abs(s)):
        si = s[i]
        if si.imag <= 1e-6 * max(abs(si), 1e-300) or abs(si.imag) >= np.pi / dt * (1 - 1e-9):
            continue
        v = vec[:, i]
        zp = v[:nm]
        # each mode's (and each estimation error's) part of the sensor signals: one unit
        # for every mode (the eigenvectors' own normalization differs from mode to mode)
        per_mode = _per_mode_output(c_modal, zp)
        err = v[npl:npl + n_ctrl] - zp[:n_ctrl] if n_ctrl else np.zeros(0, dtype=complex)
        per_err = _per_mode_output(c_modal[:, :n_ctrl], err)
        tot = float(np.sum(np.abs(v) ** 2))
        p_sum, e_sum = float(per_mode.sum()), float(per_err.sum())
        if p_sum + e_sum < 1e-14 * tot:
            kind_i, j, share = "controller", int(np.argmax(per_mode)), 0.0
        elif p_sum >= e_sum:
            j = int(np.argmax(per_mode))
            kind_i, share = "physical", float(per_mode[j] / p_sum)
            f_pole = abs(si) / (2 * np.pi)
            fm = f_modes[:per_mode.size]
            close = np.exp(-(np.log(fm / f_pole) / 0.1) ** 2) * (fm < 0.5 / dt)
            scores.append((len(poles), (0.2 + per_mode / p_sum) * close))
        else:
            j = int(np.argmax(per_err))
            kind_i, share = "estimator", float(per_err[j] / e_sum)
        shape = pm.C @ v[:pm.n_states]
        nrm = np.linalg.norm(shape)
        shape = shape / nrm if nrm > 0 else shape
        poles.append(LoopPole(kind_i, classes[j], float(abs(si) / (2 * np.pi)),
                              float(-si.real / abs(si)), shape.astype(complex), share))
    # one pole per plant mode (assignment): how close the pole lies to the mode's own
    # frequency (a physical pole lies near it; the controller's poles carry the
    # quasi-static response of stiff modes), the mode's share of its sensor signal breaking
    # ties (a weakly observable mode, bf1, is a small part of its own pole's signal)
    physical: dict[str, LoopPole] = {}
    if scores:
        n_m = max(sc.size for _, sc in scores)
        mat = np.zeros((len(scores), n_m))
        for r, (_, sc) in enumerate(scores):
            mat[r, :sc.size] = sc
        rows, cols = linear_sum_assignment(-mat)
        taken = set()
        for r, c in zip(rows, cols, strict=True):
            if mat[r, c] > 0.02:
                i = scores[r][0]
                poles[i] = dataclasses.replace(poles[i], mode=classes[c])
                physical[classes[c]] = poles[i]
                taken.add(i)
        for i, _ in scores:  # the others: a mode above Nyquist (at its folded pole), or
            if i not in taken:  # the controller's (quasi-static modal content)
                w = 2 * np.pi * f_modes[classes.index(poles[i].mode)]
                lam_m = complex(-structural_damping * w,
                                w * np.sqrt(max(0.0, 1 - structural_damping**2)))
                sa = np.log(np.exp(lam_m * dt)) / dt
                f_a = abs(complex(sa.real, abs(sa.imag))) / (2 * np.pi)
                alias = w * dt > np.pi and abs(f_a / poles[i].frequency_hz - 1) < 0.02
                poles[i] = dataclasses.replace(poles[i], kind="alias" if alias else "controller")
    order = sorted(physical.values(), key=lambda p: p.frequency_hz)
    return LoopModel(kind, float(structural_damping), des is None, float(dt),
                     int(cl.A.shape[0]), tuple(poles), {p.mode: p for p in order})


def _per_mode_output(c: FloatArray, z: ComplexArray) -> FloatArray:
    """‖c[:, 2j:2j+2] z[2j:2j+2]‖² per mode j."""
    if not z.size:
        return np.zeros(0)
    parts = c[:, 0::2] * z[None, 0::2] + c[:, 1::2] * z[None, 1::2]
    out: FloatArray = np.sum(np.abs(parts) ** 2, axis=0)
    return out


@dataclasses.dataclass(frozen=True)
class Pairing:
    """Identified modes paired with the poles of the loop that ran.

    Attributes:
        pole_of: per identified mode (index), the paired pole of ``loop.poles`` (index) or
            None; mac_of: its MAC (best MAC when unpaired).
        best: per loop pole (index), (identified index, MAC) of the best shape match within
            the frequency tolerance, or None (no identified pole near).
    """

    pole_of: list[int | None]
    mac_of: list[float]
    best: dict[int, tuple[int, float]]


def pair_modes(freq_hz: Sequence[float], damping: Sequence[float],
               shapes: Sequence[ComplexArray], loop: LoopModel, *, mac_min: float = 0.5,
               frequency_tol: float = 0.03,
               damping_max: float = StabilityCriteria.damping_max) -> Pairing:
    """Pair identified poles with the loop's poles (physical and estimator) one to one by
    frequency and mode shape: candidates within ``frequency_tol`` (relative); the assignment
    maximizes ``MAC − 2 |Δf/f| − 0.5 |Δζ|/max(ζ)``; a pair needs MAC ≥ ``mac_min``. Loop
    poles with ζ ≥ ``damping_max`` are no candidates: no identified mode is one (the
    stabilization diagrams keep 0 < ζ < ``StabilityCriteria.damping_max``), and pairing one
    there would free its neighbour's identified mode for a worse pair (seen: tors3's
    identified pole taken by an estimator pole of ζ 0.85, and the folded tors6 reported as
    tors3).

    **Close modes** (physical poles whose half-power bands overlap, ``|f_i − f_j| < ζ_i f_i +
    ζ_j f_j``: the ATR's bf1 and bc1, 0.5 % apart in the open loop; in the closed loop, at
    ζ ≈ 0.05, also bf6 and ext1 or tors2 and bf5): their identified shapes are ill-determined
    individually (any combination of the group's shapes is nearly an eigenvector of the
    identified model), only the subspace they span is. For a pole of such a group the
    shape test is the S2MAC, the MAC of the identified shape with that subspace (D'Ambrogio &
    Fregolent, "Higher-order MAC for the correlation of close and multiple modes", MSSP 17
    (2003)); within the group the assignment's score (plain MAC, frequency and damping)
    decides. ``mac_of`` stays the plain MAC.
    """
    idx = [i for i, p in enumerate(loop.poles)
           if p.kind != "controller" and p.damping_ratio < damping_max]
    poles = [loop.poles[i] for i in idx]
    n = len(freq_hz)
    if not n or not poles:
        return Pairing([None] * n, [float("nan")] * n, {})
    ident = np.stack([np.asarray(s) for s in shapes], axis=1)
    pred = np.stack([p.shape for p in poles], axis=1)
    macs = mac(ident, pred)
    f_id = np.asarray(freq_hz, dtype=float)
    z_id = np.asarray(damping, dtype=float)
    f_p = np.array([p.frequency_hz for p in poles])
    z_p = np.array([p.damping_ratio for p in poles])
    gate = macs.copy()
    phys = np.array([p.kind == "physical" for p in poles])
    for j in np.flatnonzero(phys):
        group = np.flatnonzero(phys & (np.abs(f_p - f_p[j]) < z_p * f_p + z_p[j] * f_p[j]))
        if group.size > 1:
            gate[:, j] = np.maximum(gate[:, j], _subspace_mac(ident, pred[:, group]))
    rel = np.abs(f_id[:, None] / f_p[None, :] - 1.0)
    dz = np.abs(z_id[:, None] - z_p[None, :]) / np.maximum(
        np.maximum(z_id[:, None], z_p[None, :]), 1e-6)
    near = rel < frequency_tol
    score = np.where(near & (gate >= mac_min), 1.0 + macs - 2.0 * rel - 0.5 * dz, 0.0)
    rows, cols = linear_sum_assignment(-score)
    pole_of: list[int | None] = [None] * n
    mac_of = [float(np.max(np.where(near[i], macs[i], 0.0))) for i in range(n)]
    for r, c in zip(rows, cols, strict=True):
        if score[r, c] > 0:
            pole_of[r] = idx[c]
            mac_of[r] = float(macs[r, c])
    best: dict[int, tuple[int, float]] = {}
    for c, pi in enumerate(idx):
        cand = np.flatnonzero(near[:, c])
        if cand.size:
            k = int(cand[np.argmax(macs[cand, c])])
            best[pi] = (k, float(macs[k, c]))
    return Pairing(pole_of, mac_of, best)


def paired_by_class(modes: Sequence[IdentifiedMode], loop: LoopModel
                    ) -> dict[str, IdentifiedMode]:
    """The identified modes paired (:func:`pair_modes`) with a physical pole of ``loop``,
    by that pole's mode class."""
    pr = pair_modes([m.frequency_hz for m in modes], [m.damping_ratio for m in modes],
                    [m.shape for m in modes], loop)
    return {loop.poles[i].mode: m for m, i in zip(modes, pr.pole_of, strict=True)
            if i is not None and loop.poles[i].kind == "physical"}


def _subspace_mac(shapes: ComplexArray, basis: ComplexArray) -> FloatArray:
    """S2MAC of each column of ``shapes`` with the span of ``basis``'s columns:
    ``‖Qᴴ φ‖² / ‖φ‖²`` for an orthonormal basis Q of the span."""
    q, _ = np.linalg.qr(basis)
    num = np.sum(np.abs(np.conj(q).T @ shapes) ** 2, axis=0)
    den = np.sum(np.abs(shapes) ** 2, axis=0)
    out: FloatArray = num / np.where(den > 0, den, 1.0)
    return out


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
