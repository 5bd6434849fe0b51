"""The ``dither_*`` node parameters: the LQR node adds the dither they describe
(:mod:`blade_model.dither`), the plant node predicts its part of the loads from the same
values (``blade loop`` sets both)."""

from __future__ import annotations

from typing import Any

from blade_model.dither import DitherSpec, check
from blade_ros.params import ParamSpec

from .errors import NodeConfigError

__all__ = ["DITHER_PARAMETERS", "dither_from_parameters"]

DITHER_PARAMETERS: dict[str, ParamSpec] = {
    "dither_amplitude": ParamSpec(0.0, "the dither the lqr adds to its commands: RMS voltage "
                                  "per actuator channel (V; 0: off), published on the dither "
                                  "topic"),
    "dither_f_lo": ParamSpec(0.0, "dither band: lowest frequency (Hz)"),
    "dither_f_hi": ParamSpec(0.0, "dither band: highest frequency (Hz; 0: up to Nyquist)"),
    "dither_tilt": ParamSpec(0.0, "dither line amplitudes fall as (f / f_lo)^-tilt (0: flat)"),
    "dither_seed": ParamSpec(0, "seed of the dither's random phases (the same spec and seed: "
                             "the same multisine)"),
}


def dither_from_parameters(values: dict[str, Any], dt: float, n_act: int) -> DitherSpec | None:
    """The dither of the ``dither_*`` parameters (None: amplitude 0, off).

    Raises:
        NodeConfigError: naming the parameters, their values and what was expected.
    """
    spec = DitherSpec(float(values["dither_amplitude"]), float(values["dither_f_lo"]),
                      float(values["dither_f_hi"]), int(values["dither_seed"]),
                      tilt=float(values["dither_tilt"]))
    if spec.amplitude == 0.0:
        return None
    try:
        check(spec, dt, n_act)
    except ValueError as exc:
        msg = (f"parameters dither_amplitude={spec.amplitude:g}, dither_f_lo={spec.f_lo:g}, "
               f"dither_f_hi={spec.f_hi:g}, dither_tilt={spec.tilt:g}, dither_seed="
               f"{spec.seed}: {exc} (expected amplitude >= 0 V RMS, 0 <= f_lo < f_hi <= "
               f"Nyquist {0.5 / dt:g} Hz or f_hi 0, tilt 0..2)")
        raise NodeConfigError(msg) from None
    return spec
