"""What the linear analysis predicts for a loop run: the RMS of a node's loads for the run's
noise and length, with the controller's dither in quadrature
(:func:`blade_model.sampled_loop.predicted_rms`, :func:`blade_model.sampled_loop.dither_rms`).
"""

from __future__ import annotations

from typing import Any

from blade_model.dither import Dither, DitherSpec
from blade_model.noise import NoiseSpec
from blade_model.plant import Plant
from blade_model.sampled_loop import combined_rms, dither_rms, predicted_rms

__all__ = ["RmsByLoop", "predicted_run_rms"]

#: ``{"open" | "closed": {"F" | "M" | "V" | "Omega": 3-vector}}``
RmsByLoop = dict[str, dict[str, list[float]]]


def predicted_run_rms(design: Any, plant: Plant, kind: str, structural_damping: float,
                      noise: NoiseSpec, steps: int, node: int, *, closed: bool = True,
                      dither: DitherSpec | None = None) -> tuple[RmsByLoop, RmsByLoop | None]:
    """The RMS at FE ``node`` the linear analysis predicts for a run of ``steps`` on a plant of
    ``kind`` (the nonlinear plant's: its linearization) with ``noise``: open loop, and closed
    by ``design``'s controller when ``closed``; about half a second each.

    With the controller's ``dither`` the closed loop's is the total ``sqrt(noise² +
    dither²)``, and the dither's own part (the same multisine, over this run from rest like
    the noise's — not the periodic steady state, which a lightly damped loop is far from
    reaching in a run) is the second value (None without a dither); about 2 s more.

    Args:
        design: the controller (a :class:`blade_model.control.Design` or a loaded design
            file: anything with the sampled-loop ``Controller`` interface, ``filter`` and
            ``params``).
    """
    kind = "linear" if kind == "nonlinear" else kind
    p = design.params
    out: RmsByLoop = {}
    part = None
    for name, ctl in (("open", None), ("closed", design if closed else None)):
        if name == "closed" and ctl is None:
            continue
        r = predicted_rms(ctl, plant, kind, structural_damping, design.filter, noise, steps,
                          p.dt, p.modes, node)
        if name == "closed" and dither is not None:
            dr = dither_rms(ctl, plant, kind, structural_damping, design.filter,
                            Dither(dither, plant.layout.n_actuators, p.dt), p.dt, p.modes, node,
                            steps=steps)
            r = combined_rms(r, dr)
            part = {"closed": {key: val.tolist() for key, val in dr.items()}}
        out[name] = {key: val.tolist() for key, val in r.items()}
    return out, part
