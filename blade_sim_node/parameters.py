"""The plant node's parameters (:data:`SIM_PARAMETERS`) and the simulated plant they give."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

from blade_loop.faults import Fault, FaultError, parse_fault
from blade_model.names import DIRECTIONS, PLANT_KINDS
from blade_model.noise import NoiseSpec
from blade_node_base.dither import DITHER_PARAMETERS, dither_from_parameters
from blade_node_base.errors import NodeConfigError
from blade_ros.params import ParamSpec

if TYPE_CHECKING:
    from blade_loop.prediction import RmsByLoop
    from blade_model.dither import DitherSpec
    from blade_model.plant import Plant
    from blade_model.sampled_loop import LoopStability
    from blade_model.simplant import SimulatedPlant
    from blade_node_base.design import NodeDesign

__all__ = ["SIM_PARAMETERS", "PlantSetup", "noise_from_parameters", "plant_from_parameters"]

SIM_PARAMETERS: dict[str, ParamSpec] = {
    "duration": ParamSpec(1.0, "simulated seconds to run, then stop (0: until stopped)"),
    "seed": ParamSpec(0, "seed of the disturbance, command and sensor noise"),
    "open_loop": ParamSpec(False, "apply zero voltage rate and ignore commands"),
    "plant": ParamSpec("linear", "linear: the full-order linear plant, exact ZOH; reduced: "
                       "the design's modes only (the design model as the plant); nonlinear: the "
                       "full intrinsic equations integrated by generalized-alpha"),
    "disturbance_std": ParamSpec(0.01, "std of the white disturbance w per sample and "
                                 "component (N, N m)"),
    "disturbance_bandwidth_hz": ParamSpec(0.0, "0: w white per sample; else first-order "
                                          "low-pass corner of w (Hz)"),
    "disturbance_elements": ParamSpec([0], "1-based elements that receive w ([0]: all)"),
    "disturbance_directions": ParamSpec(["f2", "f3", "m1"], "components of w: any of "
                                        + ", ".join(DIRECTIONS)),
    "command_noise_std": ParamSpec(10.0, "noise added to the applied voltage rate (V/s)"),
    "sensor_noise_std": ParamSpec(-1.0, "sensor noise std in V (-1: the blade file's)"),
    "plant_structural_damping": ParamSpec(-1.0, "zeta_s of the simulated plant (-1: the "
                                          "design's)"),
    "state_nodes": ParamSpec([6], "1-based FE nodes published on plant_state ([0]: none)"),
    "rms_node": ParamSpec(6, "FE node whose F, M, V, Omega RMS is reported (paper: 6)"),
    "expected_subscribers": ParamSpec(-1, "sensor_voltages subscriptions to wait for before "
                                      "step 0 (-1: 1 closed loop — the estimator, or the "
                                      "fused controller — 0 open loop; +1 recorder)"),
    "expected_recorders": ParamSpec(0, "matched subscriptions to wait for on disturbance, "
                                    "plant_state and /clock before step 0 (1 with a recorder)"),
    "start_delay": ParamSpec(0.5, "seconds to wait after the peers are matched"),
    "step_timeout": ParamSpec(10.0, "lockstep: stop with an error when no command arrives "
                              "within this many wall-clock seconds"),
    "resend_period": ParamSpec(0.25, "lockstep: re-send the sensor message of the step waited "
                               "for after this many seconds without its command (a node "
                               "that joined late or lost a message gets it; the others "
                               "answer a repeated step by repeating their output)"),
    "linger": ParamSpec(False, "after the last step keep the node (and its parameter "
                        "services) up until SIGINT / SIGTERM; the summary file is written at "
                        "the last step either way"),
    "ready_file": ParamSpec("", "create this file when step 0 is about to be published (the "
                            "peers are matched): a start-up signal for whoever launched the "
                            "node"),
    "progress_file": ParamSpec("", "write the step reached (\"k n_steps\") to this file twice "
                               "a second, atomically: progress for whoever launched the node"),
    "allow_unstable": ParamSpec(False, "close the loop even when the design's sampled closed "
                                "loop on this plant is unstable (refused otherwise)"),
    "record_output": ParamSpec("", "record the run to this MCAP file with a recorder composed "
                               "into this process (node blade_recorder: its parameters come "
                               "from its section of the parameters file; the plant's own "
                               "topics and the commands it receives go to it directly, the "
                               "other topics through its subscriptions)"),
    "slew_limit": ParamSpec(1.0e6, "the actuator amplifiers' slew limit |ua_dot| (V/s), "
                            "applied by the plant to every command whatever its sender "
                            "(counted; the lqr's rate_limit is the same by default)"),
    "command_timeout_periods": ParamSpec(5, "realtime: periods without a fresh command after "
                                         "which the plant applies the safe state itself (zero "
                                         "rate, hold ua, then decay to 0 V)"),
    "safe_hold_periods": ParamSpec(50, "realtime safe state: periods ua is held before the "
                                   "decay"),
    "safe_decay_rate": ParamSpec(500.0, "realtime safe state: rate at which ua decays to "
                                 "0 V (V/s)"),
    "flow_control_steps": ParamSpec(0, "lockstep: every N steps wait until every subscriber "
                                    "acknowledged all messages (0: off; slow: Fast DDS acks "
                                    "come with heartbeats, every N steps costs up to ~3 s)"),
    "faults": ParamSpec("", "faults to inject, SPEC;SPEC (e.g. actuator:dead:4-7@20, "
                        "controller:off@30, gain:0.5@10; blade_loop.faults; empty: none)"),
    **DITHER_PARAMETERS,  # the lqr's dither, for the predicted RMS (blade loop sets both)
}


def noise_from_parameters(v: dict[str, Any], n_elements: int, blade_sensor_std: float
                          ) -> NoiseSpec:
    """The noise of the simulated plant from the ``disturbance_*``, ``command_noise_std`` and
    ``sensor_noise_std`` parameters ``v`` (the blade's sensor noise where it says -1).

    Raises:
        NodeConfigError: an unknown direction, or an element outside the blade.
    """
    dirs = []
    for name in v["disturbance_directions"]:
        if name not in DIRECTIONS:
            msg = (f"parameter disturbance_directions: {name!r} is not one of "
                   f"{', '.join(DIRECTIONS)}")
            raise NodeConfigError(msg)
        dirs.append(DIRECTIONS.index(name))
    elements = [int(e) for e in v["disturbance_elements"]]
    bw = float(v["disturbance_bandwidth_hz"])
    sensor = float(v["sensor_noise_std"])
    spec = NoiseSpec(float(v["disturbance_std"]), bw if bw > 0 else None,
                     None if elements == [0] else tuple(elements), tuple(dirs),
                     float(v["command_noise_std"]),
                     blade_sensor_std if sensor < 0 else sensor)
    try:
        spec.mask(n_elements)
    except ValueError as exc:
        raise NodeConfigError(f"parameter disturbance_*: {exc}") from None
    return spec


@dataclasses.dataclass(frozen=True)
class PlantSetup:
    """The simulated plant of the plant node's parameters (`plant_from_parameters`).

    Attributes:
        plant: the linear plant of the design's blade at its rotor speed.
        sim: the simulated plant (of ``kind``; slew limit set).
        kind: one of `blade_model.names.PLANT_KINDS`.
        noise: its noise inputs.
        structural_damping: its ζs.
        n_steps: steps to run (None: until stopped).
        rms_node: the FE node whose RMS is reported (the sim's first observed node).
        state_nodes: the FE nodes published on ``plant_state``; state_rows: their rows in the
            sim's observed nodes.
        stability: the design's sampled closed loop on this plant (None in open loop).
        dither: the LQR's dither (the ``dither_*`` parameters), for the prediction (None:
            none, or an open loop, where no controller adds one).
        warnings: what the node should warn of at its start.
        faults: the faults it injects (``faults``).
    """

    plant: Plant
    sim: SimulatedPlant
    kind: str
    noise: NoiseSpec
    structural_damping: float
    n_steps: int | None
    rms_node: int
    state_nodes: list[int]
    state_rows: list[int]
    stability: LoopStability | None
    dither: DitherSpec | None
    warnings: tuple[str, ...]
    faults: tuple[Fault, ...] = ()

    def predicted_rms(self, design: Any, steps: int) -> tuple[RmsByLoop, RmsByLoop | None]:
        """What the linear analysis predicts for a run of ``steps`` with ``design``'s
        controller (:func:`blade_loop.prediction.predicted_run_rms`; open loop only when the
        run is)."""
        from blade_loop.prediction import predicted_run_rms

        return predicted_run_rms(design, self.plant, self.kind, self.structural_damping,
                                 self.noise, steps, self.rms_node,
                                 closed=self.stability is not None, dither=self.dither)


def plant_from_parameters(v: dict[str, Any], des: NodeDesign) -> PlantSetup:
    """The plant node's simulated plant from its parameters ``v`` and design ``des``.

    Raises:
        NodeConfigError: a bad parameter (named), a blade that gives no plant, or a design
            whose closed loop is unstable on this plant without ``allow_unstable``.
    """
    from blade_model.errors import BladeError
    from blade_model.plant import build_plant
    from blade_model.sampled_loop import UnstableLoopError, stability_for
    from blade_model.simplant import simulated_plant

    duration, slew = float(v["duration"]), float(v["slew_limit"])
    if duration < 0:
        msg = f"parameter duration={duration}: must be >= 0"
        raise NodeConfigError(msg)
    if not slew > 0:
        msg = f"parameter slew_limit={slew:g}: must be > 0 (V/s)"
        raise NodeConfigError(msg)
    kind = str(v["plant"])
    if kind not in PLANT_KINDS:
        msg = f"parameter plant={kind!r}: expected one of {', '.join(PLANT_KINDS)}"
        raise NodeConfigError(msg)
    omega = des.params.omega
    try:
        import numpy as np

        plant = build_plant(des.blade, None if omega is None else np.array(omega))
    except (BladeError, ValueError) as exc:
        raise NodeConfigError(f"plant of {des.describe()}: {exc}") from None
    noise = noise_from_parameters(v, plant.disc.n_elements, plant.sensors.noise_std)
    zs = float(v["plant_structural_damping"])
    zs = des.params.structural_damping if zs < 0 else zs
    state_nodes = [int(n) for n in v["state_nodes"] if int(n) != 0]
    rms_node = int(v["rms_node"])
    observe = tuple(dict.fromkeys([rms_node, *state_nodes]))
    try:
        sim = simulated_plant(kind, plant, des.params, zs, noise, int(v["seed"]), observe)
    except (ValueError, BladeError) as exc:
        raise NodeConfigError(str(exc)) from None
    sim.rate_max = slew
    open_loop = bool(v["open_loop"])
    warnings = []
    stability = None if open_loop else stability_for(des.file, plant, kind, zs)
    if stability is not None and not stability.stable:
        if not bool(v["allow_unstable"]):
            raise NodeConfigError(f"{UnstableLoopError(stability)} (parameter "
                                  "allow_unstable:=true)")
        warnings.append("allow_unstable: closing the loop on a design that is "
                        f"{stability.describe()}")
    dither = dither_from_parameters(v, des.dt, sim.n_act)
    if dither is not None and open_loop:
        warnings.append("dither_amplitude is set but the loop is open (no controller adds a "
                        "dither): left out of the prediction")
        dither = None
    try:
        faults = tuple(parse_fault(f, sim.n_act, plant.linear.SM.shape[0])
                       for f in str(v["faults"]).split(";") if f.strip())
    except FaultError as exc:
        raise NodeConfigError(f"parameter faults: {exc}") from None
    return PlantSetup(plant, sim, kind, noise, zs,
                      round(duration / des.dt) if duration > 0 else None, rms_node,
                      state_nodes, [observe.index(n) for n in state_nodes], stability, dither,
                      tuple(warnings), faults)
