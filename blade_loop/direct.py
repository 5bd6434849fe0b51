"""The loop as direct function calls, no transport: :func:`run_direct` and its result.

One control period k (dt = 1 / rate):
1. the plant publishes ``us_k`` (noisy) and the disturbance ``w_k`` it will apply;
2. the estimator updates with ``us_k`` and the command it knows was applied over the previous
   period → ``x̂_{k|k}``;
3. the controller computes ``u̇a_k = −K x̂_{k|k}``, limited;
4. the plant applies ``u̇a_k`` (plus command noise) and ``w_k`` over [k, k+1) — ZOH, exact.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from blade_model.control import Design
from blade_model.dither import Dither, DitherSpec
from blade_model.feedback import KalmanEstimator, LqrController, StabilityMonitor
from blade_model.noise import NoiseSpec
from blade_model.plant import Plant
from blade_model.simplant import simulated_plant

from .controller_step import ControllerStep, Reply
from .estimator_stream import EstimatorStream
from .faults import Fault
from .plant_step import PlantStep

__all__ = ["LoopResult", "run_direct"]

FloatArray = NDArray[np.float64]


@dataclasses.dataclass(frozen=True)
class LoopResult:
    """Time series of a direct-call loop run, shape (steps, channels), step k at t = k dt."""

    us: FloatArray
    ua: FloatArray
    ua_dot: FloatArray
    w: FloatArray
    node_states: FloatArray  # (steps, n_nodes, 12)
    clamp_count: int
    monitor_trip_step: int | None = None
    #: (steps, n_act) the dither voltage each command added (V; zeros without a dither)
    dither: FloatArray | None = None
    #: channel-steps the controller's rate or voltage limit cut (a dither is then not
    #: applied exactly)
    command_limited: int = 0

    def rms_node(self, i: int = 0) -> dict[str, FloatArray]:
        """RMS over the run of the observed node's F, M, V, Ω perturbation (3-vectors)."""
        x = self.node_states[:, i, :]
        rms = np.sqrt(np.mean(x**2, axis=0))
        return {"F": rms[0:3], "M": rms[3:6], "V": rms[6:9], "Omega": rms[9:12]}


def run_direct(plant: Plant, des: Design, steps: int, seed: int, *, open_loop: bool = False,
               noise: NoiseSpec | None = None, observe_nodes: Sequence[int] = (6,),
               rate_max: float = 1.0e6, slew_limit: float = 1.0e6, plant_kind: str = "linear",
               monitor: StabilityMonitor | None = None,
               dither: DitherSpec | None = None, faults: Sequence[Fault] = ()) -> LoopResult:
    """The loop as direct function calls (no transport), in lockstep: the loop layer's
    :class:`~blade_loop.plant_step.PlantStep`, :class:`~blade_loop.estimator_stream.EstimatorStream`
    and :class:`~blade_loop.controller_step.ControllerStep` composed as the nodes compose
    them, on the plant of :func:`blade_model.simplant.simulated_plant` (``plant_kind``, as the
    sim node's ``plant`` parameter). The stability monitor (default
    :class:`~blade_model.feedback.StabilityMonitor`) watches the innovations and commands
    the safe state when it trips; ``rate_max`` is the controller's rate limit, ``slew_limit``
    the plant's amplifiers'. A ``dither`` is added to the commands as the LQR node adds it
    (open loop: the dither alone is commanded); ``faults`` act in the plant
    (:mod:`blade_loop.faults`)."""
    nz = NoiseSpec.from_design(des, plant.sensors.noise_std) if noise is None else noise
    sim = simulated_plant(plant_kind, plant, des.params, des.params.structural_damping, nz,
                          seed, observe_nodes)
    sim.rate_max = slew_limit
    d = des.params.delay_steps
    dth = Dither(dither, plant.layout.n_actuators, des.params.dt) \
        if dither is not None and dither.on else None
    gain = np.zeros_like(des.K) if open_loop else des.K
    ctl = LqrController(gain, des.params.dt, plant.layout.max_voltage, rate_max,
                        delay_steps=d, dither=dth)
    controller = ControllerStep(ctl, StabilityMonitor() if monitor is None else monitor)
    stream = EstimatorStream(KalmanEstimator.from_design(des), d)
    commanding = not open_loop or dth is not None
    loop = PlantStep(sim, "lockstep", d, steps, open_loop=not commanding, faults=faults)
    n_s, n_a = plant.linear.SM.shape[0], sim.n_act
    us_h = np.zeros((steps, n_s))
    ua_h = np.zeros((steps, n_a))
    rate_h = np.zeros((steps, n_a))
    w_h = np.zeros((steps, sim.n_el * 6))
    nodes_h = np.zeros((steps, len(observe_nodes), 12))
    dither_h = np.zeros((steps, n_a))
    x_open = np.zeros_like(stream.x)
    for k in range(steps):
        m = loop.measure()
        nodes_h[k] = m.states
        loop.sent(0, 0.0)
        if not commanding:
            rate, (applied, index) = loop.zero, (loop.zero, -1)
        else:
            if open_loop:  # the dither alone
                decided = controller.estimated(k, x_open, None, 0.0)
            else:
                x_hat = stream.update(k, m.us, m.applied_k, m.applied_rate)
                decided = controller.estimated(k, x_hat, stream.innovation_norm, 0.0)
            assert not isinstance(decided, Reply)  # every step is decided from its estimate
            rate = decided
            loop.offer(k, rate, 0)
            applied, index = loop.lockstep_command()  # the delay line: command k - d
        dither_h[k] = ctl.dither_voltage
        us_h[k], ua_h[k], rate_h[k], w_h[k] = m.us, sim.ua, rate, m.w.reshape(-1)
        loop.advance(applied, index)
    return LoopResult(us_h, ua_h, rate_h, w_h, nodes_h, sim.clamp_count,
                      controller.monitor.trip_step, dither_h if dth is not None else None,
                      ctl.rate_limited + ctl.voltage_limited)
