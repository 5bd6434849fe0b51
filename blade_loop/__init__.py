"""The loop layer: the closed loop's semantics written once, with no transport.

The plant step, the controller step and the estimator stream are small classes with explicit
step methods; :func:`blade_loop.direct.run_direct` composes them as direct calls, and the ROS
nodes (``blade_sim_node``, ``estimator_node``, ``lqr_node``) are adapters that move bytes
between DDS and them. Pure numpy on top of :mod:`blade_model`; nothing here imports rclpy.
"""

from __future__ import annotations
