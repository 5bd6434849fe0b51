"""The estimator's work on the sensor stream, shared by the estimator node and the fused
controller (the LQR node with ``estimator:=internal``, which calls it directly).

For sensor step k the filter (:class:`blade_model.feedback.KalmanEstimator`) predicts with
the command the plant applied over [k-1, k) — the plant names it in the sensor message itself
(``applied_k`` and ``applied_ua_dot``), so the estimator needs no command subscription and
never waits for one — then updates with us_k.

- Missing sensor steps (a gap in k, e.g. a best-effort loss in realtime) are bridged by
  predict-only steps (counted) with the command that was due then (step m-1-d) if known —
  from earlier sensor messages or, in the fused controller, its own commands — else the
  nearest older one.
- A gap beyond ``max_step_jump`` from the pinned writer whose stamps agree (the plant went
  on while this node heard nothing: a cut link) restarts the filter at the new step
  (``restarts``) instead of rejecting every later message.
- Messages are admitted first by the node (:meth:`LoopNode.admit`: authentication, the
  pinned writer, the design); malformed ones (wrong length, NaN/Inf in ``us`` or
  ``applied_ua_dot``, a step from the past, a step ahead of its stamps) are rejected,
  counted per reason and logged once per burst.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from blade_model.feedback import KalmanEstimator
from blade_node_base.checks import FloatArray, check_vector
from blade_node_base.node import LoopNode
from blade_node_base.wire import header_with
from blade_ros import topics

__all__ = ["EstimatePublisher", "EstimatorCore"]

_KEEP = 8  # commands kept below the newest applied one (bridging uses the nearest older)


class EstimatorCore:
    """The Kalman filter of ``node``'s design over the sensor stream (see the module
    docstring); the node's checks and counters are used for rejections.

    Attributes:
        kf: the filter.
        last_k: newest sensor step filtered (None before the first).
        x: the newest estimate x̂_{k|k}.
    """

    def __init__(self, node: LoopNode) -> None:
        des = node.design
        ad, bd, c, m = (des.array(n) for n in ("Ad", "Bd", "C", "M"))
        self.node = node
        self.kf = KalmanEstimator(ad, bd, c, m, float(np.trace(des.array("P_post"))))
        self.n_s, self.n_act, self.n_x = c.shape[0], bd.shape[1], ad.shape[0]
        self.d = des.params.delay_steps
        self.known: dict[int, FloatArray] = {}  # command index -> the rate applied / sent
        self.zero = np.zeros(self.n_act)
        self.last_k: int | None = None
        self.last_stamp = 0  # ns, of step last_k
        self.x: FloatArray = self.kf.x
        self.estimates = 0

    def note_command(self, j: int, rate: FloatArray) -> None:
        """Remember command ``j`` (the fused controller's own commands, for bridging)."""
        self.known[j] = rate

    def _command(self, j: int) -> FloatArray:
        got = self.known.get(j)
        if got is not None or j < 0:
            return self.zero if got is None else got
        older = [i for i in self.known if i < j]
        return self.known[max(older)] if older else self.zero

    def repeats(self, msg: Any) -> bool:
        """Whether admitted ``msg`` repeats the step filtered last (the plant re-sends the
        step it waits for; the caller answers with the same estimate)."""
        return self.last_k is not None and int(msg.k) == self.last_k

    def accept(self, msg: Any) -> int | None:
        """Check admitted sensor message ``msg`` (`LoopNode.admit`) and filter it: its step
        k, or None when rejected. After a resynchronisation (a gap beyond
        ``max_step_jump`` whose stamps agree) the filter restarts at k."""
        node = self.node
        k = int(msg.k)
        name = topics.SENSOR_VOLTAGES.name
        us = node.accept_vector(name, k, msg.us, self.n_s, "us")
        if us is None:
            return None
        applied = int(msg.applied_k)
        rate, reason, detail = check_vector(msg.applied_ua_dot, self.n_act, "applied_ua_dot")
        if rate is None:
            node.burst.reject(reason, f"{name} k={k}: {detail}")
            return None
        order = node.step_in_order(name, msg, self.last_k, self.last_stamp)
        if not order:
            return None
        if order == "resync":
            self.kf.restart()
            self.known.clear()
            self.last_k = None
        self.last_stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self.update(k, us, applied, rate)
        return k

    def update(self, k: int, us: FloatArray, applied: int, rate: FloatArray) -> FloatArray:
        """Filter sensor step ``k`` (checked): bridge a gap, predict with ``rate`` (command
        ``applied``, -1: none), update with ``us``."""
        if applied >= 0:
            self.known[applied] = rate
        if self.last_k is not None:
            for m in range(self.last_k + 1, k):  # missing steps: predict only
                self.kf.step(None, self._command(m - 1 - self.d))
        self.x = self.kf.step(us, rate)
        self.last_k = k
        self.estimates += 1
        if len(self.known) > 4 * _KEEP:
            newest = max(self.known)
            for old in [i for i in self.known if i < newest - _KEEP]:
                del self.known[old]
        return self.x

    def counters(self) -> dict[str, Any]:
        """The filter's counters."""
        return {"estimates": self.estimates, "last_step": self.last_k,
                "predict_only": self.kf.predict_only, "restarts": self.kf.restarts,
                "innovation_norm": self.kf.innovation_norm}


class EstimatePublisher:
    """``modal_estimate`` of ``node``, encoded by :class:`blade_node_base.wire.FlatCodec`
    and published as bytes (no rclpy message object per step)."""

    def __init__(self, node: LoopNode) -> None:
        from blade_node_base.wire import pub_options

        spec = topics.MODAL_ESTIMATE
        cls = topics.message_class(spec.type_name)
        self.pub = node.create_publisher(cls, spec.name, topics.loop_qos(spec, node.mode),
                                         **pub_options())
        self.codec = node.make_codec(spec)
        self.digest = node.design.digest

    def publish(self, k: int, stamp: Any, core: EstimatorCore) -> None:
        """Publish the estimate of step ``k`` (``stamp``: the sensor message's)."""
        self.pub.publish(self.codec.encode({
            "header": header_with(stamp), "k": k, "x_hat": core.x,
            "innovation_norm": core.kf.innovation_norm,
            "covariance_trace": core.kf.covariance_trace, "design": self.digest}))
