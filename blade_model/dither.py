"""A known excitation of the actuators for closed-loop identification (the dither).

The controller adds the dither to its command; the run records it (topic ``dither``), and
the analysis uses it as the *measured input* of an input–output identification that stays
consistent in closed loop: the dither is independent of the plant's noise and disturbance,
while the controller's own commands are not (the feedback correlates them with the noise).
See :func:`blade_analysis.identify.identify_dither`.

The dither of one actuator channel is a **multisine** (Schoukens, Pintelon & Rolain,
*Mastering System Identification in 100 Exercises*, 2012, §2): period P samples, an amplitude
on every DFT line f_j = j / (P dt) in the band — equal (``tilt`` 0) or falling as
(f_j / f_lo)^−tilt, which moves power to the low modes that the actuators excite least —
random phases per line and channel refined to a low crest factor of the voltage and of its
rate (:func:`_low_crest`), scaled
to the RMS voltage ``amplitude``. Over one period its spectrum is exactly the one asked for
in the band and zero outside; the channels' phases are independent. The value at step k is
that of sample ``k mod P`` of a table computed once, so a command costs one row lookup.

The dither is a *voltage* d_k added to the actuators: the controller commands the rate
``(d_k − d_{k−1}) / dt`` on top of its own, so the voltage it adds is d_k exactly (the plant's
input is the voltage rate). It is zero before step 0 and whenever the controller is in its
safe state (watchdog, stability monitor): no dither ever reaches the actuators there.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

__all__ = ["DITHER_PERIOD", "Dither", "DitherSpec", "parse_dither"]

#: Samples per period of the multisine (2^16: 65.5 s at 1 kHz, longer than the usual run).
DITHER_PERIOD = 1 << 16


@dataclasses.dataclass(frozen=True)
class DitherSpec:
    """Parameters of the dither.

    Attributes:
        amplitude: RMS voltage per dithered channel (V); 0: off (the default everywhere).
        f_lo, f_hi: band of the multisine (Hz); f_hi = 0: up to the Nyquist frequency.
        seed: seed of the random phases (a run's dither is reproducible from its spec).
        channels: 0-based actuator channels that are dithered (None: all).
        tilt: the line amplitudes fall as (f / f_lo)^−tilt (0: flat; 0.5: power per Hz ∝ 1/f).
    """

    amplitude: float = 0.0
    f_lo: float = 0.0
    f_hi: float = 0.0
    seed: int = 0
    channels: tuple[int, ...] | None = None
    tilt: float = 0.0

    @property
    def on(self) -> bool:
        """Whether any dither is applied."""
        return self.amplitude > 0

    def describe(self) -> str:
        """One line, e.g. ``multisine 50 V RMS, 10-300 Hz, seed 0, all channels``."""
        if not self.on:
            return "off"
        hi = "Nyquist" if self.f_hi <= 0 else f"{self.f_hi:g} Hz"
        ch = "all channels" if self.channels is None else \
            f"channels {','.join(str(c) for c in self.channels)}"
        tilt = f", tilt {self.tilt:g}" if self.tilt else ""
        return (f"multisine {self.amplitude:g} V RMS, {self.f_lo:g} Hz-{hi}{tilt}, "
                f"seed {self.seed}, {ch}")


def parse_dither(text: str) -> DitherSpec:
    """``AMP``, ``AMP@LO-HI`` or ``AMP@LO-HI/TILT`` (V RMS, Hz, exponent): the command-line
    form of a :class:`DitherSpec`, e.g. ``350@8-320/0.4``.

    Raises:
        ValueError: naming what was expected.
    """
    amp_s, _, band = text.partition("@")
    band, slash, tilt_s = band.partition("/")
    try:
        amp = float(amp_s)
        lo, hi = (0.0, 0.0)
        if band:
            lo_s, sep, hi_s = band.partition("-")
            if not sep:
                raise ValueError
            lo, hi = float(lo_s), float(hi_s)
        tilt = float(tilt_s) if slash else 0.0
    except ValueError:
        msg = (f"dither {text!r}: expected AMP, AMP@LO-HI or AMP@LO-HI/TILT (V RMS, Hz, "
               "exponent), e.g. 350@8-320/0.4")
        raise ValueError(msg) from None
    spec = DitherSpec(amp, lo, hi, tilt=tilt)
    check(spec)
    return spec


def check(spec: DitherSpec, dt: float | None = None, n_act: int | None = None) -> None:
    """Raise ValueError on a spec that cannot be generated (naming the field)."""
    if not (math.isfinite(spec.amplitude) and spec.amplitude >= 0):
        msg = f"dither amplitude {spec.amplitude!r}: expected a finite RMS voltage >= 0"
        raise ValueError(msg)
    if not (math.isfinite(spec.f_lo) and math.isfinite(spec.f_hi)) or spec.f_lo < 0 \
            or spec.f_hi < 0 or (spec.f_hi > 0 and spec.f_hi <= spec.f_lo):
        msg = (f"dither band {spec.f_lo:g}-{spec.f_hi:g} Hz: expected 0 <= f_lo < f_hi "
               "(f_hi 0: up to Nyquist)")
        raise ValueError(msg)
    if not (math.isfinite(spec.tilt) and 0 <= spec.tilt <= 2):
        msg = f"dither tilt {spec.tilt!r}: expected an exponent in 0..2"
        raise ValueError(msg)
    if dt is not None and spec.f_lo >= 0.5 / dt:
        msg = f"dither band starts at {spec.f_lo:g} Hz, above the Nyquist {0.5 / dt:g} Hz"
        raise ValueError(msg)
    if n_act is not None and spec.channels is not None:
        bad = [c for c in spec.channels if not 0 <= c < n_act]
        if bad or not spec.channels:
            msg = f"dither channels {spec.channels}: expected indices in 0..{n_act - 1}"
            raise ValueError(msg)


#: Clip levels of the crest-factor reduction (:func:`_low_crest`), × RMS: rate, voltage.
RATE_CLIP, VOLTAGE_CLIP = 2.0, 1.5
#: Iterations of the crest-factor reduction (:func:`_low_crest`).
CREST_ITERATIONS = 15


def _low_crest(lines: NDArray[np.complex128], period: int) -> FloatArray:
    """A multisine of the given line amplitudes with a low crest factor (peak / RMS) of the
    voltage *and* of its rate: the random phases refined by iterative clipping (Van der
    Ouderaa, Schoukens & Renneboog, "Peak factor minimization using a time-frequency domain
    swapping algorithm", IEEE Trans. Instrum. Meas. 37 (1988)) — clip the rate (the first
    difference, the controller commands rates) at 2 × its RMS and the voltage at 1.5 × its
    RMS, keep the phases of each clipped spectrum and restore the amplitudes, repeat. The
    spectrum stays exactly the one asked for; with 24 channels × 65536 samples, 8–320 Hz,
    tilt 0.4 the crest factors fall from ~5 (random phases) to 1.8 (voltage) and ~2.3 (rate)
    in 15 iterations (measured: peak rate 0.62 MV/s at 350 V RMS, under the LQR's 1 MV/s
    limit; 1.08 MV/s when only the voltage is clipped)."""
    mag = np.abs(lines)
    on = mag > 0
    diff = 1.0 - np.exp(-2j * np.pi * np.arange(lines.shape[0]) / period)[:, None]
    spec = lines
    for _ in range(CREST_ITERATIONS):
        rate = np.fft.irfft(spec * diff, n=period, axis=0)
        lim = RATE_CLIP * np.sqrt(np.mean(rate**2, axis=0))
        back = np.fft.rfft(np.clip(rate, -lim, lim), axis=0)
        back = np.divide(back, diff, out=np.zeros_like(back), where=on & (np.abs(diff) > 0))
        spec = mag * np.exp(1j * np.angle(back))
        sig = np.fft.irfft(spec, n=period, axis=0)
        lim = VOLTAGE_CLIP * np.sqrt(np.mean(sig**2, axis=0))
        clipped = np.fft.rfft(np.clip(sig, -lim, lim), axis=0)
        spec = mag * np.exp(1j * np.angle(clipped))
    out: FloatArray = np.fft.irfft(spec, n=period, axis=0)
    return out


class Dither:
    """The dither of a run: ``voltage(k)`` and ``rate(k)`` per actuator channel (see the
    module docstring)."""

    def __init__(self, spec: DitherSpec, n_act: int, dt: float,
                 period: int = DITHER_PERIOD) -> None:
        check(spec, dt, n_act)
        self.spec, self.n_act, self.dt, self.period = spec, int(n_act), float(dt), int(period)
        self.table = np.zeros((self.period, self.n_act))
        if spec.on:
            chans = list(range(self.n_act)) if spec.channels is None else list(spec.channels)
            f = np.fft.rfftfreq(self.period, self.dt)
            hi = 0.5 / self.dt if spec.f_hi <= 0 else min(spec.f_hi, 0.5 / self.dt)
            lines = (f >= max(spec.f_lo, f[1])) & (f <= hi) & (f < 0.5 / self.dt)
            if not np.any(lines):
                msg = (f"dither band {spec.f_lo:g}-{hi:g} Hz holds no line of a "
                       f"{self.period}-sample period")
                raise ValueError(msg)
            rng = np.random.default_rng(spec.seed)
            mag = np.zeros((f.size, 1))
            mag[lines, 0] = (f[lines] / f[lines][0]) ** (-spec.tilt)
            phases = rng.uniform(0.0, 2 * np.pi, (f.size, len(chans)))
            sig = _low_crest(mag * np.exp(1j * phases), self.period)
            sig *= spec.amplitude / np.sqrt(np.mean(sig**2, axis=0))
            self.table[:, chans] = sig

    def voltage(self, k: int) -> FloatArray:
        """The dither voltage d_k (V) of step k (zero for k < 0)."""
        if k < 0:
            return np.zeros(self.n_act)
        out: FloatArray = self.table[k % self.period]
        return out

    def rate(self, k: int) -> FloatArray:
        """The rate ``(d_k − d_{k−1}) / dt`` (V/s) that adds d_k to the actuator voltage."""
        out: FloatArray = (self.voltage(k) - self.voltage(k - 1)) / self.dt
        return out

    def voltages(self, steps: int) -> FloatArray:
        """(steps, n_act) d_0 … d_{steps−1} (the record the analysis correlates with)."""
        idx = np.arange(steps) % self.period
        out: FloatArray = self.table[idx]
        return out
