"""The design a loop node runs on, from its parameters.

**Design source.** Parameter ``design_file`` (written by ``blade design -o``); when empty the
design is computed at start-up from ``blade`` and the design parameters, once, and cached by
digest (:func:`blade_model.designfile.design_for`). With a design file, a design
parameter left at its "unset" default takes the file's value and an explicitly set one must
equal it (else :class:`~blade_node_base.errors.NodeConfigError`).

A node that receives a loop message of another design rejects it (``foreign_design``,
counted, ERROR on ``diagnostics``, the first one logged with both digests): a loop whose
nodes run different designs (a different blade, rate, structural damping, delay ...) never
closes, and nothing a peer sends stops a node.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from blade_ros.params import ParamSpec

from .errors import NodeConfigError

if TYPE_CHECKING:
    from blade_model.blade import Blade
    from blade_model.control import DesignParameters
    from blade_model.designfile import DesignFile

__all__ = ["DESIGN_PARAMETERS", "MODES", "NodeDesign", "design_parameters", "load_node_design"]

FloatArray = NDArray[np.float64]

#: Timing modes of the loop.
MODES = ("lockstep", "realtime")

#: Design parameters every node declares (unset sentinels: see the module docstring).
DESIGN_PARAMETERS: dict[str, ParamSpec] = {
    "design_file": ParamSpec("", "design file (.npz) from `blade design -o`; empty: compute "
                             "the design at start-up from `blade` and the parameters below"),
    "blade": ParamSpec("atr", "blade file or packaged blade name (used without design_file)"),
    "modes": ParamSpec(0, "modes kept in the design model (0: design file's, else 13)"),
    "rate_hz": ParamSpec(0.0, "loop rate in Hz (0: design file's, else 1000)"),
    "structural_damping": ParamSpec(-1.0, "structural damping ratio zeta_s of plant and design "
                                    "model (-1: design file's, else 0 as in the paper)"),
    "delay_steps": ParamSpec(-1, "loop delay d in control periods the design compensates "
                             "(-1: design file's, else 0)"),
    "omega": ParamSpec([0.0], "rotor angular velocity WX,WY,WZ in rad/s ([0.0] = unset: the "
                       "design file's, else the blade file's)"),
    "mode": ParamSpec("lockstep", "timing mode: lockstep (sim waits for each command, sim "
                      "time on /clock) | realtime (wall-clock steps, latest command)"),
    "summary_file": ParamSpec("", "write the node's counters as JSON here at shutdown"),
    "persist": ParamSpec(False, "estimator and lqr: keep running once the plant has finished "
                         "and left the graph (default: they finish then, as the plant does)"),
    "diagnostics_period": ParamSpec(1.0, "seconds (wall clock) between diagnostics messages"),
    "burst_quiet": ParamSpec(1.0, "seconds without a rejected message that end a burst "
                             "(rejections are logged once per burst)"),
    "max_step_jump": ParamSpec(1000, "largest forward jump of the step index k accepted as "
                               "a gap (bridged); a larger one from the pinned writer whose "
                               "stamps agree is a resynchronisation (the filter restarts)"),
    "auth_key_file": ParamSpec("", "the run's loop key (a file readable by its owner only, "
                               "`blade keygen FILE`; blade loop makes one per run); empty: "
                               "$BLADE_LOOP_KEY_FILE"),
    "authenticate": ParamSpec(True, "sign the loop messages and accept only authenticated "
                              "ones (false: anyone on the domain can feed the loop)"),
    "run_nonce": ParamSpec("", "the run's identity, 32 hex digits, in every tag (blade loop "
                           "draws one per run); empty: the plant draws one and the other "
                           "nodes take it from its first authentic message"),
}


@dataclasses.dataclass(frozen=True)
class NodeDesign:
    """The design a node runs on.

    Attributes:
        params: design parameters; digest: :func:`blade_model.control.digest`.
        blade: the blade (from the design file or the blade file).
        file: the loaded design file (arrays, sensor filter, stability record).
        source: where it came from (for messages).
    """

    params: DesignParameters
    digest: str
    blade: Blade
    file: DesignFile
    source: str

    @property
    def dt(self) -> float:
        """The control period (s)."""
        return self.params.dt

    def array(self, name: str) -> FloatArray:
        """One of the design's arrays (``Ad``, ``Bd``, ``C``, ``K``, ``M``, ``P_post`` ...)."""
        out: FloatArray = self.file.arrays[name]
        return out

    def describe(self) -> str:
        """One line naming the design and its parameters."""
        p = self.params
        om = "blade file's" if p.omega is None else ",".join(f"{x:g}" for x in p.omega)
        filt = "none" if self.file.filter is None else self.file.filter.spec
        return (f"design {self.digest[:12]} ({self.source}: blade {self.blade.name!r}, "
                f"{p.modes} modes, {p.rate_hz:g} Hz, zeta_s={p.structural_damping:g}, "
                f"delay_steps={p.delay_steps}, omega={om}, sensor filter {filt}, "
                f"controller model {self.file.controller_modes} modes)")


