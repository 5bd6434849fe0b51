"""ROS 2 node package lqr_node (thin rclpy node; all math lives in blade_model)."""
