"""The estimator's side of a node: its stream over ``sensor_voltages``
(:class:`blade_loop.estimator_stream.EstimatorStream`) and the ``modal_estimate`` output,
shared by the estimator node and the fused controller (the LQR node with
``topology:=fused``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from blade_loop.estimator_stream import EstimatorStream
from blade_model.feedback import KalmanEstimator
from blade_ros import topics

from .node import LoopNode
from .wire import header_with, pub_options

__all__ = ["EstimatePublisher", "estimator_stream"]


def estimator_stream(node: LoopNode) -> EstimatorStream:
    """The design's Kalman filter over ``node``'s ``sensor_voltages`` (its order check and
    rejections)."""
    des = node.design
    ad, bd, c, m = (des.array(n) for n in ("Ad", "Bd", "C", "M"))
    kf = KalmanEstimator(ad, bd, c, m, float(np.trace(des.array("P_post"))))
    return EstimatorStream(kf, des.params.delay_steps,
                           node.sequence(topics.SENSOR_VOLTAGES.name))


class EstimatePublisher:
    """``modal_estimate`` of ``node``, encoded by :class:`blade_node_base.wire.FlatCodec`
    and published as bytes (no rclpy message object per step)."""

    def __init__(self, node: LoopNode) -> None:
        spec = topics.MODAL_ESTIMATE
        cls = topics.message_class(spec.type_name)
        self.pub = node.create_publisher(cls, spec.name, topics.loop_qos(spec, node.mode),
                                         **pub_options())
        self.codec = node.make_codec(spec, self.pub)
        self.digest = node.design.digest

    def publish(self, k: int, stamp: Any, stream: EstimatorStream) -> None:
        """Publish the estimate of step ``k`` (``stamp``: the sensor message's)."""
        self.pub.publish(self.codec.encode({
            "header": header_with(stamp), "k": k, "x_hat": stream.x,
            "innovation_norm": stream.kf.innovation_norm,
            "covariance_trace": stream.kf.covariance_trace, "design": self.digest}))