def design_parameters(values: Mapping[str, Any],
                      base: DesignParameters | None = None) -> DesignParameters:
    """DesignParameters from node parameter values (sentinels → ``base`` or the defaults).

    Raises:
        NodeConfigError: an explicitly set value contradicts ``base`` (the design file's).
    """
    from blade_model.control import DesignParameters

    ref = DesignParameters() if base is None else base
    omega_raw = [float(x) for x in values["omega"]]
    explicit: dict[str, Any] = {}
    if int(values["modes"]) != 0:
        explicit["modes"] = int(values["modes"])
    if float(values["rate_hz"]) != 0.0:
        explicit["rate_hz"] = float(values["rate_hz"])
    if float(values["structural_damping"]) != -1.0:
        explicit["structural_damping"] = float(values["structural_damping"])
    if int(values["delay_steps"]) != -1:
        explicit["delay_steps"] = int(values["delay_steps"])
    if omega_raw != [0.0]:
        if len(omega_raw) != 3 or not all(math.isfinite(x) for x in omega_raw):
            msg = f"parameter omega={omega_raw}: expected three finite numbers WX,WY,WZ"
            raise NodeConfigError(msg)
        explicit["omega"] = (omega_raw[0], omega_raw[1], omega_raw[2])
    if base is not None:
        for name, value in explicit.items():
            if getattr(base, name) != value:
                msg = (f"parameter {name}={value!r} contradicts the design file "
                       f"({name}={getattr(base, name)!r}); leave it unset or use another "
                       "design file")
                raise NodeConfigError(msg)
        return base
    params = dataclasses.replace(ref, **explicit)
    try:
        params.validate()
    except ValueError as exc:
        raise NodeConfigError(str(exc)) from None
    return params


def load_node_design(values: Mapping[str, Any], log: Callable[[str], None] | None = None
                     ) -> NodeDesign:
    """The design named by a node's parameters (see the module docstring); a design computed
    from the blade is cached (:func:`blade_model.designfile.design_for`: computed once for
    every node that asks at once; ``log`` says when this node computes it).

    Raises:
        NodeConfigError: unreadable design file, unknown blade, inconsistent parameters.
    """
    from blade_model.designfile import DesignFileError, design_for, load_design
    from blade_model.errors import BladeError

    path = str(values["design_file"])
    if path:
        try:
            df = load_design(path)
        except DesignFileError as exc:
            raise NodeConfigError(f"parameter design_file: {exc}") from None
        params = design_parameters(values, df.params)
        return NodeDesign(params, df.digest, df.blade, df, path)
    params = design_parameters(values)
    try:
        df = load_design(design_for(str(values["blade"]), params, log=log))
    except (BladeError, OSError) as exc:
        raise NodeConfigError(f"design from blade {values['blade']!r}: {exc}") from None
    return NodeDesign(params, df.digest, df.blade, df, f"blade {values['blade']}")
