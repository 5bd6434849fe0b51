"""The sensor chain in front of the sampler: an analog anti-aliasing filter per channel.

A real rig low-pass filters each sensor voltage before the ADC samples it, so that content
above the Nyquist frequency (here the residual modes above 500 Hz at 1 kHz: bf8 at 549 Hz
folds to 451 Hz, bf9 at 815 Hz to 185 Hz, ...) is attenuated instead of folding into the
band. The filter is modelled in the continuous time domain and appended to the plant's
states, ``ẋf = Af xf + Bf us(t)``, ``us_filtered = Cf xf``; sampled with the rest of the
plant (exact ZOH of the augmented system) it is exactly what the sampler sees. The sensor
noise (blade file ``sensors.noise_std``) is the ADC's and enters after the filter.

Spelling (blade file ``sensors.anti_alias`` and the ``--sensor-filter`` option): ``none`` or
``butterworth:ORDER:CORNER_HZ`` (e.g. ``butterworth:2:300``), unity gain at DC.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import NDArray

__all__ = ["NO_FILTER", "AntiAliasFilter", "parse_filter", "with_filter"]

FloatArray = NDArray[np.float64]

#: The spelling of "no filter".
NO_FILTER = "none"


@dataclasses.dataclass(frozen=True)
class AntiAliasFilter:
    """An analog Butterworth low-pass of ``order`` with its -3 dB corner at ``corner_hz``."""

    order: int
    corner_hz: float

    def __post_init__(self) -> None:
        if not 1 <= self.order <= 8:
            msg = f"anti-aliasing filter order {self.order}: expected 1 to 8"
            raise ValueError(msg)
        if not (self.corner_hz > 0 and np.isfinite(self.corner_hz)):
            msg = f"anti-aliasing filter corner {self.corner_hz!r} Hz: expected > 0"
            raise ValueError(msg)

    @property
    def spec(self) -> str:
        """The filter's spelling (``butterworth:ORDER:CORNER_HZ``)."""
        return f"butterworth:{self.order}:{self.corner_hz:g}"

    def describe(self) -> str:
        """E.g. ``2nd-order Butterworth at 300 Hz``."""
        suffix = {1: "st", 2: "nd", 3: "rd"}.get(self.order, "th")
        return f"{self.order}{suffix}-order Butterworth at {self.corner_hz:g} Hz"

    def single_channel(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(Af, Bf, Cf) of one channel: (order, order), (order, 1), (1, order).

        The analog Butterworth low-pass in controllable canonical form: poles
        ``ωc · (−e^{iπm/2n})``, m = −n+1, −n+3, …, n−1, no zeros, gain ωc^n, so the
        transfer function is ``ωc^n / a(s)`` with ``a = Π (s − p)``; ``Af``'s first row is
        ``−a[1:]``, ``Bf = e1``, ``Cf = [0 … 0 ωc^n]``. This is what
        ``scipy.signal.zpk2ss(*scipy.signal.butter(n, ωc, analog=True, output="zpk"))``
        returns, bit for bit (``tests/core/test_sensorchain.py``); it is written here
        because importing ``scipy.signal`` costs every node process 0.8 s at start-up
        (``python -X importtime``: scipy.stats comes with it).
        """
        n = self.order
        wc = 2 * np.pi * self.corner_hz
        poles = wc * -np.exp(1j * np.pi * np.arange(-n + 1, n, 2) / (2 * n))
        a = np.zeros((n, n))
        a[0] = -np.real(np.poly(poles))[1:]
        a[1:, :-1] = np.eye(n - 1)
        b = np.zeros((n, 1))
        b[0, 0] = 1.0
        c = np.zeros((1, n))
        c[0, -1] = wc ** n
        return a, b, c

    def state_space(self, n_channels: int) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(Af, Bf, Cf) of ``n_channels`` identical, independent filters (block diagonal;
        states channel-major)."""
        a, b, c = self.single_channel()
        eye = np.eye(n_channels)
        return (np.kron(eye, a).astype(float), np.kron(eye, b).astype(float),
                np.kron(eye, c).astype(float))

    def gain(self, frequency_hz: FloatArray | float) -> FloatArray:
        """|H(j 2π f)| of one channel."""
        a, b, c = self.single_channel()
        f = np.atleast_1d(np.asarray(frequency_hz, dtype=float))
        out = np.empty(f.shape)
        for i, fi in enumerate(f):
            h = c @ np.linalg.solve(2j * np.pi * fi * np.eye(a.shape[0]) - a, b)
            out[i] = abs(h[0, 0])
        return out


def parse_filter(text: str, where: str = "anti-aliasing filter") -> AntiAliasFilter | None:
    """``none`` → None, ``butterworth:ORDER:CORNER_HZ`` → the filter.

    Raises:
        ValueError: another spelling (the message names ``where`` and the expected form).
    """
    value = text.strip().lower()
    if value == NO_FILTER:
        return None
    parts = value.split(":")
    try:
        if len(parts) != 3 or parts[0] != "butterworth":
            raise ValueError
        return AntiAliasFilter(int(parts[1]), float(parts[2]))
    except ValueError as exc:
        detail = f" ({exc})" if str(exc) else ""
        msg = (f"{where}: {text!r} is not 'none' or 'butterworth:ORDER:CORNER_HZ' "
               f"(e.g. butterworth:2:300){detail}")
        raise ValueError(msg) from None


def with_filter(a: FloatArray, b: FloatArray, c: FloatArray, filt: AntiAliasFilter | None
                ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The system ``ẋ = a x + b u``, ``y = c x`` seen through ``filt`` on every output:
    state ``[x; xf]``, output the filtered ``y``; unchanged for ``filt = None``."""
    if filt is None:
        return a, b, c
    af, bf, cf = filt.state_space(c.shape[0])
    n, nf = a.shape[0], af.shape[0]
    aa = np.zeros((n + nf, n + nf))
    aa[:n, :n] = a
    aa[n:, :n] = bf @ c
    aa[n:, n:] = af
    ba = np.vstack([b, np.zeros((nf, b.shape[1]))])
    ca = np.hstack([np.zeros((cf.shape[0], n)), cf])
    return aa, ba, ca
